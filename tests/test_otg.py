"""Joint-space online trajectory generation (supervisor.otg, supervisor.limiters): every reference
within the joint limits, goals reached, the range kept although ruckig has no position limits."""

from __future__ import annotations

import textwrap

import numpy as np
import pytest
import ruckig

from lowlevel.joints import HUBO2PLUS_JOINTS
from sim_worlds.scene import ROBOT_MJCF
from supervisor.limiters import JointLimiter, TmpLimiter, make_limiter
from supervisor.otg import CLASS_DYNAMICS, JointLimits, LimiterError, RuckigLimiter, limits_from_mjcf

CYCLE = 0.005
BODY_JOINTS = HUBO2PLUS_JOINTS[:28]  # waist, legs, arms, neck: everything but the fingers
REL = 1e-6  # ruckig's own rounding on its limits


@pytest.fixture(scope="module")
def all_limits() -> JointLimits:
    return limits_from_mjcf(ROBOT_MJCF, HUBO2PLUS_JOINTS)


@pytest.fixture(scope="module")
def body_limits() -> JointLimits:
    return limits_from_mjcf(ROBOT_MJCF, BODY_JOINTS)


def simple_limits(n: int = 2, q_max0: float = 5.0) -> JointLimits:
    """Range +-5 rad (joint 0 up to q_max0), 3 rad/s, 5 rad/s^2, 50 rad/s^3."""
    q_max = np.full(n, 5.0)
    q_max[0] = q_max0
    return JointLimits(
        q_min=np.full(n, -5.0),
        q_max=q_max,
        v_max=np.full(n, 3.0),
        a_max=np.full(n, 5.0),
        j_max=np.full(n, 50.0),
        names=tuple(f"J{i}" for i in range(n)),
    )


def drive(limiter, goal_q, steps: int, goal_v=None, time_scale: float = 1.0, until_settled=True):
    """Step a limiter; returns the references (q, v, a) of each cycle, one row per cycle."""
    rows = []
    for _ in range(steps):
        rows.append(limiter.step(goal_q, goal_v, time_scale))
        if until_settled and limiter.is_settled:
            break
    q, v, a = (np.array(x) for x in zip(*rows))
    return q, v, a


def assert_positions_within_limits(q_start, q, limits: JointLimits, scale: float = 1.0):
    """Finite differences of the positions sent, from a start at rest: each is a weighted mean of
    the true derivative, so it must respect that derivative's limit."""
    qs = np.vstack([q_start, q_start, q_start, q])  # at rest before the first cycle
    v = np.diff(qs, axis=0) / CYCLE
    a = np.diff(qs, 2, axis=0) / CYCLE**2
    j = np.diff(qs, 3, axis=0) / CYCLE**3
    assert np.all(np.abs(v) <= limits.v_max * scale * (1 + REL) + 1e-9), "velocity limit"
    assert np.all(np.abs(a) <= limits.a_max * scale**2 * (1 + REL) + 1e-6), "acceleration limit"
    assert np.all(np.abs(j) <= limits.j_max * scale**3 * (1 + REL) + 1e-3), "jerk limit"
    assert np.all(qs >= limits.q_min - 1e-12) and np.all(qs <= limits.q_max + 1e-12), "range"


# --- limits_from_mjcf ------------------------------------------------------------------------


def test_limits_come_from_the_model(all_limits):
    lim = all_limits
    assert lim.names == HUBO2PLUS_JOINTS and lim.dofs == 38
    k = lim.names.index("RKN")
    assert (lim.q_min[k], lim.q_max[k]) == pytest.approx((np.deg2rad(-4), np.deg2rad(149)), abs=1e-9)
    assert lim.v_max[k] == 9.0 and lim.tau_max[k] == 95.0
    assert lim.a_max[k] == CLASS_DYNAMICS["leg"].a_max and lim.j_max[k] == CLASS_DYNAMICS["leg"].j_max
    w = lim.names.index("LWP")
    assert lim.q_min[w] == pytest.approx(np.deg2rad(-94), abs=1e-9)
    assert lim.a_max[w] == CLASS_DYNAMICS["wrist"].a_max
    # A finger is its actuator: RF1 drives the coupled knuckle RF1_k1.
    f = lim.names.index("RF1")
    assert (lim.q_min[f], lim.q_max[f]) == pytest.approx((np.deg2rad(-1), np.deg2rad(91)), abs=1e-9)
    assert lim.v_max[f] == 6.0 and lim.a_max[f] == CLASS_DYNAMICS["finger"].a_max
    assert lim.a_max[lim.names.index("WST")] == CLASS_DYNAMICS["waist"].a_max
    assert lim.a_max[lim.names.index("NK1")] == CLASS_DYNAMICS["neck"].a_max


