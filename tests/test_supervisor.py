"""The supervisor between requesters and hubo-ref, in lock-step with the whole low level under it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from executive.sim_session import SimSession
from lowlevel.joints import HOME_POSTURE
from sim_worlds.world_file import world_from_text
from supervisor.client import SupervisorClient
from supervisor.loop import SupervisorConfig
from supervisor.requests import Guarantee, Verdict

ARM = ("RSP", "RSR", "RSY", "REB", "RWY", "RWP")


@pytest.fixture
def robot():
    made = []

    def make(limiter: str = "ruckig", ankle_balance: bool = False):
        s = SimSession(world_from_text("seed: 0\n"))
        made.append(s)
        sup = s.attach_supervisor(SupervisorConfig(limiter=limiter, ankle_balance=ankle_balance))
        client = SupervisorClient.open("test", s.namespace, clock=lambda: s.runner.now_s)
        s.run(1.0)  # the daemon's startup hold
        return s, sup, client

    yield make
    for s in made:
        s.close()


def arm(**joints: float) -> dict[str, float]:
    return {j: joints.get(j, HOME_POSTURE.get(j, 0.0)) for j in ARM}


def answer_to(client: SupervisorClient, s: SimSession, seq: int):
    for _ in range(10):
        s.run(0.005)
        for a in client.answers():
            if a.request_seq == seq:
                return a
    raise AssertionError(f"no answer to request {seq}")


def test_a_target_is_reached_within_limits(robot):
    s, sup, c = robot()
    seq = c.target("right_arm", arm(RSP=-0.8, REB=-0.9), lease_s=5.0)
    assert answer_to(c, s, seq).verdict is Verdict.ACCEPTED
    s.run(2.5)
    assert s.physics.data.joint("RSP").qpos[0] == pytest.approx(-0.8, abs=0.02)
    assert not s.falls.fell


def test_self_colliding_target_is_refused_naming_the_pair(robot):
    s, sup, c = robot()
    a = answer_to(c, s, c.target("right_arm", arm(RSR=0.55)))
    assert a.verdict is Verdict.REFUSED and a.guarantee is Guarantee.SELF_COLLISION
    assert "Body_Hip" in a.subject
    s.run(0.5)
    assert abs(s.physics.data.joint("RSR").qpos[0]) < 0.02  # nothing moved


def test_a_posture_that_moves_the_com_out_of_the_support_polygon_is_refused(robot):
    s, sup, c = robot()
    legs = {
        j: HOME_POSTURE.get(j, 0.0)
        for j in ("RHY", "RHR", "RHP", "RKN", "RAP", "RAR", "LHY", "LHR", "LHP", "LKN", "LAP", "LAR")
    }
    legs.update(RHP=-1.3, LHP=-1.3)
    a = answer_to(c, s, c.target("legs", legs))
    assert a.verdict is Verdict.REFUSED and a.guarantee is Guarantee.BALANCE
    assert "support polygon" in a.detail or "COM" in a.detail


def test_nan_out_of_range_and_unknown_group_are_refused(robot):
    s, sup, c = robot()
    nan = answer_to(c, s, c.target("right_arm", arm(RSP=math.nan)))
    assert nan.verdict is Verdict.REFUSED and nan.guarantee is Guarantee.INPUT and nan.subject == "RSP"
    far = answer_to(c, s, c.target("right_arm", arm(REB=0.5)))  # REB stops at 14 deg
    assert (
        far.guarantee is Guarantee.JOINT_LIMITS
        and far.subject == "REB"
        and far.amount == pytest.approx(0.5 - math.radians(14), abs=1e-6)
    )
    bad = answer_to(c, s, c.target("tail", {"RSP": 0.0}))
    assert bad.guarantee is Guarantee.INPUT and "unknown joint group" in bad.detail
    with pytest.raises(KeyError, match="unknown joint 'RXX'"):
        c.target("right_arm", {"RXX": 0.1})


def test_a_fast_arm_swing_is_time_scaled_to_keep_torques_within_limits(robot):
    s, sup, c = robot()
    t = np.linspace(0.005, 0.15, 30)
    x = t / t[-1]
    rsp = -1.5 * (10 * x**3 - 15 * x**4 + 6 * x**5)  # minimum jerk, 0 -> -1.5 rad in 0.15 s
    a = answer_to(c, s, c.trajectory("right_arm", t, [arm(RSP=v) for v in rsp], lease_s=5.0))
    assert a.verdict is Verdict.SHAPED and 0.3 < a.amount < 1.0
    worst = [0.0]

    class Probe:
        name = "torque_probe"

        def step(self, now_s: float) -> None:
            worst[0] = max(worst[0], float(sup.status["max_torque_ratio"]))

    s.runner.add(Probe(), 0.005, 99)
    s.run(2.0)
    assert s.physics.data.joint("RSP").qpos[0] == pytest.approx(-1.5, abs=0.03)
    assert worst[0] <= 0.9
    assert sup.stats.vetoed_references == 0


def test_a_second_requester_cannot_take_an_owned_group(robot):
    s, sup, c = robot()
    answer_to(c, s, c.target("right_arm", arm(RSP=-0.3), lease_s=5.0))
    other = SupervisorClient.open("intruder", s.namespace, clock=lambda: s.runner.now_s)
    a = answer_to(other, s, other.target("right_arm", arm(RSP=-0.6)))
    assert a.verdict is Verdict.REFUSED and a.guarantee is Guarantee.OWNERSHIP and a.subject == "test"


def test_a_requester_that_goes_quiet_is_held_where_it_is(robot):
    s, sup, c = robot()
    answer_to(c, s, c.target("right_arm", arm(RSP=-1.4), speed_scale=0.6, lease_s=0.5))
    s.run(0.5)  # the lease runs out mid-motion: the requester has died
    s.run(1.5)
    held = s.physics.data.joint("RSP").qpos[0]
    assert -1.3 < held < -0.05  # stopped part-way, not carried on to the target
    assert sup.stats.held_stale == 1
    s.run(1.0)
    assert s.physics.data.joint("RSP").qpos[0] == pytest.approx(held, abs=0.02)
    assert not s.falls.fell


def test_estop_freezes_in_place_and_refuses_until_reset(robot):
    s, sup, c = robot()
    answer_to(c, s, c.target("right_arm", arm(RSP=-1.4), speed_scale=0.3, lease_s=10.0))
    s.run(0.4)
    answer_to(c, s, c.estop())
    frozen = s.physics.data.joint("RSP").qpos[0]
    s.run(1.0)
    assert s.physics.data.joint("RSP").qpos[0] == pytest.approx(frozen, abs=0.03)
    a = answer_to(c, s, c.target("right_arm", arm(RSP=-0.2), lease_s=10.0))
    assert a.guarantee is Guarantee.ESTOP
    answer_to(c, s, c.reset())
    assert answer_to(c, s, c.target("right_arm", arm(RSP=-0.2), lease_s=10.0)).verdict is Verdict.ACCEPTED


def test_the_thesis_tmp_can_be_selected(robot):
    s, sup, c = robot("tmp")
    answer_to(c, s, c.target("right_arm", arm(RSP=-0.8), lease_s=5.0))
    s.run(2.0)
    assert s.physics.data.joint("RSP").qpos[0] == pytest.approx(-0.8, abs=0.02)


def test_status_reports_margins_and_owners(robot):
    s, sup, c = robot()
    answer_to(c, s, c.target("head", {"NKY": 0.3, "NK1": 0.0, "NK2": 0.0}, lease_s=5.0))
    s.run(0.2)
    st = c.status()
    assert st["com_margin_m"] > 0.02 and st["zmp_margin_m"] > 0.0
    assert st["min_self_distance_m"] > 0.0
    assert 0.0 < st["max_torque_ratio"] < 0.9
    assert bytes(st["owners"][6]) == b"test"
    # The foot FT sensors' centre of pressure agrees with the model's ZMP for a robot standing still.
    assert st["zmp_disagreement_m"] < 0.02


def test_groups_moving_together_are_judged_as_one_whole_body_path(robot):
    """An arm raised to the face while the head turns back: the arm's path alone, against the head
    held where it starts, ends in the neck (refused, nothing moves); sent as one trajectory with the
    head, the whole-body path clears, is accepted and both groups arrive together."""
    s, sup, c = robot()
    head0 = {"NKY": -0.32, "NK1": 0.42, "NK2": 0.25}
    head1 = {"NKY": 0.0, "NK1": 0.0, "NK2": 0.0}
    raised = arm(RSP=-1.51, RSR=-0.10, RSY=0.47, REB=-2.17)
    assert answer_to(c, s, c.target("head", head0, lease_s=20.0)).verdict is Verdict.ACCEPTED
    s.run(2.0)
    start = arm()
    t = np.linspace(0.1, 4.0, 40)
    x = t / t[-1]

    def between(a: dict[str, float], b: dict[str, float], k: float) -> dict[str, float]:
        return {j: a[j] + k * (b[j] - a[j]) for j in a}

    arm_alone = answer_to(c, s, c.trajectory("right_arm", t, [between(start, raised, k) for k in x], lease_s=20.0))
    assert arm_alone.verdict is Verdict.REFUSED and arm_alone.guarantee is Guarantee.SELF_COLLISION
    assert "NK2" in arm_alone.subject
    s.run(0.5)
    assert s.physics.data.joint("RSP").qpos[0] == pytest.approx(HOME_POSTURE.get("RSP", 0.0), abs=0.02)

    together = [{**between(start, raised, k), **between(head0, head1, k)} for k in x]
    a = answer_to(c, s, c.trajectory("right_arm", t, together, lease_s=20.0, with_groups=("head",)))
    assert a.verdict in (Verdict.ACCEPTED, Verdict.SHAPED), a
    assert "right_arm + head" in a.detail
    s.run(t[-1] / (a.amount if a.verdict is Verdict.SHAPED else 1.0) + 1.0)
    for j, v in {**raised, **head1}.items():
        assert s.physics.data.joint(j).qpos[0] == pytest.approx(v, abs=0.03), j
    assert sup.stats.vetoed_references == 0 and not s.falls.fell


def test_a_companion_group_owned_by_another_requester_refuses_the_whole_trajectory(robot):
    s, sup, c = robot()
    other = SupervisorClient.open("gaze", s.namespace, clock=lambda: s.runner.now_s)
    assert answer_to(other, s, other.target("head", {"NKY": 0.2, "NK1": 0.0, "NK2": 0.0}, lease_s=20.0)).verdict is (
        Verdict.ACCEPTED
    )
    t = [0.5, 1.0]
    points = [{**arm(RSP=-0.2 * k), "NKY": 0.0, "NK1": 0.0, "NK2": 0.0} for k in (1, 2)]
    a = answer_to(c, s, c.trajectory("right_arm", t, points, lease_s=5.0, with_groups=("head",)))
    assert a.verdict is Verdict.REFUSED and a.guarantee is Guarantee.OWNERSHIP and a.subject == "gaze"
    s.run(1.5)
    assert s.physics.data.joint("RSP").qpos[0] == pytest.approx(HOME_POSTURE.get("RSP", 0.0), abs=0.02)
