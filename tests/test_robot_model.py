"""The supervisor's Pinocchio model agrees with the simulated robot: COM, dynamics, support polygon."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from lowlevel.joints import HOME_POSTURE
from sim_worlds.scene import ROBOT_MJCF
from supervisor.robot_model import convex_hull, polygon_margin, shrink_polygon


@pytest.fixture(scope="module")
def mj() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(ROBOT_MJCF))


def _random_q(mj: mujoco.MjModel, rng: np.random.Generator) -> np.ndarray:
    q = np.zeros(mj.nq)
    q[:3] = rng.uniform(-1, 1, 3)
    quat = rng.normal(size=4)
    q[3:7] = quat / np.linalg.norm(quat)
    for j in range(1, mj.njnt):
        q[mj.jnt_qposadr[j]] = rng.uniform(*mj.jnt_range[j])
    return q


def _to_pin(q: np.ndarray) -> np.ndarray:
    out = q.copy()
    out[3:7] = [q[4], q[5], q[6], q[3]]
    return out


def test_limits_come_from_the_model(robot):
    rkn = robot.joints["RKN"]
    assert rkn.lower == pytest.approx(np.radians(-4)) and rkn.upper == pytest.approx(np.radians(149))
    assert (rkn.vmax, rkn.tau_max) == (9.0, 95.0)
    assert len(robot.joints["LF3"].q_indices) == 3  # the finger's coupled knuckles
    assert len(robot.joints) == 38


def test_com_agrees_with_mujoco(robot, mj):
    rng = np.random.default_rng(3)
    d = mujoco.MjData(mj)
    for _ in range(10):
        q = _random_q(mj, rng)
        d.qpos[:] = q
        mujoco.mj_forward(mj, d)
        assert np.linalg.norm(robot.com(_to_pin(q)) - d.subtree_com[1]) < 1e-9


def test_inverse_dynamics_agrees_with_mujoco_without_contacts(robot, mj):
    rng = np.random.default_rng(4)
    m = mujoco.MjModel.from_xml_path(str(ROBOT_MJCF))
    m.opt.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONSTRAINT)
    d = mujoco.MjData(m)
    for _ in range(5):
        q = _random_q(m, rng)
        v, a = rng.normal(size=m.nv), rng.normal(size=m.nv)
        d.qpos[:], d.qvel[:], d.qacc[:] = q, v, a
        mujoco.mj_inverse(m, d)
        # MuJoCo's free-joint velocity is (world linear, local angular); Pinocchio's is local: only
        # compare the actuated joints, where both use the same coordinates, at zero base motion.
        v[:6] = 0.0
        a[:6] = 0.0
        d.qvel[:], d.qacc[:] = v, a
        mujoco.mj_inverse(m, d)
        tau = robot.rnea(_to_pin(q), v, a)
        assert np.allclose(tau[6:], d.qfrc_inverse[6:], atol=1e-6)


def test_double_support_polygon_contains_the_home_com(robot):
    q = robot.configuration(HOME_POSTURE, base_position=(0.0, 0.0, 0.816))
    poly = robot.support_polygon(q, ("rightFoot", "leftFoot"))
    robot.forward(q)
    width = poly[:, 1].max() - poly[:, 1].min()
    length = poly[:, 0].max() - poly[:, 0].min()
    assert 0.222 == pytest.approx(length, abs=1e-3)  # sole length from the data
    assert width == pytest.approx(0.175457 + 2 * 0.081, abs=2e-3)  # feet apart + outer sole edges
    margin = polygon_margin(poly, robot.com(q))
    assert 0.03 < margin < 0.12


def test_single_support_polygon_is_one_sole(robot):
    q = robot.configuration(HOME_POSTURE)
    right = robot.support_polygon(q, ("rightFoot",))
    assert right[:, 1].max() - right[:, 1].min() == pytest.approx(0.152, abs=1e-3)
    assert len(robot.support_polygon(q, ())) == 0


def test_polygon_helpers():
    square = convex_hull(np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]], dtype=float))
    assert len(square) == 4
    assert polygon_margin(square, np.array([0.5, 0.5])) == pytest.approx(0.5)
    assert polygon_margin(square, np.array([1.5, 0.5])) == pytest.approx(-0.5)
    inner = shrink_polygon(square, 0.1)
    assert polygon_margin(inner, np.array([0.5, 0.5])) == pytest.approx(0.4)
    assert len(shrink_polygon(square, 0.6)) == 0