def test_default_accelerations_are_gentle_for_a_40_kg_humanoid(all_limits):
    # At most a third of a second at full acceleration to reach the model's vmax: acceleration,
    # not the motors' vmax, is what bounds whole-limb moves.
    assert np.all(all_limits.v_max / all_limits.a_max >= 0.3)
    assert np.all(all_limits.a_max / all_limits.j_max >= 0.05)


def write_mjcf(tmp_path, body: str, compiler: str = '<compiler angle="radian"/>'):
    path = tmp_path / "m.xml"
    path.write_text(
        textwrap.dedent(f"""\
        <mujoco>{compiler}<worldbody><body childclass="arm">
        {body}
        </body></worldbody></mujoco>""")
    )
    return path


def test_degrees_and_childclass_are_honoured(tmp_path):
    path = write_mjcf(tmp_path, '<joint name="J" range="-90 45" user="2 10"/>', compiler="")
    lim = limits_from_mjcf(path, ["J"])
    assert (lim.q_min[0], lim.q_max[0]) == pytest.approx((-np.pi / 2, np.pi / 4))
    assert lim.a_max[0] == CLASS_DYNAMICS["arm"].a_max


@pytest.mark.parametrize(
    "body, name, match",
    [
        ('<joint name="J" range="0 1" user="2 10"/>', "K", "no joint or actuator named 'K'"),
        ('<joint name="J" user="2 10"/>', "J", "joint 'J' needs range"),
        ('<joint name="J" range="0 1"/>', "J", "joint 'J' needs user=\"vmax tau\""),
        ('<joint name="J" range="0 1" user="2 10" class="tail"/>', "J", "class 'tail'"),
        ('<joint name="J" range="1 0" user="2 10"/>', "J", r"q_min 1\.0 > q_max 0\.0"),
        ('<joint name="J" range="0 1" user="0 10"/>', "J", r"v_max of joint 0 \(J\) is 0\.0"),
    ],
)
def test_bad_model_entries_raise_naming_the_joint(tmp_path, body, name, match):
    with pytest.raises(ValueError, match=match):
        limits_from_mjcf(write_mjcf(tmp_path, body), [name])


# --- RuckigLimiter -----------------------------------------------------------------------------


def test_28_body_joints_reach_random_goals_within_limits(body_limits):
    rng = np.random.default_rng(7)
    lim = body_limits
    limiter = RuckigLimiter(lim.dofs, CYCLE, lim)
    for _ in range(3):
        start = rng.uniform(lim.q_min, lim.q_max)
        goal = rng.uniform(lim.q_min, lim.q_max)
        limiter.reset(start)
        q, v, a = drive(limiter, goal, steps=2000)
        assert limiter.is_settled
        np.testing.assert_allclose(q[-1], goal, atol=1e-9)
        np.testing.assert_allclose(v[-1], 0.0, atol=1e-9)
        assert_positions_within_limits(start, q, lim)
        # Time synchronisation: every joint arrives in the last few cycles, together.
        arrived = np.argmax(np.isclose(q, goal, atol=1e-9, rtol=0) & (np.abs(v) < 1e-9), axis=0)
        assert arrived.max() - arrived.min() <= 1


