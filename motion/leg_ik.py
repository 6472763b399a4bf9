"""Closed-form inverse kinematics of the Hubo2+ legs: pelvis pose and foot poses to the 12 leg joints.

Each leg is hip yaw-roll-pitch with intersecting axes, a knee, and ankle pitch-roll with
intersecting axes, so it has an exact analytic solution (Kajita's, extended with the small
offset the model carries along the pitch axes, 0.7 mm). The geometry is read from the robot
model (Pinocchio, built from the MJCF), never typed in here, and checked at construction: a model
whose legs do not have this structure is refused rather than solved wrongly.

It computes joint values only: it sends nothing to the supervisor or hubo-ref, and it never
clips a joint to its limit (a foot pose the leg cannot reach is a ValueError naming the joint).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from supervisor.robot_model import RobotModel

#: Leg joints per side, hip to ankle (Hubo-Ach names).
LEG_JOINTS: dict[str, tuple[str, ...]] = {
    "right": ("RHY", "RHR", "RHP", "RKN", "RAP", "RAR"),
    "left": ("LHY", "LHR", "LHP", "LKN", "LAP", "LAR"),
}
FOOT_FRAMES: dict[str, str] = {"right": "rightFoot", "left": "leftFoot"}
_AXES = ("RZ", "RX", "RY", "RY", "RY", "RX")
_GEOMETRY_TOL_M = 1e-9
_LIMIT_TOL_RAD = 1e-9


class LegIKError(ValueError):
    """A foot pose the leg cannot take: out of reach, or a joint beyond its limit."""


@dataclass(frozen=True)
class LegGeometry:
    """One leg's dimensions, from the model (m, in the pelvis frame at zero joint angles)."""

    hip_centre: np.ndarray  # pelvis frame: where the hip yaw, roll and pitch axes meet
    thigh: float  # hip pitch axis -> knee axis, along the leg
    shank: float  # knee axis -> ankle pitch axis
    pitch_axis_offset: float  # hip centre -> ankle centre, along the pitch axes
    ankle_to_sole: np.ndarray  # ankle centre -> foot frame, in the foot frame


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class LegIK:
    """Analytic leg IK for a RobotModel; one per model, stateless between calls."""

    def __init__(self, robot: RobotModel):
        self.robot = robot
        self.geometry = {side: self._leg_geometry(side) for side in LEG_JOINTS}
        self._limits = {
            n: (robot.joints[n].lower, robot.joints[n].upper) for names in LEG_JOINTS.values() for n in names
        }

    def _leg_geometry(self, side: str) -> LegGeometry:
        model = self.robot.model
        ids = [model.getJointId(n) for n in LEG_JOINTS[side]]
        for jid, axis, name in zip(ids, _AXES, LEG_JOINTS[side]):
            if not model.joints[jid].shortname().endswith(axis):
                raise ValueError(f"leg IK: joint {name} is {model.joints[jid].shortname()}, expected {axis}")
            if not np.allclose(model.jointPlacements[jid].rotation, np.eye(3), atol=_GEOMETRY_TOL_M):
                raise ValueError(f"leg IK: joint {name}'s frame is rotated; the closed form needs aligned frames")
        for parent, child in zip(ids[:-1], ids[1:]):
            if model.parents[child] != parent:
                raise ValueError(f"leg IK: {model.names[child]} is not the child of {model.names[parent]}")
        t_hy, t_hr, t_hp, t_kn, t_ap, t_ar = (model.jointPlacements[i].translation for i in ids)
        foot = model.frames[self.robot.frame_id(FOOT_FRAMES[side])]
        if foot.parentJoint != ids[-1] or not np.allclose(foot.placement.rotation, np.eye(3)):
            raise ValueError(f"leg IK: {FOOT_FRAMES[side]} must hang, unrotated, from {LEG_JOINTS[side][-1]}")
        # The hip axes meet only if the roll and pitch frames' offsets cancel along x and lie on
        # their own axes; the ankle axes meet only if the roll frame sits level with the pitch axis.
        bad = {
            "hip roll/pitch x offsets": t_hr[0] + t_hp[0],
            "hip roll y offset": t_hr[1],
            "hip pitch z offset": t_hp[2],
            "thigh x offset": t_kn[0],
            "shank x offset": t_ap[0],
            "ankle roll z offset": t_ar[2],
        }
        for what, value in bad.items():
            if abs(value) > _GEOMETRY_TOL_M:
                raise ValueError(f"leg IK ({side}): {what} is {value:.3g} m; the closed form needs 0")
        return LegGeometry(
            hip_centre=np.array(t_hy) + np.array([0.0, 0.0, t_hr[2]]),
            thigh=float(-t_kn[2]),
            shank=float(-t_ap[2]),
            pitch_axis_offset=float(t_hp[1] + t_kn[1] + t_ap[1] + t_ar[1]),
            ankle_to_sole=np.array([t_ar[0], 0.0, 0.0]) + np.array(foot.placement.translation),
        )

    def solve_leg(self, side: str, pelvis: pin.SE3, foot: pin.SE3) -> dict[str, float]:
        """The six joints of one leg ("right"/"left") that put its foot frame at `foot`.

        Raises LegIKError if the ankle is out of the leg's reach or a joint would pass its limit.
        """
        if side not in LEG_JOINTS:
            raise ValueError(f"leg IK: side must be 'right' or 'left', got {side!r}")
        for what, pose in (("pelvis", pelvis), (f"{side} foot", foot)):
            if not (math.isfinite(pose.translation.sum()) and math.isfinite(pose.rotation.sum())):
                raise ValueError(f"leg IK: the {what} pose is not finite")
        g = self.geometry[side]
        r_foot = foot.rotation
        hip = pelvis.translation + pelvis.rotation @ g.hip_centre
        ankle = foot.translation - r_foot @ g.ankle_to_sole
        rho = r_foot.T @ (ankle - hip)  # hip centre -> ankle centre, in the foot frame
        # Ankle roll: in the roll-undone frame the leg's plane sits `pitch_axis_offset` along y.
        radius = math.hypot(rho[1], rho[2])
        if radius < abs(g.pitch_axis_offset):
            raise LegIKError(f"leg IK ({side}): the ankle is on the hip's pitch axis; no leg plane")
        phi = math.atan2(rho[2], rho[1])
        base = math.acos(g.pitch_axis_offset / radius)
        ar = min((_wrap(base - phi), _wrap(-base - phi)), key=abs)
        w = _rx(ar) @ rho
        reach = math.hypot(w[0], w[2])
        cos_knee = (reach**2 - g.thigh**2 - g.shank**2) / (2.0 * g.thigh * g.shank)
        if cos_knee > 1.0:
            raise LegIKError(
                f"leg IK ({side}): the ankle is {reach - g.thigh - g.shank:.4f} m beyond "
                f"the leg's reach ({g.thigh + g.shank:.4f} m)"
            )
        if cos_knee < -1.0:
            raise LegIKError(f"leg IK ({side}): the ankle is too close to the hip ({reach:.4f} m)")
        kn = math.acos(cos_knee)  # positive: the Hubo's knee bends one way only
        shin = (g.thigh * math.sin(kn), -g.thigh * math.cos(kn) - g.shank)
        ap = math.atan2(shin[0], shin[1]) - math.atan2(w[0], w[2])
        # What is left of the foot's orientation is Rz(hy) Rx(hr) Ry(hp + kn + ap).
        m = pelvis.rotation.T @ r_foot @ _rx(-ar)
        hr = math.asin(max(-1.0, min(1.0, m[2, 1])))
        hy = math.atan2(-m[0, 1], m[1, 1])
        pitch_sum = math.atan2(-m[2, 0], m[2, 2])
        hp = _wrap(pitch_sum - kn - ap)
        values = dict(zip(LEG_JOINTS[side], (hy, hr, hp, kn, _wrap(ap), ar)))
        for name, value in values.items():
            lo, hi = self._limits[name]
            if value < lo - _LIMIT_TOL_RAD or value > hi + _LIMIT_TOL_RAD:
                raise LegIKError(
                    f"leg IK ({side}): {name} = {value:.4f} rad is outside its limits "
                    f"[{lo:.4f}, {hi:.4f}] by {max(lo - value, value - hi):.4f} rad"
                )
        return values

    def solve(self, pelvis: pin.SE3, right_foot: pin.SE3, left_foot: pin.SE3) -> dict[str, float]:
        """All 12 leg joints (Hubo-Ach names) for a pelvis pose and both foot poses (world frame)."""
        return {**self.solve_leg("right", pelvis, right_foot), **self.solve_leg("left", pelvis, left_foot)}
