"""The lever push's plan against the supervisor: a plan push_lever would send is one the supervisor
takes whole, on levers low and high, short and long, from the stances approach chooses.

The plans are judged by the supervisor's own checks (motion/body_checks.py) walked through the way
push_lever sends them: the way in and the way back as one target per group (each group on its own
trajectory, so the legs may arrive first or last), the descent and the arc streamed.
"""

from __future__ import annotations

import math
from itertools import pairwise

import numpy as np
import pytest

from lowlevel.joints import HOME_POSTURE
from motion.body_checks import BodyChecks, Stand
from motion.lever_plan import DESCENT_GAZE_STEPS, PLAN_STEP_RAD, LeverGeometry, PushPlanner
from skills.approach import LEVER_STANCES_AFTER
from skills.push_lever import PushLeverParams
from supervisor.requests import GROUPS

P = PushLeverParams()
STANCES = ((0.45, 0.28), *LEVER_STANCES_AFTER)  # approach's default offset, then its alternatives


def lever_at(stance: tuple[float, float], height_m: float, length_m: float, yaw_deg: float = 0.0) -> LeverGeometry:
    """A lever as approach's stance `stance` (standoff, lateral beside the grip point) leaves it in
    the robot frame, its face turned `yaw_deg` about the vertical through the pivot (an estimate's
    normal that far off the true one: the robot stands square to the estimate)."""
    standoff, lateral = stance
    y = math.radians(yaw_deg)
    normal = np.array([-math.cos(y), -math.sin(y), 0.0])
    zero = np.array([math.sin(y), -math.cos(y), 0.0])
    pivot = np.array([standoff, P.grip_fraction * length_m - lateral, height_m])
    return LeverGeometry(pivot, normal, zero, np.cross(-normal, zero), length_m)


def planned(robot, height_m: float, length_m: float, yaw_deg: float = 0.0):
    """The first of approach's stances from which the planner plans the push, and its plan."""
    checks = BodyChecks(robot)
    for stance in STANCES:
        planner = PushPlanner(
            robot,
            HOME_POSTURE,
            lever_at(stance, height_m, length_m, yaw_deg),
            angle_start=0.0,
            angle_goal=math.radians(P.angle),
            grip_fraction=P.grip_fraction,
            clearance=P.clearance,
            pelvis_drop=P.pelvis_drop,
            checks=checks,
        )
        plan = planner.plan()
        if plan is not None:
            return stance, planner, plan
    pytest.fail(f"no stance plans the push of a lever {height_m} m high, {length_m} m long: {planner.misses}")


def sent_postures(planner: PushPlanner, plan) -> list[tuple[str, dict[str, float], bool]]:
    """The postures push_lever sends for a push run to its end: (what, push groups' joints, sent as
    group targets); the IK warm-started from the last one as the skill's is."""
    lever, r, a0, hand, drop = planner.lever, planner.radius, planner.angle_start, plan.hand, plan.pelvis_drop_m
    out: list[tuple[str, dict[str, float], bool]] = [("start", planner.start_posture, True)]
    planner.reset()
    way_in = [planner.raised_pose(hand), planner.back_pose(hand), lever.hand_pose(a0, r, -P.clearance, hand)]
    for pose in way_in:
        if pose is not None:
            out.append(("way in", planner.reach(pose, 0.0, 300, angle=a0).joints, True))
    for w in DESCENT_GAZE_STEPS:
        pose = lever.hand_pose(a0, r, -P.clearance * (1.0 - w), hand)
        out.append(("descent", planner.reach(pose, 0.0, 60, angle=a0, on_handle=w).joints, False))
    steps = math.ceil((planner.angle_goal - a0) / PLAN_STEP_RAD)
    for k in range(steps + 1):
        a = a0 + (planner.angle_goal - a0) * k / steps
        pose = lever.hand_pose(a, r, 0.0, hand)
        out.append(("arc", planner.reach(pose, drop * k / steps, 60, angle=a, on_handle=1.0).joints, False))
    at = min(planner.angle_goal, math.pi / 2)
    for what, pose, orient in (
        ("lift", planner.lift_pose(at, hand), True),
        ("away", planner.away_pose(at, hand), True),
        ("clear", planner.clear_pose(), False),
    ):
        res = planner.reach(pose, drop, 300, orient=orient, angle=at, on_handle=1.0)
        if res.position_error_m <= 0.02:  # out of reach, push_lever skips the step
            out.append((what, res.joints, True))
    out.append(("stand", planner.start_posture, True))
    return out


def supervisor_problems(robot, postures) -> list[str]:
    checks, stand = BodyChecks(robot), Stand(dict(HOME_POSTURE))
    legs = GROUPS["legs"]
    found = []
    for (_, a, _), (what, b, grouped) in pairwise(postures):
        paths = [[a, b]]
        if grouped:
            paths += [[a, {**a, **{j: b[j] for j in legs}}, b], [a, {**b, **{j: a[j] for j in legs}}, b]]
        for path in paths:
            for x, y in pairwise(path):
                problem = checks.motion_problem(stand, x, y)
                if problem is not None:
                    found.append(f"{what}: {problem}")
    return found


@pytest.mark.slow  # each lever's plan is a few dry runs of the whole-body IK: 10-60 s of wall time
@pytest.mark.parametrize(
    "height_m, length_m, yaw_deg",
    [
        (0.82, 0.25, 0.0),  # low and short: the arc ends at the thigh
        (0.85, 0.30, 0.0),
        (0.84, 0.28, 4.0),  # random world 4's lever, its face estimated a few degrees off
        (1.15, 0.26, 0.0),  # high: the way in reaches up over the handle
        (1.20, 0.32, -4.0),  # random world 1's
    ],
)
def test_a_planned_push_is_one_the_supervisor_takes_whole(robot, height_m, length_m, yaw_deg):
    """Every posture of the plan, the way back included, and every move between two (the legs
    first or last), passes the supervisor's self-collision (fingers included), balance and torque
    checks: push_lever never sends what the supervisor would refuse."""
    stance, planner, plan = planned(robot, height_m, length_m, yaw_deg)
    problems = supervisor_problems(robot, sent_postures(planner, plan))
    assert problems == [], (stance, plan, problems)