def test_reported_velocity_and_acceleration_match_the_positions(body_limits):
    limiter = RuckigLimiter(body_limits.dofs, CYCLE, body_limits)
    start = np.clip(np.zeros(body_limits.dofs), body_limits.q_min, body_limits.q_max)
    limiter.reset(start)
    q, v, a = drive(limiter, np.clip(start + 0.5, body_limits.q_min, body_limits.q_max), 2000)
    # Trapezoidal rule on the reported velocity recovers the positions (to second order).
    dq = np.diff(np.vstack([start, q]), axis=0)
    vv = np.vstack([np.zeros(body_limits.dofs), v])
    np.testing.assert_allclose(dq, 0.5 * (vv[1:] + vv[:-1]) * CYCLE, atol=body_limits.j_max.max() * CYCLE**3)
    assert np.all(np.abs(a) <= body_limits.a_max * (1 + REL))


def test_out_of_range_goals_are_clamped_and_the_range_is_never_left(body_limits):
    lim = body_limits
    limiter = RuckigLimiter(lim.dofs, CYCLE, lim)
    start = (lim.q_min + lim.q_max) / 2
    limiter.reset(start)
    goal = np.where(np.arange(lim.dofs) % 2 == 0, lim.q_max + 1.0, lim.q_min - 1.0)
    q, _, _ = drive(limiter, goal, steps=4000)
    assert limiter.is_settled
    np.testing.assert_allclose(q[-1], np.clip(goal, lim.q_min, lim.q_max), atol=1e-9)
    assert_positions_within_limits(start, q, lim)


@pytest.mark.parametrize("s", [0.5, 0.25])
def test_time_scale_slows_arrival_by_one_over_s(body_limits, s):
    lim = body_limits
    start = np.clip(np.zeros(lim.dofs), lim.q_min, lim.q_max)
    goal = np.clip(start + 0.4, lim.q_min, lim.q_max)
    cycles = []
    for scale in (1.0, s):
        limiter = RuckigLimiter(lim.dofs, CYCLE, lim)
        limiter.reset(start)
        q, _, _ = drive(limiter, goal, steps=10000, time_scale=scale)
        assert limiter.is_settled
        assert_positions_within_limits(start, q, lim, scale)
        cycles.append(len(q))
    assert cycles[1] == pytest.approx(cycles[0] / s, abs=2)


def test_goal_changed_mid_motion_is_followed_from_the_current_state(body_limits):
    lim = body_limits
    limiter = RuckigLimiter(lim.dofs, CYCLE, lim)
    start = np.clip(np.zeros(lim.dofs), lim.q_min, lim.q_max)
    limiter.reset(start)
    first = np.clip(start + 0.6, lim.q_min, lim.q_max)
    q1, v1, _ = drive(limiter, first, steps=60)
    assert not limiter.is_settled and np.abs(v1[-1]).max() > 0.5  # well under way
    second = np.clip(start - 0.3, lim.q_min, lim.q_max)
    q2, _, _ = drive(limiter, second, steps=4000)
    assert limiter.replanned is False and limiter.is_settled
    np.testing.assert_allclose(q2[-1], second, atol=1e-9)
    assert_positions_within_limits(start, np.vstack([q1, q2]), lim)


