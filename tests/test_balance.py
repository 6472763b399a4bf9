"""The balance guard: COM, ZMP and capture point against the support polygon, and the FT-sensor ZMP."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from executive.sim_session import SimSession
from lowlevel.joints import HOME_POSTURE
from lowlevel.messages import FT_LEFT_FOOT, FT_RIGHT_FOOT
from sim_worlds.physics import Push
from lowlevel.messages import read_state
from sim_worlds.scene import FLOOR_GEOM
from sim_worlds.world_file import world_from_text
from supervisor.balance import GRAVITY_M_S2, BalanceConfig, BalanceGuard, signed_distance
from supervisor.robot_model import RobotModel

BOTH = ("rightFoot", "leftFoot")
RIGHT = ("rightFoot",)


@pytest.fixture(scope="module")
def guard(robot) -> BalanceGuard:
    return BalanceGuard(robot)


def standing(robot: RobotModel, joints: dict[str, float]) -> np.ndarray:
    """q with the base placed so that the right sole lies flat on the floor (z = 0)."""
    q = robot.configuration(joints)
    robot.forward(q)
    foot = robot.frame_placement("rightFoot")
    on_floor = pin.SE3(np.eye(3), np.array([foot.translation[0], foot.translation[1], 0.0]))
    base = on_floor * foot.inverse()
    q[:3] = base.translation
    q[3:7] = pin.Quaternion(base.rotation).coeffs()
    return q


def still(robot: RobotModel) -> np.ndarray:
    return np.zeros(robot.model.nv)


def area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


# --- static: the COM -------------------------------------------------------------------------------


def test_home_posture_in_double_support_keeps_every_guarantee(robot, guard):
    q = standing(robot, HOME_POSTURE)
    report = guard.check(q, still(robot), still(robot), BOTH)
    assert report.feet_in_contact == BOTH
    # The COM sits 2 cm ahead of the ankles; the heel edge is 10 cm behind it, less the 2 cm margin.
    assert report.com_margin_m == pytest.approx(0.08, abs=0.005)
    assert report.balanced and guard.refusal(report) is None


def test_leaning_far_forward_puts_the_com_past_the_toes_and_is_refused_by_how_much(robot, guard):
    lean = dict(HOME_POSTURE, RAP=-0.55, LAP=-0.55)  # the body turned 0.3 rad forward over the ankles
    q = standing(robot, lean)
    report = guard.check(q, still(robot), still(robot), BOTH)
    toe = report.support_polygon[:, 0].max()
    expected = (toe - 0.02) - report.com_xy[0]  # the toe edge is straight across both feet
    assert report.com_margin_m < -0.03
    assert report.com_margin_m == pytest.approx(expected, abs=1e-3)
    reason = guard.refusal(report)
    assert reason.startswith(
        f"on both feet: COM {-report.com_margin_m:.3f} m outside the support polygon shrunk by 0.02 m"
    )


def test_single_support_is_the_stance_sole_alone(robot, guard):
    q = standing(robot, HOME_POSTURE)
    both = guard.check(q, still(robot), still(robot), BOTH)
    right = guard.check(q, still(robot), still(robot), RIGHT)
    assert area(right.support_polygon) < 0.5 * area(both.support_polygon)
    # Lifting the left foot without shifting: the COM is between the feet, off the right sole.
    assert right.com_margin_m < 0.0
    assert "COM" in guard.refusal(right) and guard.refusal(right).startswith("on rightFoot: ")


def test_shifting_the_pelvis_over_the_stance_foot_makes_single_support_safe(robot, guard):
    # Equal hip and opposite ankle rolls slide the pelvis sideways with both soles level.
    shift = dict(HOME_POSTURE, RHR=0.17, LHR=0.17, RAR=-0.17, LAR=-0.17)
    q = standing(robot, shift)
    report = guard.check(q, still(robot), still(robot), RIGHT)
    assert report.com_margin_m > 0.02
    assert guard.refusal(report) is None


# --- dynamic: the ZMP ------------------------------------------------------------------------------


def test_zmp_of_a_static_posture_is_the_com_projection(robot, guard):
    q = standing(robot, dict(HOME_POSTURE, RSP=-1.0, LSR=0.4, WST=0.3))
    report = guard.check(q, still(robot), still(robot), BOTH)
    assert np.allclose(report.zmp_xy, report.com_xy, atol=1e-9)


def test_zmp_moves_opposite_to_a_horizontal_com_acceleration(robot, guard):
    q = standing(robot, HOME_POSTURE)
    a = still(robot)
    a[0] = 1.0  # the whole body accelerating forward at 1 m/s^2, no rotation: no angular momentum
    report = guard.check(q, still(robot), a, BOTH)
    height = robot.com(q)[2]
    assert report.zmp_xy[0] == pytest.approx(report.com_xy[0] - height * 1.0 / GRAVITY_M_S2, abs=1e-9)
    assert report.zmp_xy[1] == pytest.approx(report.com_xy[1], abs=1e-9)


def test_turning_the_body_back_over_the_ankles_pushes_the_zmp_forward(robot, guard):
    q = standing(robot, HOME_POSTURE)
    a = still(robot)
    for j in ("RAP", "LAP"):
        a[robot.joints[j].v_indices[0]] = 3.0  # rad/s^2, rotating the body backwards
    v, a = guard.supported_motion(q, still(robot), a, BOTH)
    pin.centerOfMass(robot.model, robot.data, q, v, a)
    assert robot.data.acom[0][0] < -0.5  # the COM accelerates backwards...
    report = guard.check(q, v, a, BOTH)
    assert report.zmp_xy[0] > report.com_xy[0] + 0.03  # ...so the floor pushes ahead of it


def test_model_zmp_agrees_with_the_contact_wrench_inverse_dynamics_needs(robot, guard):
    """Two Pinocchio algorithms, one answer: centroidal momentum rate vs. RNEA's base wrench."""
    rng = np.random.default_rng(7)
    q = standing(robot, HOME_POSTURE)
    v0, a0 = rng.normal(0.0, 0.3, robot.model.nv), rng.normal(0.0, 2.0, robot.model.nv)
    v, a = guard.supported_motion(q, v0, a0, RIGHT)
    report = guard.check(q, v, a, RIGHT)
    tau = pin.rnea(robot.model, pin.Data(robot.model), q, v, a)
    base = pin.XYZQUATToSE3(q[:7])
    f, m_o = base.rotation @ tau[:3], base.rotation @ tau[3:6]  # the contact wrench, world axes, at the base
    d_z = base.translation[2]  # floor at z = 0
    zmp = np.array(
        [base.translation[0] - (m_o[1] + d_z * f[0]) / f[2], base.translation[1] - (d_z * f[1] - m_o[0]) / f[2]]
    )
    assert np.allclose(report.zmp_xy, zmp, atol=1e-9)


