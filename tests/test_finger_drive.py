"""Fingers through the supervisor: position targets in, PWM duties to the hand boards, the hand opens and closes."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from lowlevel.joints import JOINT_SLOTS
from sim_worlds.scene import ROBOT_MJCF
from supervisor.finger_drive import finger_duties
from supervisor.requests import GROUPS

RIGHT = GROUPS["right_hand"]


def test_duty_is_proportional_to_the_error_and_saturates():
    d = finger_duties(np.array([1.5, 0.0, 0.1, 1.0]), np.array([0.0, 1.2, 0.0, 1.0]))
    assert d[0] == 1.0 and d[1] == -1.0 and abs(d[2] - 0.3) < 1e-12 and d[3] == 0.0


def _fingers(sim) -> np.ndarray:
    state = sim.ctx.state()
    return np.array([state["joint"]["pos"][JOINT_SLOTS[j]] for j in RIGHT])


@pytest.mark.slow  # over 20 s of wall time: in make test-all (CI), not make test
def test_the_hand_closes_and_opens_again_on_request(skill_sim):
    sim = skill_sim("sim_worlds/worlds/valve_wheel.yaml")
    client = sim.ctx.client("test_hand")
    client.target("right_hand", dict.fromkeys(RIGHT, 1.5), lease_s=10.0)
    sim.advance(2.5)
    closed = _fingers(sim)
    assert np.all(closed > 1.3), closed
    client.target("right_hand", dict.fromkeys(RIGHT, 0.0), lease_s=10.0)
    sim.advance(2.5)
    opened = _fingers(sim)
    assert np.all(opened < 0.15), opened
    sim.advance(2.0)  # held open: the fingers do not creep closed
    assert np.all(_fingers(sim) < 0.15)


def test_a_finger_presses_about_10_n_at_full_duty_without_reaching_its_force_limit():
    """The model's finger motor (its stall torque, the hand board's full duty) presses a straight
    finger's tip with about 10 N, through the coupled knuckles' moment arms, and stays below the
    actuator's force range (the gear train's rating)."""
    m = mujoco.MjModel.from_xml_path(str(ROBOT_MJCF))
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    for finger, tip in (("RF2", "rightIndexTip"), ("LF1", "leftThumbTip")):
        stall = float(m.actuator(finger).user[0])
        assert 0.0 < stall < 0.9 * float(m.actuator(finger).forcerange[1])
        jac = np.zeros((3, m.nv))
        mujoco.mj_jacSite(m, d, jac, None, m.site(tip).id)
        # the three knuckles turn together: the tip's velocity per rad/s of the motor
        v = sum(jac[:, m.joint(f"{finger}_k{k}").dofadr[0]] for k in (1, 2, 3))
        tip_force = stall / float(np.linalg.norm(v))  # virtual work: tau dq = F . v dq
        assert 8.0 < tip_force < 12.0, tip_force