def test_streamed_goal_with_velocity_is_tracked_and_brakes_when_the_stream_stops():
    lim = simple_limits(1)
    limiter = RuckigLimiter(1, CYCLE, lim)
    limiter.reset([0.0])
    qs = []
    for k in range(1, 1001):  # a ramp at 0.4 rad/s, one goal per cycle, for 5 s
        q, v, _ = limiter.step([0.4 * k * CYCLE], [0.4])
        qs.append(q)
    lag = 0.4 * np.arange(1, 1001) * CYCLE - np.array(qs)[:, 0]
    assert 0.0 <= lag[-1] < 0.005 and lag[-1] < lag[len(lag) // 2]  # small, and still closing
    assert v[0] == pytest.approx(0.4, abs=0.01)
    # The same moving goal again and again (a stale stream): it must not run on at goal_v.
    q_stale, v_stale, _ = drive(limiter, [0.4 * k * CYCLE], 400, goal_v=[0.4])
    assert limiter.is_settled and v_stale[-1, 0] == 0.0
    assert q_stale[-1, 0] - q[0] < 0.4**2 / 5.0 + 0.4 * 5.0 / 50.0  # its braking distance
    assert_positions_within_limits(np.zeros(1), np.vstack([qs, q_stale]), lim)


def test_goal_velocity_toward_a_bound_is_capped_so_the_joint_can_stop():
    lim = simple_limits(1, q_max0=0.45)
    limiter = RuckigLimiter(1, CYCLE, lim)
    limiter.reset([0.3])
    q, _, _ = drive(limiter, [0.449], 400, goal_v=[3.0])
    assert limiter.is_settled
    assert q[:, 0].max() <= 0.45
    assert not limiter.excursion.any()


def test_time_scale_dropped_near_a_bound_still_keeps_the_range():
    lim = simple_limits(2, q_max0=0.45)
    limiter = RuckigLimiter(2, CYCLE, lim)
    limiter.reset([-1.5, 0.0])
    goal = [0.44, 0.0]
    q1, v1, _ = drive(limiter, goal, 150)
    assert v1[-1, 0] > 2.0  # fast, 0.75 rad from a goal 0.01 rad inside the bound
    # Braking at 0.2^2 a_max from here would run ~2.5 rad past the bound; the plan must not.
    q2, _, _ = drive(limiter, goal, 3000, time_scale=0.2)
    assert limiter.is_settled and not limiter.excursion.any()
    assert np.vstack([q1, q2])[:, 0].max() <= 0.44 + 1e-9
    assert_positions_within_limits(np.array([-1.5, 0.0]), np.vstack([q1, q2]), lim)


def test_a_synchronised_replan_that_would_leave_the_range_is_replanned_within_it():
    lim = simple_limits(2, q_max0=0.45)
    state = dict(q=[0.0, 0.0], v=[2.0, 0.0], a=[0.0, 0.0])
    goal = [-0.01, 3.0]  # joint 0 turns back while joint 1 sets a long synchronised duration
    # Plain ruckig, time-synchronised, would swing joint 0 past its bound here.
    otg, inp, out = ruckig.Ruckig(2, CYCLE), ruckig.InputParameter(2), ruckig.OutputParameter(2)
    inp.current_position, inp.current_velocity, inp.current_acceleration = state.values()
    inp.target_position = goal
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [3.0] * 2, [5.0] * 2, [50.0] * 2
    otg.update(inp, out)
    assert out.trajectory.position_extrema[0].max > 0.45
    limiter = RuckigLimiter(2, CYCLE, lim)
    limiter.reset(state["q"], state["v"], state["a"])
    q, _, _ = drive(limiter, goal, 2000)
    assert limiter.is_settled and q[:, 0].max() <= 0.45
    np.testing.assert_allclose(q[-1], goal, atol=1e-9)


def test_a_reset_state_too_fast_to_stop_in_range_is_reported():
    limiter = RuckigLimiter(1, CYCLE, simple_limits(1, q_max0=0.45))
    limiter.reset([0.4], [3.0])
    limiter.step([0.4])
    assert limiter.excursion[0] > 0.1


def _plain_ruckig_fails(inp_state, goal, lim: JointLimits, s: float) -> bool:
    """Whether ruckig, given the scaled limits as they are, cannot plan this state."""
    q, v, a = inp_state
    n = lim.dofs
    otg, inp, out = ruckig.Ruckig(n, CYCLE), ruckig.InputParameter(n), ruckig.OutputParameter(n)
    inp.current_position, inp.current_velocity, inp.current_acceleration = list(q), list(v), list(a)
    inp.target_position = list(goal)
    inp.max_velocity = list(lim.v_max * s)
    inp.max_acceleration = list(lim.a_max * s**2)
    inp.max_jerk = list(lim.j_max * s**3)
    try:
        return otg.update(inp, out) not in (ruckig.Result.Working, ruckig.Result.Finished)
    except (ruckig.RuckigError, ValueError):
        return True


def test_a_time_scale_dropped_mid_motion_brakes_at_the_full_limits_into_the_slowed_ones(all_limits):
    # Every joint under way to a goal when the scale drops to 0.02 (a slow request on another
    # group, the torque guard): plain ruckig with the scaled limits cannot brake that state (the
    # failure that ended runs with a traceback); the limiter brakes at the full limits instead.
    lim, n = all_limits, all_limits.dofs
    rng = np.random.default_rng(3)
    q0 = lim.q_min + rng.uniform(0.3, 0.7, n) * (lim.q_max - lim.q_min)
    goal = lim.q_min + rng.uniform(0.3, 0.7, n) * (lim.q_max - lim.q_min)
    limiter = RuckigLimiter(n, CYCLE, lim)
    limiter.reset(q0)
    q1, v1, a1 = drive(limiter, goal, 60, until_settled=False)
    s = 0.02
    assert _plain_ruckig_fails((q1[-1], v1[-1], a1[-1]), goal, lim, s)
    q, v, a = drive(limiter, goal, 400, time_scale=s, until_settled=False)
    # Every joint within its scaled limits after about the time braking at the full limits
    # takes (|v| / a_max, plus the jerk's ramps from full acceleration to full deceleration and
    # back), and the full limits and the range kept all along.
    brake_s = float(np.max(np.abs(v1[-1]) / lim.a_max + 3.0 * lim.a_max / lim.j_max))
    inside = np.flatnonzero(np.all(np.abs(v) <= s * lim.v_max * (1 + REL) + 1e-9, axis=1))
    assert inside.size and inside[0] * CYCLE < 1.5 * brake_s
    assert_positions_within_limits(q0, np.vstack([q1, q]), lim)


@pytest.mark.parametrize("s", [1.0, 0.3, 0.05])
def test_a_measured_state_beyond_the_limits_is_braked_into_them(all_limits, s):
    # After a push the measured state can be beyond every limit: the limiter plans from it.
    lim, n = all_limits, all_limits.dofs
    q0 = 0.5 * (lim.q_min + lim.q_max)
    limiter = RuckigLimiter(n, CYCLE, lim)
    limiter.reset(q0, 2.5 * lim.v_max * np.cos(np.arange(n)) * 0.2, 2.0 * lim.a_max * np.sin(np.arange(n)))
    _, v, _ = drive(limiter, q0, 4000, time_scale=s)
    assert limiter.is_settled and np.allclose(v[-1], 0.0)


def test_a_state_ruckig_cannot_plan_from_raises_limiter_error_naming_the_joint(all_limits):
    lim, n = all_limits, all_limits.dofs
    q0 = 0.5 * (lim.q_min + lim.q_max)
    v0 = np.zeros(n)
    v0[17] = 1e9  # no brake profile exists for this (ruckig's step 1 fails on it)
    limiter = RuckigLimiter(n, CYCLE, lim)
    limiter.reset(q0, v0)
    for _ in range(2):  # the state is left as it was: the same error again
        with pytest.raises(LimiterError, match=r"joint 17 \(RWY\): ruckig could not plan") as err:
            limiter.step(q0)
        assert err.value.joint == "joint 17 (RWY)"
    limiter.reset(q0)  # from a state it can plan, it plans again
    q, _, _ = drive(limiter, q0, 10)
    np.testing.assert_allclose(q[-1], q0)


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda L: L.step([0.0, np.nan]), r"goal_q of joint 1 \(J1\) is nan"),
        (lambda L: L.step([0.0, 0.0, 0.0]), r"goal_q must have shape \(2,\)"),
        (lambda L: L.step([0.0, 0.0], [np.inf, 0.0]), r"goal_v of joint 0 \(J0\) is inf"),
        (lambda L: L.step([0.0, 0.0], [0.0, 4.0]), r"goal_v of joint 1 \(J1\) is 4\.0, beyond its v_max"),
        (lambda L: L.step([0.0, 0.0], time_scale=0.0), "time_scale"),
        (lambda L: L.step([0.0, 0.0], time_scale=1.2), "time_scale"),
        (lambda L: L.reset([0.0, 6.0]), r"q of joint 1 \(J1\) is 6\.0, outside its range"),
        (lambda L: L.reset([0.0, 0.0], [0.0, np.nan]), r"v of joint 1 \(J1\) is nan"),
    ],
)
def test_bad_input_raises_and_changes_nothing(call, match):
    limiter = RuckigLimiter(2, CYCLE, simple_limits(2))
    limiter.reset([0.0, 0.0])
    q_before, _, _ = limiter.step([1.0, 1.0])
    with pytest.raises(ValueError, match=match):
        call(limiter)
    q_after, _, _ = limiter.step([1.0, 1.0])
    assert limiter.replanned is False  # the same trajectory carries on
    assert np.all(q_after > q_before)


