"""Fingers through the supervisor: position targets in, PWM duties to the hand boards, the hand opens and closes."""
from __future__ import annotations

import numpy as np

from lowlevel.joints import JOINT_SLOTS
from supervisor.finger_drive import finger_duties
from supervisor.requests import GROUPS

RIGHT = GROUPS["right_hand"]


def test_duty_is_proportional_to_the_error_and_saturates():
    d = finger_duties(np.array([1.5, 0.0, 0.1, 1.0]), np.array([0.0, 1.2, 0.0, 1.0]))
    assert d[0] == 1.0 and d[1] == -1.0 and abs(d[2] - 0.3) < 1e-12 and d[3] == 0.0


def _fingers(sim) -> np.ndarray:
    state = sim.ctx.state()
    return np.array([state["joint"]["pos"][JOINT_SLOTS[j]] for j in RIGHT])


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
