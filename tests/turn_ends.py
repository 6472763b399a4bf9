"""Where turns of a wheel end, for the release tests: wheels placed across random_world's ranges in
front of a robot that approached them, each grasped where turn_valve grasps (clear of a spoke, on
either side of one) and turned as far as the arm goes, as turn_valve's IK turns it; beside half of
them a box as the head camera's obstacle map has one (voxels), on the face's plane and half a metre
from the axis on the side the arm swings out to, as random_world's distractors stand.

The end postures come from the IK alone (no simulation), so that many placements are cheap; the
slow tests run real turns instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from lowlevel.joints import HOME_POSTURE
from motion.clearance import WHEEL_HALF_THICKNESS_M, Solids, ValveShape, sweep
from perception.obstacle_map import ObstacleCloud
from sim_worlds.random_world import VALVE_HEIGHT_M, VALVE_YAW_OFF_FACING_DEG, WHEEL_RADIUS_M
from motion.body_checks import BodyChecks, Stand
from skills.hand import (
    FINGERS_CLOSED,
    FINGERS_OPEN,
    GRASP_SITES,
    ArmIK,
    Rim,
    fingers_posture,
    rim_angle_clear_of_spokes,
)

#: approach's facing stance puts the pelvis this far from the valve's centre (m), give or take the
#: walk's error; the turn's grasp aims at GRASP_ANGLE (turn_valve's default) and each grasp turns
#: at most TURN_STEP.
STANDOFF_M = (0.45, 0.55)
LATERAL_M = (-0.05, 0.05)
GRASP_ANGLE = math.radians(-45.0)
TURN_STEP = math.radians(80.0)
ARC_STEP = math.radians(5.0)
#: A full turn is five grasps of 80 deg at most.
CYCLES = 5
#: The box beside the wheel: its centre this far from the axis (random_world keeps distractors at
#: least 0.45 m from the valve), its half sizes, and the voxels the map would give it.
BOX_FROM_AXIS_M = (0.45, 0.55)
BOX_HALF_M = (0.12, 0.09, 0.07)
VOXEL_M = 0.03


@dataclass(frozen=True)
class TurnEnd:
    """A turn's end: the wheel (robot frame), the grasp's rim angles and the arm's posture there
    (every joint by name, the fingers open as release opens them first)."""

    rim: Rim
    valve: ValveShape
    phi0: float
    phi: float
    posture: dict[str, float]
    box: ObstacleCloud | None = None

    @property
    def solids(self) -> Solids:
        """What the arm must keep clear of: the wheel, and the box if there is one."""
        return Solids((self.valve,) if self.box is None else (self.valve, self.box))

    def __str__(self) -> str:
        c = self.rim.centre
        yaw = math.degrees(math.atan2(-self.rim.normal[1], -self.rim.normal[0]))
        return (
            f"wheel r {self.rim.radius_m:.3f} m at ({c[0]:.2f}, {c[1]:.2f}, {c[2]:.2f}) face yaw {yaw:.0f} deg, "
            f"grasped at {math.degrees(self.phi0):.0f} deg, turned to {math.degrees(self.phi):.0f} deg"
            + ("" if self.box is None else ", a box beside it")
        )


def box_beside(rim: Rim, rng: np.random.Generator) -> ObstacleCloud:
    """Voxels of a box on the face's plane, to the robot's right of the wheel."""
    centre = rim.centre - float(rng.uniform(*BOX_FROM_AXIS_M)) * rim.right
    axes = [np.arange(c - h, c + h + 1e-9, VOXEL_M) for c, h in zip(centre, BOX_HALF_M, strict=True)]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    return ObstacleCloud(points, 0.5 * math.sqrt(3.0) * VOXEL_M)


def turn_end(ik: ArmIK, body: BodyChecks, rng: np.random.Generator) -> TurnEnd | None:
    """One placement drawn from the ranges, grasped and turned; None when the arm cannot grasp it
    (or the supervisor would refuse the grasp). A turn ends where the IK stops or at the last
    posture before one the supervisor's checks would refuse."""
    radius = float(rng.uniform(*WHEEL_RADIUS_M))
    height = float(rng.uniform(*VALVE_HEIGHT_M))
    yaw = math.radians(float(rng.uniform(*VALVE_YAW_OFF_FACING_DEG)))
    centre = np.array([rng.uniform(*STANDOFF_M), rng.uniform(*LATERAL_M), height])
    rim = Rim.of(centre, [-math.cos(yaw), -math.sin(yaw), 0.0], radius)
    spokes = int(rng.integers(3, 7))
    phi0 = rim_angle_clear_of_spokes(GRASP_ANGLE, float(rng.uniform(0.0, 2.0 * math.pi / spokes)), spokes)
    seed = {j: HOME_POSTURE.get(j, 0.0) for j in ik.robot.joints}
    stand, closed = Stand(seed), fingers_posture(FINGERS_CLOSED)
    phi, n = phi0, int(math.ceil(TURN_STEP / ARC_STEP))
    # grasp-turn cycles, each regrasp solved from where the last turn left the arm, as turn_valve's
    # IK does: the arm winds up over a full turn
    for _ in range(int(rng.integers(1, CYCLES + 1))):
        at = ik.solve(seed, rim.grasp_pose(phi0), pin.SE3.Identity(), max_iterations=300)
        if at is None or body.posture_problem(stand, {**seed, **at.joints, **closed}) is not None:
            return None
        seed, phi = {**seed, **at.joints}, phi0
        for k in range(1, n + 1):
            res = ik.solve(seed, rim.grasp_pose(phi0 + TURN_STEP * k / n), pin.SE3.Identity(), max_iterations=80)
            if res is None or body.posture_problem(stand, {**seed, **res.joints, **closed}) is not None:
                break
            seed, phi = {**seed, **res.joints}, phi0 + TURN_STEP * k / n
    valve = ValveShape("wheel", rim.centre, rim.normal, radius + WHEEL_HALF_THICKNESS_M, WHEEL_HALF_THICKNESS_M)
    posture = {**seed, **fingers_posture(FINGERS_OPEN)}
    box = box_beside(rim, rng) if rng.random() < 0.5 else None
    if box is not None and sweep(ik.robot, ik.model, posture, posture, box, samples=1).clearance_m < 0.03:
        box = None  # the arm turned the wheel where the box would be: there is none there
    return TurnEnd(rim, valve, phi0, phi, posture, box)


def turn_ends(robot, count: int, seed: int) -> list[TurnEnd]:
    """`count` turn ends on placements drawn with `seed` (those the arm cannot grasp redrawn)."""
    ik, body = ArmIK(robot, None, "right"), BodyChecks(robot)
    rng = np.random.default_rng(seed)
    out: list[TurnEnd] = []
    while len(out) < count:
        end = turn_end(ik, body, rng)
        if end is not None:
            out.append(end)
    return out


def site_pose(robot, ik_model, posture: dict[str, float]) -> pin.SE3:
    """The grasp site's pose (the IK's robot frame) at `posture`."""
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, ik_model.full_configuration(ik_model.configuration(posture)))
    return data.oMf[robot.frame_id(GRASP_SITES["right"])]