def test_step_before_reset_is_an_error():
    with pytest.raises(RuntimeError, match="reset"):
        RuckigLimiter(2, CYCLE, simple_limits(2)).step([0.0, 0.0])


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(j_max=[50.0, -1.0]), r"j_max of joint 1 \(J1\) is -1\.0: must be > 0"),
        (dict(a_max=[5.0, np.nan]), r"a_max of joint 1 \(J1\) is nan"),
        (dict(q_min=[-5.0, 6.0]), r"joint 1 \(J1\): q_min 6\.0 > q_max 5\.0"),
        (dict(v_max=[3.0, 3.0, 3.0]), r"names has 2 entries for 3 joints"),
    ],
)
def test_bad_limits_raise(kwargs, match):
    base = dict(
        q_min=[-5.0, -5.0], q_max=[5.0, 5.0], v_max=[3.0, 3.0], a_max=[5.0, 5.0], j_max=[50.0, 50.0], names=("J0", "J1")
    )
    with pytest.raises(ValueError, match=match):
        JointLimits(**{**base, **kwargs})


def test_limiter_and_limits_must_agree():
    with pytest.raises(ValueError, match="dofs"):
        RuckigLimiter(3, CYCLE, simple_limits(2))
    with pytest.raises(ValueError, match="cycle_s"):
        RuckigLimiter(2, 0.0, simple_limits(2))


