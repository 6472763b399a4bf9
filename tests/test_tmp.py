"""The thesis's on-line trapezoidal motion profile (supervisor.tmp): limits, no overshoot, timing."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from supervisor.tmp import TmpLimits, TrapezoidalProfile

TAU = 0.005  # the supervisor's 200 Hz cycle
EPS = 1e-9


def run(profile: TrapezoidalProfile, start, goal, max_steps: int, time_scale: float = 1.0):
    """Reset to `start` = (q, v), step toward a static goal until settled or `max_steps`.

    Returns positions and velocities, row 0 being the start. The TMP's state is (q, v) alone, so
    starting from the last row of a previous run continues that run.
    """
    profile.reset(*start)
    qs, vs = [np.array(start[0], float)], [np.array(start[1], float)]
    for _ in range(max_steps):
        q, v = profile.step(goal, TAU, time_scale)
        qs.append(q)
        vs.append(v)
        if profile.is_settled:
            break
    return np.array(qs), np.array(vs)


def assert_within_limits(qs, vs, v_max, a_max, tau=TAU):
    assert np.all(np.abs(vs) <= v_max * (1 + EPS) + EPS)
    assert np.all(np.abs(np.diff(vs, axis=0)) <= a_max * tau * (1 + EPS) + EPS)
    # The positions sent to the robot, not only the reported velocity, must honour the limits.
    v_fd = np.diff(qs, axis=0) / tau
    assert np.all(np.abs(v_fd) <= v_max * (1 + EPS) + EPS)
    assert np.all(np.abs(np.diff(v_fd, axis=0)) <= a_max * tau * (1 + EPS) + EPS)


def min_time(d: float, v_max: float, a_max: float) -> float:
    """Minimum rest-to-rest time over distance d under v_max, a_max (trapezoid or triangle)."""
    if d >= v_max * v_max / a_max:
        return d / v_max + v_max / a_max
    return 2.0 * np.sqrt(d / a_max)


@pytest.mark.parametrize("seed", range(4))
def test_static_goal_is_reached_without_overshoot_within_limits(seed):
    rng = np.random.default_rng(seed)
    n = 200
    v_max = 10 ** rng.uniform(-1.0, 1.0, n)
    a_max = 10 ** rng.uniform(0.3, 2.0, n)
    q0 = rng.uniform(-2.0, 2.0, n)
    d = rng.uniform(-2.0, 2.0, n)
    # A quarter of the moves are within a few cycles of acceleration (the snap region).
    short = rng.random(n) < 0.25
    d[short] *= a_max[short] * TAU * TAU * 3.0
    goal = q0 + d
    u = np.sign(d)
    # Start at rest, moving away from the goal, or moving toward it slowly enough to stop.
    speed = rng.uniform(0.0, 1.0, n) * v_max
    kind = rng.integers(0, 3, n)
    can_stop = speed**2 / (2 * a_max) + 2 * speed * TAU <= np.abs(d)
    v0 = np.select([kind == 1, (kind == 2) & can_stop], [-u * speed, u * speed], 0.0)

    profile = TrapezoidalProfile(TmpLimits(v_max, a_max))
    qs, vs = run(profile, (q0, v0), goal, max_steps=5000)

    assert profile.is_settled
    np.testing.assert_array_equal(qs[-1], goal)
    np.testing.assert_array_equal(vs[-1], 0.0)
    assert np.all((qs - goal) * u <= EPS), "a joint passed its goal"
    assert_within_limits(qs, vs, v_max, a_max)


@settings(max_examples=100, deadline=None)
@given(v_max=st.floats(0.2, 20.0), a_max=st.floats(1.0, 200.0), d=st.floats(-2.0, 2.0), v_frac=st.floats(-1.0, 1.0))
def test_single_joint_property(v_max, a_max, d, v_frac):
    """Any limits, any distance, any start velocity that can still stop before the goal."""
    v0 = v_frac * v_max
    if np.sign(v0) == np.sign(d) and v0 * v0 / (2 * a_max) + 2 * abs(v0) * TAU > abs(d):
        v0 = 0.0
    profile = TrapezoidalProfile(TmpLimits(np.array([v_max]), np.array([a_max])))
    bound = abs(v0) / a_max + min_time(abs(d) + v0 * v0 / a_max, v_max, a_max)
    qs, vs = run(profile, ([0.0], [v0]), [d], max_steps=int(bound / TAU) + 10)
    assert profile.is_settled and qs[-1, 0] == d
    assert np.all((qs[:, 0] - d) * np.sign(d) <= EPS)
    assert_within_limits(qs, vs, v_max, a_max)


def test_short_move_is_a_triangle_with_the_analytic_peak():
    v_max, a_max = 2.0, 4.0
    for d in (0.01, 0.1, 0.5, 0.9):  # all below v_max^2 / a_max = 1.0
        profile = TrapezoidalProfile(TmpLimits(np.array([v_max]), np.array([a_max])))
        _, vs = run(profile, ([0.0], [0.0]), [d], max_steps=2000)
        peak = vs[:, 0].max()
        assert peak < v_max
        assert peak == pytest.approx(np.sqrt(a_max * d), abs=a_max * TAU)


def test_long_move_cruises_at_v_max():
    profile = TrapezoidalProfile(TmpLimits(np.array([1.0]), np.array([4.0])))
    _, vs = run(profile, ([0.0], [0.0]), [2.0], max_steps=2000)
    cruise = np.isclose(vs[:, 0], 1.0)
    # 2 rad at 1 rad/s with 0.25 s ramps: about 1.75 s at v_max.
    assert cruise.sum() * TAU == pytest.approx(1.75, abs=2 * TAU)


@pytest.mark.parametrize(
    "d, v_max, a_max",
    [(0.002, 2.0, 4.0), (0.3, 2.0, 4.0), (1.0, 2.0, 4.0), (2.5, 1.0, 8.0), (1.5, 0.2, 50.0), (3.0, 6.0, 2.0)],
)
def test_arrival_time_is_close_to_the_analytic_minimum(d, v_max, a_max):
    profile = TrapezoidalProfile(TmpLimits(np.array([v_max]), np.array([a_max])))
    qs, _ = run(profile, ([0.0], [0.0]), [d], max_steps=10000)
    t_arrive = (len(qs) - 1) * TAU
    t_min = min_time(d, v_max, a_max)
    assert t_min - TAU <= t_arrive <= t_min + 2 * TAU


def test_start_moving_away_from_the_goal_brakes_reverses_and_arrives_in_minimum_time():
    v_max, a_max, v0, d = 2.0, 4.0, -1.5, 1.0
    profile = TrapezoidalProfile(TmpLimits(np.array([v_max]), np.array([a_max])))
    qs, vs = run(profile, ([0.0], [v0]), [d], max_steps=5000)
    assert qs[:, 0].min() == pytest.approx(-v0 * v0 / (2 * a_max), abs=abs(v0) * TAU)
    assert np.all(qs[:, 0] <= d) and qs[-1, 0] == d
    assert_within_limits(qs, vs, v_max, a_max)
    t_min = abs(v0) / a_max + min_time(d + v0 * v0 / (2 * a_max), v_max, a_max)
    assert (len(qs) - 1) * TAU == pytest.approx(t_min, abs=2 * TAU)


@pytest.mark.parametrize("w, v_max, a_max", [(1.0, 2.0, 4.0), (1.9, 2.0, 4.0), (0.5, 1.0, 20.0), (0.3, 5.0, 2.0)])
def test_ramp_goal_is_tracked_with_bounded_lag(w, v_max, a_max):
    profile = TrapezoidalProfile(TmpLimits(np.array([v_max]), np.array([a_max])))
    profile.reset([0.0])
    qs, vs, goals = [np.zeros(1)], [np.zeros(1)], [0.0]
    for k in range(1, 3000):
        goals.append(w * k * TAU)
        q, v = profile.step([goals[-1]], TAU)
        qs.append(q)
        vs.append(v)
    qs, vs, lag = np.array(qs), np.array(vs), np.array(goals) - np.array(qs)[:, 0]
    assert_within_limits(qs, vs, v_max, a_max)
    # Planning to stop at the goal every cycle, it trails a ramp by the braking distance.
    bound = w * w / (2 * a_max) + w * TAU
    assert lag.max() <= bound + EPS
    assert lag[-1] == pytest.approx(w * w / (2 * a_max), abs=w * TAU)
    assert vs[-1, 0] == pytest.approx(w)


@pytest.mark.parametrize("seed", range(3))
def test_sinusoid_goal_is_tracked_within_limits(seed):
    rng = np.random.default_rng(seed)
    n = 30
    v_max = 10 ** rng.uniform(-0.5, 1.0, n)
    a_max = 10 ** rng.uniform(0.0, 1.5, n)
    omega = 2 * np.pi * 10 ** rng.uniform(-1.0, 0.3, n)
    # Feasible sinusoids: peak goal velocity and acceleration below the limits.
    amp = rng.uniform(0.05, 0.9, n) * np.minimum(v_max / omega, a_max / omega**2)
    profile = TrapezoidalProfile(TmpLimits(v_max, a_max))
    profile.reset(np.zeros(n))
    steps = int(3 * (2 * np.pi / omega.min()) / TAU)
    t = np.arange(steps + 1) * TAU
    goals = amp * np.sin(np.outer(t, omega))
    qs, vs = [np.zeros(n)], [np.zeros(n)]
    for k in range(1, steps + 1):
        q, v = profile.step(goals[k], TAU)
        qs.append(q)
        vs.append(v)
    qs, vs = np.array(qs), np.array(vs)
    assert_within_limits(qs, vs, v_max, a_max)
    w = amp * omega
    bound = w * w / (2 * a_max) + w * TAU
    after_first_period = t[:, None] >= 2 * np.pi / omega
    err = np.where(after_first_period, np.abs(goals - qs), 0.0)
    assert np.all(err.max(axis=0) <= bound)


def test_goal_jumping_mid_motion_is_replanned_from_the_current_state():
    v_max, a_max = 2.0, 4.0
    profile = TrapezoidalProfile(TmpLimits(np.array([v_max]), np.array([a_max])))
    q1, v1 = run(profile, ([0.0], [0.0]), [2.0], max_steps=100)  # 0.5 s: at v_max toward 2.0
    assert v1[-1, 0] == v_max and not profile.is_settled
    q2, v2 = run(profile, (q1[-1], v1[-1]), [-0.5], max_steps=5000)
    assert profile.is_settled and q2[-1, 0] == -0.5
    assert np.all(q2[:, 0] >= -0.5)  # it swings round and stops on the new goal, not past it
    assert q2[:, 0].max() == pytest.approx(q1[-1, 0] + v_max**2 / (2 * a_max), abs=v_max * TAU)
    assert_within_limits(np.vstack([q1, q2[1:]]), np.vstack([v1, v2[1:]]), v_max, a_max)


def test_joints_are_independent():
    v_max, a_max = np.array([1.0, 3.0, 0.5]), np.array([2.0, 10.0, 1.0])
    goal = np.array([0.7, -1.2, 0.05])
    together = TrapezoidalProfile(TmpLimits(v_max, a_max))
    q_all, _ = run(together, (np.zeros(3), np.zeros(3)), goal, max_steps=2000)
    for j in range(3):
        alone = TrapezoidalProfile(TmpLimits(v_max[j : j + 1], a_max[j : j + 1]))
        q_one, _ = run(alone, ([0.0], [0.0]), goal[j : j + 1], max_steps=2000)
        settled_at = len(q_one) - 1
        np.testing.assert_array_equal(q_all[: len(q_one), j], q_one[:, 0])
        assert np.all(q_all[settled_at:, j] == goal[j])


@pytest.mark.parametrize("s", [0.5, 0.25])
def test_time_scale_slows_the_motion_by_one_over_s(s):
    limits = TmpLimits(np.array([2.0]), np.array([4.0]))
    times = []
    for scale in (1.0, s):
        profile = TrapezoidalProfile(limits)
        qs, vs = run(profile, ([0.0], [0.0]), [1.5], max_steps=10000, time_scale=scale)
        assert_within_limits(qs, vs, 2.0 * scale, 4.0 * scale * scale)
        times.append((len(qs) - 1) * TAU)
    assert times[1] == pytest.approx(times[0] / s, abs=2 * TAU)


def test_time_scale_dropped_near_the_goal_brakes_hard_enough_not_to_overshoot():
    v_max, a_max = 2.0, 4.0
    profile = TrapezoidalProfile(TmpLimits(np.array([v_max]), np.array([a_max])))
    q1, v1 = run(profile, ([0.0], [0.0]), [1.5], max_steps=145)
    assert v1[-1, 0] == v_max and 1.5 - q1[-1, 0] < 0.6  # braking at a_max starts 0.5 rad out
    # At 0.2 the scaled a_max (0.16 rad/s^2) would need 12.5 rad to stop.
    q2, v2 = run(profile, (q1[-1], v1[-1]), [1.5], max_steps=5000, time_scale=0.2)
    assert profile.is_settled and np.all(q2[:, 0] <= 1.5)
    assert_within_limits(np.vstack([q1, q2[1:]]), np.vstack([v1, v2[1:]]), v_max, a_max)


def test_is_settled_only_on_the_goal_at_rest():
    profile = TrapezoidalProfile(TmpLimits(np.array([1.0, 1.0]), np.array([2.0, 2.0])))
    profile.reset([0.0, 0.0])
    assert not profile.is_settled
    profile.step([0.0, 0.0], TAU)
    assert profile.is_settled
    profile.step([0.0, 0.3], TAU)
    assert not profile.is_settled


@pytest.mark.parametrize(
    "goal, match",
    [
        ([0.0, np.nan, 0.0], r"goal of joint 1 \(RHY\) is nan"),
        ([0.0, 0.0, np.inf], r"goal of joint 2 \(RHR\) is inf"),
        ([0.0, 0.0], r"shape \(3,\)"),
        ([[0.0, 0.0, 0.0]], r"shape \(3,\)"),
        (["a", 0.0, 0.0], r"must be 3 numbers"),
    ],
)
def test_bad_goal_raises_and_changes_nothing(goal, match):
    profile = TrapezoidalProfile(TmpLimits(np.ones(3), np.ones(3), ("WST", "RHY", "RHR")))
    profile.reset([0.1, 0.2, 0.3], [0.0, 0.5, 0.0])
    with pytest.raises(ValueError, match=match):
        profile.step(goal, TAU)
    q, v = profile.step([0.1, 0.2, 0.3], TAU)
    assert q[0] == 0.1 and v[1] < 0.5  # continued from the state before the bad call


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(v_max=[1.0, 0.0], a_max=[1.0, 1.0]), r"v_max of joint 1 is 0\.0: must be > 0"),
        (dict(v_max=[1.0, 1.0], a_max=[-2.0, 1.0]), r"a_max of joint 0 is -2\.0"),
        (dict(v_max=[1.0, np.nan], a_max=[1.0, 1.0]), r"v_max of joint 1 is nan"),
        (dict(v_max=[1.0, 1.0], a_max=[1.0]), r"a_max must have shape \(2,\)"),
        (dict(v_max=[1.0, 1.0], a_max=[1.0, 1.0], names=("A",)), r"names has 1 entries for 2"),
    ],
)
def test_bad_limits_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TmpLimits(**kwargs)


def test_bad_tau_and_time_scale_raise():
    profile = TrapezoidalProfile(TmpLimits(np.ones(1), np.ones(1)))
    profile.reset([0.0])
    for tau in (0.0, -0.005, np.nan):
        with pytest.raises(ValueError, match="tau"):
            profile.step([1.0], tau)
    for s in (0.0, 1.5, np.inf):
        with pytest.raises(ValueError, match="time_scale"):
            profile.step([1.0], TAU, s)
