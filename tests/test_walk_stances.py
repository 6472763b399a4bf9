"""Every stance a walk can stand in is one the supervisor's self-collision guard accepts: the
footstep planner's double-support stances (each step's, so a walk stopped after any step), on
walks to targets all round, re-planned mid-walk to new targets from the next foot on (as a retarget
does) or stopped (the other foot put beside the one that landed, as a stop does), the legs solved
for the pelvis over the stance."""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from lowlevel.joints import HOME_POSTURE
from motion.footsteps import FootstepLimits, Footstep, Stance, feet_of, other, plan_footsteps, stance_of
from motion.ik import standing_base_height
from motion.leg_ik import LegIK


def pose(x: float, y: float, yaw: float, z: float = 0.0) -> pin.SE3:
    return pin.SE3(pin.utils.rotate("z", yaw), np.array([x, y, z]))


def standing(robot, ik: LegIK, right: Footstep, left: Footstep, limits: FootstepLimits) -> np.ndarray:
    """The robot standing on these feet, its pelvis upright over their stance at the home height."""
    st = stance_of(right, left, limits)
    h = standing_base_height(robot, HOME_POSTURE)
    legs = ik.solve(pose(st.x, st.y, st.yaw, h), pose(right.x, right.y, right.yaw), pose(left.x, left.y, left.yaw))
    quat = pin.Quaternion(pin.utils.rotate("z", st.yaw)).coeffs()
    return robot.configuration({**HOME_POSTURE, **legs}, base_position=(st.x, st.y, h), base_quat_xyzw=quat)


def test_no_stance_a_walk_stands_in_is_refused_by_the_guard(robot, guard):
    limits, ik = FootstepLimits(), LegIK(robot)
    rng = np.random.default_rng(3)
    judged, refused = 0, []
    for _ in range(60):
        right, left = feet_of(Stance(0.0, 0.0, 0.0), limits)
        feet = {"right": right, "left": left}
        target = Stance(rng.uniform(-1.0, 2.0), rng.uniform(-1.0, 1.0), rng.uniform(-math.pi, math.pi))
        first = None
        for leg in range(3):  # a retarget or a stop twice after a random number of steps, then to the end
            steps = plan_footsteps(feet["right"], feet["left"], target, limits, first_swing=first)
            if not steps:
                break
            cut = int(rng.integers(1, len(steps) + 1)) if leg < 2 else len(steps)
            for s in steps[:cut]:
                feet[s.side] = s
                judged += 1
                pair = guard.first_collision(standing(robot, ik, feet["right"], feet["left"], limits))
                if pair is not None:
                    refused.append((pair, feet["right"], feet["left"]))
            landed = steps[cut - 1]
            first = other(landed.side)
            if rng.random() < 0.5:  # a retarget
                target = target.compose(rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5), rng.uniform(-1.5, 1.5))
            else:  # a stop: the other foot beside the one that landed, as WalkingController.stop plans it
                s = 1.0 if landed.side == "left" else -1.0
                target = limits.sole_middle(landed).compose(0.0, -s * 0.5 * limits.width_m)
    print(f"{judged} stances judged, {len(refused)} refused")
    assert judged > 1000
    assert not refused, refused[:3]


def test_the_guard_refuses_heels_closer_than_the_planner_allows(robot, guard):
    """The check is not vacuous: toed out 20 deg at the nominal width without the planner's heel
    widening, the heels meet."""
    limits, ik = FootstepLimits(), LegIK(robot)
    right, left = feet_of(Stance(0.0, 0.0, 0.0), limits)
    a = 0.5 * limits.max_turn_rad
    splayed = standing(robot, ik, Footstep("right", right.x, right.y, -a), Footstep("left", left.x, left.y, a), limits)
    assert set(guard.first_collision(splayed) or ()) == {"rightFoot", "leftFoot"}