def test_supported_motion_keeps_the_stance_foot_still(robot, guard):
    rng = np.random.default_rng(2)
    q = standing(robot, HOME_POSTURE)
    v, a = guard.supported_motion(q, rng.normal(size=robot.model.nv), rng.normal(size=robot.model.nv), RIGHT)
    data = pin.Data(robot.model)
    pin.forwardKinematics(robot.model, data, q, v, a)
    foot = robot.frame_id("rightFoot")
    assert np.allclose(pin.getFrameVelocity(robot.model, data, foot, pin.LOCAL).vector, 0.0, atol=1e-9)
    assert np.allclose(pin.getFrameAcceleration(robot.model, data, foot, pin.LOCAL).vector, 0.0, atol=1e-9)


def test_falling_faster_than_gravity_has_no_zmp_and_is_refused(robot, guard):
    q = standing(robot, HOME_POSTURE)
    a = still(robot)
    a[2] = -1.2 * GRAVITY_M_S2
    report = guard.check(q, still(robot), a, BOTH)
    assert report.zmp_xy is None and report.zmp_margin_m == -math.inf
    assert "ZMP undefined" in guard.refusal(report)


# --- the capture point -----------------------------------------------------------------------------


def test_capture_point_is_the_com_projection_at_rest(robot, guard):
    report = guard.check(standing(robot, HOME_POSTURE), still(robot), still(robot), BOTH)
    assert np.allclose(report.capture_point_xy, report.com_xy, atol=1e-12)


def test_a_com_too_fast_to_stop_fails_the_capture_point_alone(robot, guard):
    q = standing(robot, HOME_POSTURE)
    v = still(robot)
    v[0] = 0.5  # m/s forward: the pendulum cannot stop within the soles
    report = guard.check(q, v, still(robot), BOTH)
    omega = math.sqrt(GRAVITY_M_S2 / robot.com(q)[2])
    assert report.capture_point_xy[0] == pytest.approx(report.com_xy[0] + 0.5 / omega, abs=1e-9)
    assert report.com_margin_m > 0.0 and report.zmp_margin_m > 0.0 and report.capture_margin_m < 0.0
    reason = guard.refusal(report)
    assert reason.startswith("on both feet: capture point ") and "shrunk by 0.01 m" in reason and "COM" not in reason


