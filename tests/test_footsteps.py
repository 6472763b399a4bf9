"""Footstep planning: every step within Hubo2+'s limits, the soles never touching, the target reached."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motion.footsteps import Footstep, FootstepLimits, Stance, feet_of, other, plan_footsteps, stance_of, wrap_angle

LIMITS = FootstepLimits()
HOME = feet_of(Stance(0.0, 0.0, 0.0), LIMITS)


def sole_corners(foot: Footstep, limits: FootstepLimits = LIMITS) -> np.ndarray:
    middle = limits.sole_middle(foot)
    hx, hy = limits.sole_length_m / 2, limits.sole_width_m / 2
    return np.array([[p.x, p.y] for p in (middle.compose(sx * hx, sy * hy) for sx in (-1, 1) for sy in (-1, 1))])


def sole_gap(a: Footstep, b: Footstep) -> float:
    """Separating-axis gap between two soles (negative: they overlap)."""
    pa, pb = sole_corners(a), sole_corners(b)
    gap = -math.inf
    for foot in (a, b):
        for yaw in (foot.yaw, foot.yaw + math.pi / 2):
            axis = np.array([math.cos(yaw), math.sin(yaw)])
            ia, ib = pa @ axis, pb @ axis
            gap = max(gap, ib.min() - ia.max(), ia.min() - ib.max())
    return gap


def walk_through(right: Footstep, left: Footstep, steps: list[Footstep]):
    """Each step with the stance foot it is taken from."""
    feet = {"right": right, "left": left}
    for s in steps:
        yield s, feet[other(s.side)]
        feet[s.side] = s


def check_plan(
    right: Footstep, left: Footstep, target: Stance, steps: list[Footstep], limits: FootstepLimits = LIMITS
) -> None:
    """What the walking controller and the legs rely on, for every step of a plan."""
    previous = None
    for step, stance in walk_through(right, left, steps):
        assert previous is None or step.side != previous, "feet must alternate"
        previous = step.side
        sign = 1.0 if step.side == "left" else -1.0
        dx, dy, dyaw = limits.sole_middle(stance).relative(limits.sole_middle(step))
        # Turning about the soles' midpoint swings a toe-out step back by up to sin(20 deg) x half the width.
        turn_back = math.sin(limits.max_turn_rad) * (limits.width_m / 2 + 0.02)
        assert -limits.max_backward_m - turn_back <= dx <= limits.max_forward_m + 1e-9
        assert sign * dyaw >= -1e-9 and abs(dyaw) <= limits.max_turn_rad + 1e-9, "toe-out only, 20 deg at most"
        # Never narrower than nominal (a turned step's frame swings about the soles' midpoint).
        assert sign * dy >= limits.width_m / 2 * (1 + math.cos(dyaw)) - 1e-9, "never narrower, never crossing"
        assert sign * dy <= limits.width_m + limits.max_sideways_m + 0.02  # + a turned heel's widening
        assert sole_gap(step, stance) >= limits.clearance_m - 1e-9
    final = dict(zip(("right", "left"), (right, left)))
    for s in steps:
        final[s.side] = s
    reached = stance_of(final["right"], final["left"], limits)
    assert math.hypot(reached.x - target.x, reached.y - target.y) < 1e-5
    assert abs(wrap_angle(reached.yaw - target.yaw)) < 1e-5


def test_two_metres_forward_takes_0_15_m_steps():
    target = Stance(2.0, 0.0, 0.0)
    steps = plan_footsteps(*HOME, target)
    check_plan(*HOME, target, steps)
    assert len(steps) == 15  # 2 m / 0.15 m, rounded up, plus the closing step
    assert [s.side for s in steps[:2]] == ["right", "left"]


def test_sideways_left_opens_with_the_left_foot_and_closes_with_the_right():
    target = Stance(0.0, 0.5, 0.0)
    steps = plan_footsteps(*HOME, target)
    check_plan(*HOME, target, steps)
    for step, stance in walk_through(*HOME, steps):
        width = LIMITS.sole_middle(stance).relative(LIMITS.sole_middle(step))[1]
        expected = LIMITS.width_m + LIMITS.max_sideways_m if step.side == "left" else -LIMITS.width_m
        if step is not steps[-1] and step is not steps[-2]:
            assert width == pytest.approx(expected, abs=1e-9)
    assert len(steps) == 26  # 0.04 m per pair of steps


def test_turning_in_place_turns_about_the_middle_of_the_soles():
    target = Stance(0.0, 0.0, math.radians(90.0))
    steps = plan_footsteps(*HOME, target)
    check_plan(*HOME, target, steps)
    assert len(steps) == 10 and steps[0].side == "left"  # 20 deg per pair, the left foot leads a left turn
    for step, stance in walk_through(*HOME, steps):
        middle = stance_of(*sorted((step, stance), key=lambda f: f.side != "right"), LIMITS)
        assert math.hypot(middle.x, middle.y) < 0.03  # the pivot stays put


def test_right_turn_and_right_sidestep_lead_with_the_right_foot():
    assert plan_footsteps(*HOME, Stance(0.0, 0.0, -0.5))[0].side == "right"
    assert plan_footsteps(*HOME, Stance(0.0, -0.2, 0.0))[0].side == "right"
    assert plan_footsteps(*HOME, Stance(0.0, 0.2, 0.0))[0].side == "left"


def test_no_steps_when_already_there():
    assert plan_footsteps(*HOME, Stance(0.0, 0.0, 0.0)) == []


@settings(max_examples=60, deadline=None)
@given(st.floats(-2.0, 2.0), st.floats(-1.0, 1.0), st.floats(-math.pi, math.pi))
def test_any_target_is_reached_within_the_limits(x, y, yaw):
    target = Stance(x, y, yaw)
    steps = plan_footsteps(*HOME, target)
    check_plan(*HOME, target, steps)


@settings(max_examples=30, deadline=None)
@given(st.floats(-0.5, 1.5), st.floats(-0.5, 0.5), st.floats(-1.5, 1.5), st.sampled_from(["right", "left"]))
def test_replanning_from_the_next_step_keeps_the_given_swing_foot_and_the_limits(x, y, yaw, first):
    """Mid-walk the feet are a stride apart and the next swing foot is fixed by the step landing."""
    right = Footstep("right", 0.1, -0.09, 0.0)
    left = Footstep("left", 0.25, 0.09, 0.1)
    target = Stance(x, y, yaw)
    steps = plan_footsteps(right, left, target, first_swing=first)
    assert steps[0].side == first
    check_plan(right, left, target, steps)


def test_unreachable_and_bad_input_are_value_errors():
    with pytest.raises(ValueError, match="not reached within 200 steps"):
        plan_footsteps(*HOME, Stance(50.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="stance x must be finite"):
        Stance(math.nan, 0.0, 0.0)
    with pytest.raises(ValueError, match="soles would collide"):
        FootstepLimits(width_m=0.15)
    with pytest.raises(ValueError, match="max_forward_m must be positive"):
        FootstepLimits(max_forward_m=-0.1)
    with pytest.raises(ValueError, match="first_swing must be"):
        plan_footsteps(*HOME, Stance(1.0, 0.0, 0.0), first_swing="middle")
    with pytest.raises(ValueError, match="expected a right and a left"):
        plan_footsteps(HOME[1], HOME[0], Stance(1.0, 0.0, 0.0))
