"""What the arm must keep clear of, as perception sees it: the valve's solid (its estimate) and the
obstacle map's voxels within the arm's reach, in the IK's robot frame. The arm skills that plan a
move near the valve (grasp's way to the pre-grasp, release's way home) judge it against this.

It reads perception and the measured state only: it plans and sends nothing, and reads no
simulator state.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motion.clearance import Solid, Solids, ValveShape
from skills.hand import PELVIS_FRAME, Manipulator

#: Obstacle-map voxels this near the valve's solid are the valve itself and the estimate's error
#: (m). Those about a wheel's axis within MOUNT_BEYOND_RIM_M of its rim, from behind it to
#: WORKED_IN_FRONT_M in front, are its wall, panel or stand, and the space the hand works the
#: valve in, known free: the fingers wrap behind the rim, 2-3 cm from a wall or panel, where the
#: map cannot tell the mount from the rim. The valve is judged by its estimate; what stands further
#: out (a box beside the wheel, half a metre from its axis) stays an obstacle.
VALVE_VOXELS_M = 0.06
MOUNT_BEYOND_RIM_M = 0.15
WORKED_IN_FRONT_M = 0.25
#: Voxels farther than this from the pelvis are out of the arm's reach (m).
REACH_M = 1.2


@dataclass(frozen=True)
class Surroundings:
    """The valve's solid in the odometry frame and in the IK's robot frame (None without an
    estimate), everything to keep clear of in the robot frame (the valve included), and how many
    of the obstacle map's voxels that holds."""

    valve_odom: ValveShape | None
    valve: ValveShape | None
    solids: Solid
    voxels: int


def valve_shape(ctx, now_s: float) -> ValveShape | None:
    """The valve's solid as perception last saw it (odometry frame), None without an estimate.

    The tracker's estimate, however old: the valve does not move, and an arm close to it hides it."""
    est = ctx.perception.tracker.estimate(now_s)
    if est is None or (est.kind == "lever" and est.direction is None):
        return None
    return ValveShape.of_estimate(est)


def surroundings(ctx, m: Manipulator, state: np.ndarray, now_s: float) -> Surroundings:
    """The valve and what else the head camera saw within reach, for the arm `m` moves: one
    estimate and one pelvis FK."""
    shape = valve_shape(ctx, now_s)
    T = m.ik.robot_from_odom(state)
    pelvis = ctx.odometry.frame_pose(state, PELVIS_FRAME).translation
    exclude = (
        None
        if shape is None
        else (
            lambda pts: (
                (shape.distance(pts) < VALVE_VOXELS_M) | shape.around(pts, MOUNT_BEYOND_RIM_M, WORKED_IN_FRONT_M)
            )
        )
    )
    seen = ctx.perception.obstacles.snapshot(pelvis, REACH_M, exclude)
    cloud = seen.moved(T)
    shape_robot = None if shape is None else shape.moved(T)
    return Surroundings(
        shape, shape_robot, Solids((cloud,) if shape_robot is None else (shape_robot, cloud)), len(seen)
    )