# --- contact, errors -------------------------------------------------------------------------------


def test_feet_in_contact_from_the_foot_load_cells(guard):
    assert guard.feet_in_contact(190.0, 185.0) == BOTH
    assert guard.feet_in_contact(370.0, 12.0) == RIGHT
    assert guard.feet_in_contact(29.0, 0.5) == ()
    with pytest.raises(ValueError, match="leftFoot"):
        guard.feet_in_contact(190.0, math.nan)


def test_no_foot_in_contact_is_refused_with_the_reason(robot, guard):
    report = guard.check(standing(robot, HOME_POSTURE), still(robot), still(robot), ())
    assert report.com_margin_m == -math.inf and not report.balanced
    assert "no foot in contact" in guard.refusal(report)


def test_bad_input_is_named(robot, guard):
    q = standing(robot, HOME_POSTURE)
    with pytest.raises(ValueError, match="unknown foot 'rightHand'"):
        guard.check(q, still(robot), still(robot), ("rightHand",))
    bad = q.copy()
    bad[12] = math.nan
    with pytest.raises(ValueError, match=r"q\[12\] is nan"):
        guard.check(bad, still(robot), still(robot), BOTH)
    with pytest.raises(ValueError, match=r"v must have shape"):
        guard.check(q, np.zeros(3), still(robot), BOTH)
    with pytest.raises(ValueError, match="ft_left"):
        guard.measured_zmp(q, (0.0, 0.0, 100.0), (0.0, math.inf, 100.0))
    with pytest.raises(ValueError, match="contact_force_n"):
        BalanceConfig(contact_force_n=-1.0)


def test_signed_distance_outside_is_the_distance_to_the_nearest_edge():
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    assert signed_distance(square, np.array([0.5, 0.25])) == pytest.approx(0.25)
    assert signed_distance(square, np.array([2.0, 2.0])) == pytest.approx(-math.sqrt(2.0))
    assert signed_distance(np.zeros((0, 2)), np.array([0.0, 0.0])) == -math.inf


# --- the sensors' ZMP against MuJoCo's contacts --------------------------------------------------


def _robot_q(robot: RobotModel, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """The robot's Pinocchio q from the scene's qpos (which also holds the valve), joint by joint."""
    q = robot.neutral()
    root = model.jnt_qposadr[model.joint("root").id]
    w, x, y, z = data.qpos[root + 3 : root + 7]
    q[:7] = [*data.qpos[root : root + 3], x, y, z, w]
    for jid in range(2, robot.model.njoints):
        q[robot.model.joints[jid].idx_q] = data.qpos[model.jnt_qposadr[model.joint(robot.model.names[jid]).id]]
    return q


def _floor_cop(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """Centre of pressure of every floor contact, weighted by its normal force (ground truth)."""
    floor = model.geom(FLOOR_GEOM).id
    total, weighted = 0.0, np.zeros(2)
    wrench = np.zeros(6)
    for k in range(data.ncon):
        c = data.contact[k]
        if floor not in (c.geom1, c.geom2):
            continue
        mujoco.mj_contactForce(model, data, k, wrench)
        weighted += wrench[0] * c.pos[:2]
        total += wrench[0]
    return weighted / total


def test_measured_zmp_from_the_foot_ft_sensors_matches_mujocos_centre_of_pressure(robot, guard):
    session = SimSession(world_from_text("seed: 0\n"))
    try:
        session.command_home_posture()
        # A steady push forward and to the left moves the centre of pressure off the soles' middles.
        session.physics.apply_push(Push("Body_Torso", (25.0, 15.0, 0.0), 0.5, 10.0))
        session.run(1.5)
        state = read_state(session.low_level.open_channels().state)
        ft = state["ft"]
        right = tuple(float(ft[FT_RIGHT_FOOT][k]) for k in ("mx", "my", "fz"))
        left = tuple(float(ft[FT_LEFT_FOOT][k]) for k in ("mx", "my", "fz"))
        q = _robot_q(robot, session.physics.model, session.physics.data)
        measured = guard.measured_zmp(q, right, left)
        truth = _floor_cop(session.physics.model, session.physics.data)
        standing_com = robot.com(q)[:2]
    finally:
        session.close()
    assert np.linalg.norm(truth - standing_com) > 0.02  # the push really moved it
    assert np.linalg.norm(measured - truth) < 0.005  # measured: 0.2 mm
    assert guard.measured_zmp(q, (0.0, 0.0, 5.0), (1.0, 1.0, 10.0)) is None  # no foot loaded
