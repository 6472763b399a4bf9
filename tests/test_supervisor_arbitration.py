"""The supervisor's arbitration without a model or a simulation: owners, leases, validation, the
e-stop, silent boards, and the one refusal path clearing what a refusal stops."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lowlevel.joints import HUBO2PLUS_JOINTS, HUBO_JOINT_COUNT, JOINT_SLOTS
from sim_worlds.scene import ROBOT_MJCF
from supervisor.arbitration import GROUP_INDEX, Arbiter, Breach, Stop
from supervisor.otg import limits_from_mjcf
from supervisor.requests import Guarantee, MotionRequest, RequestKind, Verdict


@pytest.fixture
def arbiter() -> Arbiter:
    limits = limits_from_mjcf(ROBOT_MJCF, HUBO2PLUS_JOINTS)
    arb = Arbiter(np.asarray(limits.q_min), np.asarray(limits.q_max))
    arb.start(np.zeros(len(HUBO2PLUS_JOINTS)))
    return arb


def posture(**joints: float) -> np.ndarray:
    p = np.zeros((1, HUBO_JOINT_COUNT))
    for name, value in joints.items():
        p[0, JOINT_SLOTS[name]] = value
    return p


def target(requester: str, group: str = "right_arm", lease_s: float = 1.0, **joints: float) -> MotionRequest:
    return MotionRequest(requester, RequestKind.TARGET, group, np.zeros(1), posture(**joints), lease_s=lease_s, seq=7)


def take(arb: Arbiter, now_s: float, req: MotionRequest) -> None:
    """What the supervisor does with an admitted target once its checks pass."""
    assert arb.admit(now_s, req) is None
    assert req.group is not None
    arb.take_target(now_s, req, req.group, arb.postures_of(req, (req.group,))[-1])


def test_an_owned_group_is_refused_to_another_requester_until_its_lease_runs_out(arbiter):
    take(arbiter, 0.0, target("grasp", RSP=-0.3, lease_s=1.0))
    refused = arbiter.admit(0.5, target("wave", RSP=-0.1))
    assert refused is not None and refused.verdict is Verdict.REFUSED
    assert refused.guarantee is Guarantee.OWNERSHIP and refused.subject == "grasp"
    assert "owned by 'grasp' for 0.50 s more" in refused.detail
    assert arbiter.admit(0.5, target("grasp", RSP=-0.1)) is None  # its owner may change its motion
    assert arbiter.admit(1.5, target("wave", RSP=-0.1)) is None  # lease over: anyone may take it


def test_a_quiet_owner_is_told_and_its_group_holds_where_it_is(arbiter):
    take(arbiter, 0.0, target("grasp", RSP=-0.3, lease_s=1.0))
    arbiter.reference[GROUP_INDEX["right_arm"]] = -0.1  # part of the way
    assert arbiter.expire(0.9) == []
    told = arbiter.expire(1.0)
    assert [(a.requester, a.guarantee, a.subject) for a in told] == [("grasp", Guarantee.OWNERSHIP, "right_arm")]
    assert "'grasp' went quiet: right_arm holds where it is" in told[0].detail
    g = arbiter.groups["right_arm"]
    assert g.owner == "" and g.lease_until == -math.inf
    np.testing.assert_array_equal(arbiter.goal[GROUP_INDEX["right_arm"]], -0.1)


@pytest.mark.parametrize(
    ("joints", "guarantee", "subject", "words"),
    [
        ({"REB": math.nan}, Guarantee.INPUT, "REB", "REB is nan at point 0"),
        ({"RSP": -9.0}, Guarantee.JOINT_LIMITS, "RSP", "RSP = -9.0000 rad at point 0 is outside"),
    ],
)
def test_bad_points_are_refused_naming_the_joint_and_nothing_changes(arbiter, joints, guarantee, subject, words):
    goal = arbiter.goal.copy()
    refused = arbiter.admit(0.0, target("grasp", **joints))
    assert refused is not None and refused.guarantee is guarantee and refused.subject == subject
    assert words in refused.detail and refused.request_seq == 7
    if guarantee is Guarantee.JOINT_LIMITS:
        assert refused.amount > 5.0  # by how much
    np.testing.assert_array_equal(arbiter.goal, goal)
    assert arbiter.groups["right_arm"].owner == ""


def test_unknown_groups_two_target_postures_and_bad_times_are_refused(arbiter):
    unknown = arbiter.admit(0.0, MotionRequest("x", RequestKind.TARGET, "tail", postures=posture()))
    assert (
        unknown is not None and unknown.guarantee is Guarantee.INPUT and "unknown joint group 'tail'" in unknown.detail
    )
    two = MotionRequest("x", RequestKind.TARGET, "head", np.zeros(2), np.zeros((2, HUBO_JOINT_COUNT)))
    refused = arbiter.admit(0.0, two)
    assert refused is not None and "TARGET takes one posture, got 2" in refused.detail
    backwards = MotionRequest("x", RequestKind.TRAJECTORY, "head", np.array([0.5, 0.2]), np.zeros((2, 42)))
    refused = arbiter.admit(0.0, backwards)
    assert refused is not None and "trajectory times must be finite, start at >= 0 and increase" in refused.detail


def test_estop_freezes_every_goal_and_refuses_motion_until_reset(arbiter):
    take(arbiter, 0.0, target("grasp", RSP=-0.3, lease_s=5.0))
    stop = arbiter.admit(0.1, MotionRequest("operator", RequestKind.ESTOP))
    assert stop is not None and stop.verdict is Verdict.ACCEPTED
    np.testing.assert_array_equal(arbiter.goal, arbiter.reference)
    refused = arbiter.admit(0.2, target("grasp", RSP=-0.2))
    assert refused is not None and refused.guarantee is Guarantee.ESTOP
    arbiter.admit(0.3, MotionRequest("operator", RequestKind.RESET))
    assert arbiter.admit(0.4, target("grasp", RSP=-0.2)) is None


def test_refusing_a_new_request_leaves_the_running_motion_but_a_refused_stream_ends(arbiter):
    take(arbiter, 0.0, target("grasp", RSP=-0.3, lease_s=5.0))
    heading = arbiter.goal.copy()
    arbiter.refuse(8, "grasp", Breach(Guarantee.TORQUE, "too heavy", "RSP", 1.2), "right_arm")
    np.testing.assert_array_equal(arbiter.goal, heading)
    legs = arbiter.groups["legs"]
    legs.stream, legs.stream_note = np.full(12, 0.1), ("accepted",)
    arbiter.goal[GROUP_INDEX["legs"]] = 0.1
    answer = arbiter.refuse(
        9, "walker", Breach(Guarantee.BALANCE, "ZMP out", "measured ZMP", 0.02), "legs", Stop.STREAM
    )
    assert (answer.verdict, answer.guarantee, answer.subject, answer.amount) == (
        Verdict.REFUSED,
        Guarantee.BALANCE,
        "measured ZMP",
        0.02,
    )
    assert legs.stream is None and legs.stream_note == ()
    np.testing.assert_array_equal(arbiter.goal[GROUP_INDEX["legs"]], arbiter.reference[GROUP_INDEX["legs"]])


def test_a_board_gone_silent_stops_its_groups_naming_it_and_refuses_their_motions(arbiter):
    take(arbiter, 0.0, target("grasp", RSP=-0.3, lease_s=5.0))
    take(arbiter, 0.0, target("look", "head", lease_s=5.0, NKY=0.2))
    told = arbiter.set_silent({"RSP": "JMC8 (0x08)", "RSR": "JMC8 (0x08)"})
    assert [(a.requester, a.guarantee, a.subject) for a in told] == [("grasp", Guarantee.BOARD, "JMC8 (0x08)")]
    assert "board JMC8 (0x08) went silent (no encoder for RSP): motion of right_arm stopped" in told[0].detail
    arm = GROUP_INDEX["right_arm"]
    np.testing.assert_array_equal(arbiter.goal[arm], arbiter.reference[arm])  # holds where it is
    assert arbiter.goal[GROUP_INDEX["head"]][0] == 0.2  # the head's board still answers: it goes on
    refused = arbiter.admit(0.1, target("grasp", RWY=0.1))
    assert refused is not None and refused.guarantee is Guarantee.BOARD and refused.subject == "JMC8 (0x08)"
    assert arbiter.set_silent({"RSP": "JMC8 (0x08)", "RSR": "JMC8 (0x08)"}) == []  # told once
    arbiter.set_silent({})
    assert arbiter.admit(0.2, target("grasp", RWY=0.1)) is None  # the board is back


def test_a_hold_tells_only_the_owners_of_moving_groups(arbiter):
    take(arbiter, 0.0, target("grasp", RSP=-0.3, lease_s=5.0))
    take(arbiter, 0.0, target("look", "head", lease_s=5.0))
    v = np.zeros(len(HUBO2PLUS_JOINTS))
    v[GROUP_INDEX["right_arm"][0]] = 0.4  # the arm is on its way; the head is where it was sent
    told = arbiter.stop_all(Breach(Guarantee.SELF_COLLISION, "RSR and Body_Torso touch", "RSR-Body_Torso"), v)
    assert [a.requester for a in told] == ["grasp"]
    assert told[0].detail == "motion of right_arm stopped: RSR and Body_Torso touch"
    np.testing.assert_array_equal(arbiter.goal, arbiter.reference)


def trajectory(requester: str, with_groups: tuple[str, ...], **joints: float) -> MotionRequest:
    return MotionRequest(
        requester,
        RequestKind.TRAJECTORY,
        "right_arm",
        np.array([0.5]),
        posture(**joints),
        seq=9,
        with_groups=with_groups,
    )


def test_a_trajectory_s_companion_groups_cross_the_wire_and_are_admitted_like_its_own(arbiter):
    req = trajectory("release", ("waist", "head"), RSP=-0.2, WST=0.1, NKY=0.1)
    back = MotionRequest.from_bytes(req.to_bytes())
    assert back.with_groups == ("waist", "head") and back.group == "right_arm"
    assert arbiter.admit(0.0, back) is None
    path = arbiter.postures_of(back, ("right_arm", "waist", "head"))
    wst, nky = HUBO2PLUS_JOINTS.index("WST"), HUBO2PLUS_JOINTS.index("NKY")
    assert path[-1][wst] == pytest.approx(0.1) and path[-1][nky] == pytest.approx(0.1)
    assert arbiter.postures_of(back, ("right_arm",))[-1][wst] == 0.0  # alone, the waist holds


def test_a_bad_companion_group_refuses_the_whole_request_naming_it(arbiter):
    far = arbiter.admit(0.0, trajectory("release", ("head",), NKY=5.0))
    assert far is not None and far.guarantee is Guarantee.JOINT_LIMITS and far.subject == "NKY"
    take(arbiter, 0.0, target("gaze", group="head", NKY=0.1, lease_s=2.0))
    owned = arbiter.admit(0.5, trajectory("release", ("head",)))
    assert owned is not None and owned.guarantee is Guarantee.OWNERSHIP and owned.subject == "gaze"
    arbiter.set_silent({"WST": "BNO0"})
    silent = arbiter.admit(3.0, trajectory("release", ("waist",)))
    assert silent is not None and silent.guarantee is Guarantee.BOARD and "BNO0" in silent.detail
    as_target = MotionRequest("release", RequestKind.TARGET, "right_arm", np.zeros(1), posture(), with_groups=("head",))
    refused = arbiter.admit(3.0, as_target)
    assert refused is not None and refused.guarantee is Guarantee.INPUT and "TRAJECTORY" in refused.detail
    unknown = MotionRequest.from_bytes(trajectory("release", ()).to_bytes())
    unknown = MotionRequest(**{**unknown.__dict__, "with_groups": ("#15",)})
    bad = arbiter.admit(3.0, unknown)
    assert bad is not None and bad.guarantee is Guarantee.INPUT and "#15" in bad.detail
