"""Keyframe motion: the file format and its errors, the quintic interpolation, wave.yaml through the supervisor."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lowlevel.config_files import ConfigError
from lowlevel.joints import HOME_POSTURE
from motion.ik import robot_frame_configuration
from motion.keyframes import KeyframeMotion, keyframes_from_text, load_keyframes, play
from supervisor.otg import limits_from_mjcf
from supervisor.requests import GROUPS, MAX_POINTS
from supervisor.self_collision import SelfCollisionGuard

WAVE = Path(__file__).resolve().parents[1] / "missions" / "keyframes" / "wave.yaml"
ARM = GROUPS["right_arm"]
HOME_ARM = {j: HOME_POSTURE.get(j, 0.0) for j in ARM}


def motion(times, values, stops=None) -> KeyframeMotion:
    """A one-joint (REB) motion in the right arm group."""
    stops = stops or [False] * len(times)
    return KeyframeMotion(
        "m", "", ("right_arm",), np.array(times, float), tuple({"REB": float(v)} for v in values), tuple(stops)
    )


keyframe_lists = st.integers(1, 6).flatmap(
    lambda n: st.tuples(
        st.lists(st.floats(0.1, 2.0), min_size=n, max_size=n),
        st.lists(st.floats(-2.3, 0.2), min_size=n, max_size=n),
        st.lists(st.booleans(), min_size=n, max_size=n),
        st.floats(-2.3, 0.2),
    )
)


@settings(max_examples=60, deadline=None)
@given(keyframe_lists)
def test_interpolation_is_continuous_in_position_velocity_and_acceleration(case):
    gaps, values, stops, start = case
    times = np.cumsum(gaps)
    spline = motion(times, values, stops).spline({**HOME_ARM, "REB": start})
    knots = spline.knots
    eps = 1e-7
    for d in range(3):
        left, right = spline.evaluate(knots - eps, d), spline.evaluate(knots + eps, d)
        scale = 1.0 + np.abs(spline.evaluate(knots, d)).max()
        # Across each key pose the value changes only by what eps of the next derivative allows.
        bound = 4 * eps * (1.0 + np.abs(spline.evaluate(np.linspace(0, knots[-1], 400), d + 1)).max())
        assert np.all(np.abs(left - right) <= bound * scale), f"derivative {d} jumps at a key pose"
    # It passes through every key pose at its time, starts and ends at rest.
    reb = ARM.index("REB")
    assert np.allclose(spline.evaluate(times)[:, reb], values)
    for d in (1, 2):
        assert np.allclose(spline.evaluate([0.0, knots[-1]], d), 0.0, atol=1e-9)
    # A stop key is a rest; and a joint never goes beyond the key poses around it (no overshoot).
    for t, stop in zip(times, stops):
        if stop:
            assert abs(spline.evaluate([t], 1)[0, reb]) < 1e-9
    samples = spline.evaluate(np.linspace(0, knots[-1], 2000))[:, reb]
    keys = np.array([start, *values])
    assert samples.min() >= keys.min() - 1e-9 and samples.max() <= keys.max() + 1e-9


def test_jerk_is_bounded_and_acceleration_zero_at_the_key_poses():
    m = motion([1.0, 1.5, 2.5], [-1.0, -1.3, -0.4])
    spline = m.spline(HOME_ARM)
    t = np.linspace(0, 2.5, 5001)
    jerk = spline.evaluate(t, 3)
    assert np.all(np.isfinite(jerk)) and np.abs(jerk).max() < 200.0
    assert np.allclose(spline.evaluate(spline.knots, 2), 0.0, atol=1e-9)


def test_a_joint_no_keyframe_names_holds_its_start_and_named_joints_carry_forward():
    m = keyframes_from_text(
        "name: m\ngroups: [right_arm]\nkeyframes:\n"
        "  - {time_s: 1.0, joints: {RSP: -0.5}}\n  - {time_s: 2.0, joints: {REB: -1.0}}\n"
    )
    start = {**HOME_ARM, "RWY": 0.3}
    table = m.key_table(start)
    assert table[2, ARM.index("RSP")] == -0.5  # carried from key 0 to key 1
    assert np.all(table[:, ARM.index("RWY")] == 0.3)
    traj = m.trajectory(start, period_s=0.1)
    assert traj.times_s[0] == pytest.approx(0.1) and traj.times_s[-1] == 2.0
    assert traj.positions[-1, ARM.index("REB")] == pytest.approx(-1.0)


def test_the_wave_file_loads_and_waves_within_the_supervisors_limits(robot):
    wave = load_keyframes(WAVE, robot)
    assert wave.groups == ("right_arm",)
    traj = wave.trajectory(HOME_ARM, robot=robot)
    assert len(traj.times_s) <= MAX_POINTS
    limits = limits_from_mjcf(robot.mjcf_path, traj.joint_names)
    assert np.all(np.abs(traj.velocities) <= limits.v_max) and np.all(np.abs(traj.accelerations) <= limits.a_max)
    assert np.allclose(traj.positions[-1], [HOME_ARM[j] for j in ARM])  # it ends at home
    guard = SelfCollisionGuard(robot)
    palm = []
    for posture in traj.postures():
        q = robot_frame_configuration(robot, {**HOME_POSTURE, **posture})
        assert guard.first_collision(q) is None
        robot.forward(q)
        palm.append(robot.frame_placement("rightPalm").translation.copy())
    palm = np.array(palm)
    shoulder = robot.frame_placement("Body_RSP").translation
    raised = palm[:, 2] > shoulder[2] + 0.1
    assert raised.any() and np.ptp(palm[raised, 1]) > 0.1  # the hand is up and swings side to side


def problems(text: str, robot=None) -> list[str]:
    with pytest.raises(ConfigError) as err:
        keyframes_from_text(text, "k.yaml", robot)
    return err.value.problems


def test_every_mistake_is_reported_at_once_with_file_line_and_column(robot):
    text = (
        "name: bad\n"
        "groups: [right_arm]\n"
        "keyframes:\n"
        "  - time_s: 1.0\n"
        "    joints: {RSP: -0.5, XYZ: 0.1}\n"
        "  - time_s: 0.5\n"
        "    joints: {LEB: -0.2}\n"
        "  - time_s: 2.0\n"
        "    joints: {REB: -3.0}\n"
    )
    found = problems(text, robot)
    assert len(found) == 4
    assert all(re.match(r"k\.yaml:\d+:\d+: ", p) for p in found)
    by_line = {int(p.split(":")[1]): p for p in found}
    assert "unknown joint 'XYZ'" in by_line[5]
    assert "must be later than 1 s" in by_line[6]
    assert "LEB is not in the groups" in by_line[7]
    assert "outside its limits" in by_line[9]


@pytest.mark.parametrize(
    "text, expected",
    [
        ("name: m\ngroups: [right_arm]\nkeyframes:\n  - {time_s: 1.0, joints: {RSP: .nan}}\n", "finite"),
        ("name: m\ngroups: [right_arm]\nkeyframes:\n  - {time_s: 1.0, joints: {RSP: '0.5'}}\n", "valid number"),
        ("name: m\ngroups: [arms]\nkeyframes:\n  - {time_s: 1.0, joints: {RSP: 0.5}}\n", "expected one of"),
        ("name: m\ngroups: [right_arm]\nkeyframes:\n  - {time_s: 0.0, joints: {RSP: 0.5}}\n", "greater than 0"),
        ("name: m\ngroups: [right_arm]\nkeyframes:\n  - {time_s: 1.0, joints: {RSP: 0.5}, hold: 1}\n", "unknown key"),
        ("name: m\ngroups: [right_arm]\nkeyframes: []\n", "at least 1"),
        ("groups: [right_arm]\nkeyframes:\n  - {time_s: 1.0, joints: {RSP: 0.5}}\n", "name: required"),
    ],
)
def test_bad_files_name_the_problem(text, expected):
    assert any(expected in p for p in problems(text)), problems(text)


def test_a_motion_too_fast_for_the_supervisor_is_refused_naming_the_joint(robot):
    m = motion([0.3], [-2.0])
    with pytest.raises(ValueError, match=r"REB would need a (speed|acceleration|jerk)"):
        m.trajectory(HOME_ARM, robot=robot)


def test_bad_trajectory_requests_are_value_errors():
    m = motion([1.0], [-1.0])
    with pytest.raises(ValueError, match="lacks RSP"):
        m.trajectory({"REB": -0.35})
    with pytest.raises(ValueError, match=f"exceed one request's {MAX_POINTS}"):
        motion([20.0], [-1.0]).trajectory(HOME_ARM, period_s=0.01)


class RecordingClient:
    """Stands in for a SupervisorClient: records the TRAJECTORY requests it is asked to send."""

    def __init__(self):
        self.sent = []

    def trajectory(self, group, times, postures, lease_s=0.5, with_groups=()):
        self.sent.append(((group, *with_groups), times, postures, lease_s))
        return len(self.sent)


def test_play_sends_one_trajectory_moving_every_group_leased_for_the_whole_motion():
    m = keyframes_from_text(
        "name: look\ngroups: [right_arm, head]\nkeyframes:\n"
        "  - {time_s: 1.0, joints: {RSP: -0.4, NKY: 0.3}}\n"
        "  - {time_s: 2.0, joints: {NKY: -0.3}}\n"
    )
    start = {**HOME_ARM, "NKY": 0.0, "NK1": 0.0, "NK2": 0.0}
    client = RecordingClient()
    seqs = play(client, m, start, period_s=0.05)
    assert seqs == {"right_arm": 1, "head": 1} and len(client.sent) == 1
    groups, times, postures, lease = client.sent[0]
    assert groups == ("right_arm", "head")
    assert lease >= m.duration_s and times[-1] == 2.0 and len(times) == len(postures) == 40
    assert all(tuple(p) == GROUPS["right_arm"] + GROUPS["head"] for p in postures)
    at = {t: postures[int(np.argmin(np.abs(np.array(times) - t)))]["NKY"] for t in (1.0, 2.0)}
    assert at[1.0] == pytest.approx(0.3) and at[2.0] == pytest.approx(-0.3)


@pytest.mark.slow  # about 9 s of simulated time through the whole stack: 20-60 s of wall time
def test_wave_plays_through_the_supervisor():
    from executive.sim_session import SimSession
    from sim_worlds.world_file import world_from_text
    from supervisor.client import SupervisorClient
    from supervisor.requests import Verdict

    session = SimSession(world_from_text("seed: 0\n"))
    try:
        session.attach_supervisor()
        client = SupervisorClient.open("keyframes", session.namespace, clock=lambda: session.runner.now_s)
        session.run(1.0)  # the daemon's startup hold
        wave = load_keyframes(WAVE)
        seqs = play(client, wave, HOME_ARM)
        session.run(0.05)
        answers = {a.request_seq: a for a in client.answers()}
        assert answers[seqs["right_arm"]].verdict is Verdict.ACCEPTED, answers[seqs["right_arm"]]
        session.run(2.0)  # mid-wave: the arm is up
        assert session.physics.data.joint("RSR").qpos[0] < -1.0
        session.run(wave.duration_s - 2.0 + 1.0)
        assert session.physics.data.joint("RSR").qpos[0] == pytest.approx(0.0, abs=0.05)
        assert not session.falls.fell
    finally:
        session.close()
