"""The supervisor never raises out of its cycle: what it cannot read or compute holds the last
reference, stops the motion and refuses it to its owner, naming the guarantee or the input.

Faults are injected into the real parts (a limiter state ruckig cannot plan from, a corrupt
hubo-state frame on the real channel, a model computation that raises) of a lock-step robot.
"""

from __future__ import annotations

import numpy as np
import pytest

from executive.sim_session import SimSession
from lowlevel.joints import HOME_POSTURE, HUBO2PLUS_JOINTS, JOINT_SLOTS
from lowlevel.messages import read_state, to_bytes
from sim_worlds.lockstep import ORDER_LOWLEVEL
from sim_worlds.world_file import world_from_text
from supervisor.client import SupervisorClient
from supervisor.loop import SupervisorConfig
from supervisor.requests import Guarantee, Verdict

ARM = ("RSP", "RSR", "RSY", "REB", "RWY", "RWP")
_SLOTS = np.array([JOINT_SLOTS[j] for j in HUBO2PLUS_JOINTS])


@pytest.fixture
def robot():
    s = SimSession(world_from_text("seed: 0\n"))
    sup = s.attach_supervisor(SupervisorConfig(ankle_balance=False))
    client = SupervisorClient.open("test", s.namespace, clock=lambda: s.runner.now_s)
    s.run(1.0)  # the daemon's startup hold
    yield s, sup, client
    s.close()


def arm(**joints: float) -> dict[str, float]:
    return {j: joints.get(j, HOME_POSTURE.get(j, 0.0)) for j in ARM}


def reference(sup) -> np.ndarray:
    return np.asarray(sup.status["reference"])[_SLOTS]


def run_collecting(s: SimSession, client: SupervisorClient, seconds: float) -> list:
    answers = []
    for _ in range(round(seconds / 0.005)):
        s.run(0.005)
        answers += client.answers()
    return answers


def start_arm_motion(s, client) -> None:
    seq = client.target("right_arm", arm(RSP=-1.2, REB=-0.6), speed_scale=0.5, lease_s=10.0)
    answers = run_collecting(s, client, 0.3)  # under way
    assert any(a.request_seq == seq and a.verdict is Verdict.ACCEPTED for a in answers)


def test_a_limiter_state_ruckig_cannot_plan_from_holds_and_refuses_naming_the_joint(robot):
    s, sup, client = robot
    start_arm_motion(s, client)
    v = np.zeros(len(HUBO2PLUS_JOINTS))
    v[HUBO2PLUS_JOINTS.index("RWY")] = 1e9  # a state no brake profile exists for
    sup.limiter.reset(reference(sup), v)
    held = reference(sup)
    answers = run_collecting(s, client, 0.05)
    refused = [a for a in answers if a.verdict is Verdict.REFUSED]
    assert refused and refused[0].guarantee is Guarantee.JOINT_LIMITS
    assert refused[0].subject == "joint 17 (RWY)" and "ruckig could not plan" in refused[0].detail
    assert sup.stats.faults == 1
    np.testing.assert_array_equal(reference(sup), held)  # held, and planning again from there
    # The supervisor goes on: a new request is planned from the held reference and reached.
    before = s.physics.data.joint("RSP").qpos[0]
    client.target("right_arm", arm(RSP=before - 0.2), lease_s=10.0)
    s.run(1.2)
    assert s.physics.data.joint("RSP").qpos[0] == pytest.approx(before - 0.2, abs=0.03)
    assert not s.falls.fell


class CorruptState:
    """Re-publishes the newest hubo-state with one joint's position NaN (a corrupt board reply)."""

    name = "corrupt_state"

    def __init__(self, channel, joint: str):
        self._ch, self._slot = channel, JOINT_SLOTS[joint]

    def step(self, now_s: float) -> None:
        state = read_state(self._ch)
        state["joint"]["pos"][self._slot] = np.nan
        self._ch.put(to_bytes(state))


def test_nan_in_hubo_state_holds_the_reference_and_refuses_naming_the_joint(robot):
    s, sup, client = robot
    start_arm_motion(s, client)
    corrupt = CorruptState(s.namespace.open("hubo-state"), "REB")
    s.runner.add(corrupt, 0.005, ORDER_LOWLEVEL + 5)  # after the daemon, before the supervisor
    held = reference(sup)
    answers = run_collecting(s, client, 0.3)
    s.runner.remove(corrupt)
    refused = [a for a in answers if a.verdict is Verdict.REFUSED]
    assert refused and refused[0].guarantee is Guarantee.INPUT and refused[0].subject == "hubo-state"
    assert "REB position is nan" in refused[0].detail
    assert sup.stats.faults >= 50 and "REB position is nan" in sup.stats.last_fault
    np.testing.assert_array_equal(reference(sup), held)
    before = s.physics.data.joint("RSP").qpos[0]
    client.target("right_arm", arm(RSP=before - 0.2), lease_s=10.0)
    s.run(1.2)
    assert s.physics.data.joint("RSP").qpos[0] == pytest.approx(before - 0.2, abs=0.03)
    assert not s.falls.fell


def test_a_check_that_cannot_be_computed_refuses_naming_its_guarantee(robot, monkeypatch):
    s, sup, client = robot
    real = sup.torque.torques

    def singular(*args, **kwargs):
        raise np.linalg.LinAlgError("Singular matrix")

    monkeypatch.setattr(sup.torque, "torques", singular)
    seq = client.target("right_arm", arm(RSP=-0.5), lease_s=10.0)
    answers = run_collecting(s, client, 0.05)
    answer = next(a for a in answers if a.request_seq == seq)
    assert answer.verdict is Verdict.REFUSED and answer.guarantee is Guarantee.TORQUE
    assert "torque check could not be computed (LinAlgError: Singular matrix)" in answer.detail
    monkeypatch.setattr(sup.torque, "torques", real)
    start_arm_motion(s, client)
    monkeypatch.setattr(sup.torque, "torques", singular)  # now in the check of every reference
    held = reference(sup)
    answers = run_collecting(s, client, 0.2)
    stopped = [a for a in answers if a.verdict is Verdict.REFUSED]
    assert stopped and stopped[0].guarantee is Guarantee.TORQUE and "could not be computed" in stopped[0].detail
    np.testing.assert_array_equal(reference(sup), held)
    assert not s.falls.fell


def test_any_other_error_in_the_cycle_holds_and_the_cycle_goes_on(robot, monkeypatch):
    s, sup, client = robot
    start_arm_motion(s, client)

    def broken(*args, **kwargs):
        raise ValueError("coal: shapes of different kinds")

    monkeypatch.setattr(sup.balance, "measured_zmp", broken)
    held = reference(sup)
    answers = run_collecting(s, client, 0.2)
    assert sup.stats.faults == 40
    assert sup.stats.last_fault == "supervisor: ValueError: coal: shapes of different kinds"
    assert any(a.verdict is Verdict.REFUSED and "coal: shapes" in a.detail for a in answers)
    np.testing.assert_array_equal(reference(sup), held)
    monkeypatch.undo()
    s.run(1.0)
    assert sup.stats.faults == 40 and not s.falls.fell
