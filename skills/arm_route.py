"""The arm to a posture by a way judged before it is sent: the straight joint-space line when it
keeps clear of the surroundings perception sees and the supervisor's checks pass it, else a path
`motion.arm_path` plans (searched a few edges a tick), sent as one timed trajectory that the arm
follows along the lines judged. grasp takes its way to the pre-grasp so: a far posture sent as a
target leaves the path to the supervisor's profiles, which can sweep the hand through the rim of a
wheel above or beside the shoulder on the way up.

It judges and sends through the skill's `Manipulator` only: it reads no simulator state.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from motion.arm_path import ArmPathPlanner, PathRequest, PathSearch, timed
from motion.body_checks import BodyChecks, stand_of
from motion.clearance import route_clearance, sweep
from skills.hand import Manipulator, measured_joints
from skills.surroundings import Surroundings
from supervisor.otg import JointLimits, limits_from_mjcf
from supervisor.requests import GROUPS

#: The way keeps every judged point of the arm this far from the valve's solid and the obstacle
#: map (m), or as far as the posture it goes to is, less GOAL_SLACK_M: the estimate's centre error
#: is about 1 cm and the arm lags its reference by 1-2 cm at the hand under its own weight.
ROUTE_CLEARANCE_M = 0.03
GOAL_SLACK_M = 0.005
#: Edges judged per tick (about 7 ms each with the supervisor's checks) and in all: a search that
#: has not found a way in MAX_EDGES is given up, well inside a grasp phase's time.
EDGES_PER_TICK = 6
MAX_EDGES = 600


@dataclass(frozen=True)
class Route:
    """The way taken: its name, how long the trajectory sent takes (s), the nearest the arm comes
    to the surroundings on it (m), and the edges the search judged."""

    name: str
    duration_s: float
    clearance_m: float
    edges: int


class RouteTo:
    """One way to `goal` (joints by name, the IK's groups'), searched from the measured posture
    over the ticks: `step` judges a few more edges, and once a way is found sends it (the
    `Route`), or says why there is none (a str); None while it searches."""

    def __init__(
        self,
        m: Manipulator,
        body: BodyChecks,
        around: Surroundings,
        state: np.ndarray,
        goal: Mapping[str, float],
        speed_scale: float,
        limits: JointLimits,
    ):
        self.m, self.speed_scale, self.limits = m, speed_scale, limits
        here = measured_joints(state)
        self.start = here
        self.goal = {**here, **{j: m.ik.within_limits(j, v) for j, v in goal.items()}}
        planner = ArmPathPlanner(m.ik.robot, m.ik.model, m.hand, body)
        goal_clear = sweep(
            m.ik.robot, m.ik.model, self.goal, self.goal, around.solids, m.hand, samples=1, data=planner.data
        ).clearance_m
        self.clearance_m = max(0.0, min(ROUTE_CLEARANCE_M, goal_clear - GOAL_SLACK_M))
        self.solids = around.solids
        self._planner = planner
        self._search: PathSearch = planner.search(
            PathRequest(
                here,
                self.goal,
                m.ik.model.joint_names,
                around.solids,
                self.clearance_m,
                max_edges=MAX_EDGES,
                stand=stand_of(state, here, body.balance),
            )
        )

    def step(self) -> Route | str | None:
        planned = self._search.step(EDGES_PER_TICK)
        if planned is None:
            return None
        if planned.postures is None:
            return (
                f"no way keeps the arm {self.clearance_m:.3f} m clear of the valve and of what the camera "
                f"saw and passes the supervisor's checks ({planned.why})"
            )
        times, postures = timed(self.start, planned.postures, self.limits, self.speed_scale)
        self.m.send_trajectory(times, postures)
        n = len(planned.postures)
        pl = self._planner
        nearest = route_clearance(
            pl.robot, pl.ik_model, [self.start, *planned.postures], self.solids, self.m.hand, pl.data
        )
        return Route(
            "direct" if n == 1 else f"a planned path ({n} joint-space lines)", times[-1], nearest, planned.edges_checked
        )


def arm_limits(m: Manipulator) -> JointLimits:
    """The speed, acceleration and jerk limits of the joints the arm's IK moves (its groups')."""
    return limits_from_mjcf(m.ik.robot.mjcf_path, [j for g in m.arm_groups for j in GROUPS[g]])