# --- the common interface ----------------------------------------------------------------------


@pytest.mark.parametrize("kind", ["ruckig", "tmp"])
def test_both_limiters_drive_all_38_joints_to_a_clamped_goal(all_limits, kind):
    lim = all_limits
    limiter = make_limiter(kind, lim, CYCLE)
    assert isinstance(limiter, JointLimiter) and limiter.dofs == 38 and limiter.cycle_s == CYCLE
    start = np.clip(np.zeros(38), lim.q_min, lim.q_max)
    limiter.reset(start)
    goal = np.clip(start + 0.3, lim.q_min, lim.q_max)
    goal[lim.names.index("RKN")] = 4.0  # beyond the knee's range
    q, v, a = drive(limiter, goal, steps=3000)
    assert limiter.is_settled
    np.testing.assert_allclose(q[-1], np.clip(goal, lim.q_min, lim.q_max), atol=1e-9)
    qs = np.vstack([start, q])
    assert np.all(np.abs(np.diff(qs, axis=0)) / CYCLE <= lim.v_max * (1 + REL))
    assert np.all(np.abs(np.diff(qs, 2, axis=0)) / CYCLE**2 <= lim.a_max * (1 + REL) + 1e-6)
    assert np.all(np.abs(a) <= lim.a_max * (1 + REL))
    assert np.all(q <= lim.q_max) and np.all(q >= lim.q_min)


def test_the_tmp_limiter_refuses_a_goal_velocity(all_limits):
    limiter = TmpLimiter(38, CYCLE, all_limits)
    limiter.reset(np.clip(np.zeros(38), all_limits.q_min, all_limits.q_max))
    goal_v = np.zeros(38)
    goal_v[3] = 0.2
    with pytest.raises(ValueError, match=r"goal_v of joint 3 \(RHP\) is 0\.2: the TMP stops"):
        limiter.step(np.zeros(38), goal_v)
    limiter.step(np.zeros(38), np.zeros(38))  # a zero goal velocity is a plain position goal


def test_the_tmp_limiter_reports_the_acceleration_it_held(all_limits):
    limiter = make_limiter("tmp", all_limits, CYCLE)
    start = np.clip(np.zeros(38), all_limits.q_min, all_limits.q_max)
    limiter.reset(start)
    _, v1, a1 = limiter.step(start + 0.2)
    np.testing.assert_allclose(a1, v1 / CYCLE)
    assert np.all(a1 > 0) and np.all(a1 <= all_limits.a_max * (1 + 1e-12))


def test_unknown_limiter_kind_is_refused(all_limits):
    with pytest.raises(ValueError, match="unknown limiter kind 'spline'; choose one of ruckig, tmp"):
        make_limiter("spline", all_limits)
