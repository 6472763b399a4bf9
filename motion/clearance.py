"""How near the arm comes to what is around it on a joint-space move: the check that lets release
send the arm home without sweeping the open hand through the wheel it just let go of, or into a
thing standing beside it.

The valve is perception's estimate (a wheel as its solid disk, rim tube included; a lever as a
capsule along its handle); what else the head camera saw is perception's obstacle map (voxels,
`perception.obstacle_map.ObstacleCloud`); `Solids` is the union of such solids. The arm is a
handful of its frames (elbow, wrist, palm, grasp site, fingers) and points along the upper arm and forearm;
the move is the straight line in joint space between two postures, which the supervisor follows
when it is sent as a trajectory.
It computes distances only: it sends nothing and reads no simulator state.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol

import numpy as np
import pinocchio as pin

#: The arm's points judged, per hand: the elbow, and the hand where it is widest and reaches
#: furthest, each finger at its middle joint as well as its tip (an open hand beside a rim tube
#: has the tube between its palm and its finger tips, centimetres from both).
ARM_FRAMES = {
    side: (
        f"Body_{s}EP",
        f"Body_{s}WP",
        f"{side}Palm",
        f"{side}Grasp",
        f"{side}ThumbTip",
        f"{side}IndexTip",
        f"{side}MiddleTip",
        f"{side}PinkyTip",
        f"{side}ThumbMedial",
        f"{side}IndexMedial",
        f"{side}MiddleMedial",
        f"{side}PinkyMedial",
    )
    for side, s in (("right", "R"), ("left", "L"))
}
#: Links judged along their length as well, per hand: (name, from frame, to frame), each at
#: LINK_POINTS points between its ends (both excluded): a box's corner or a rim can meet the middle
#: of a forearm (0.2 m) or an upper arm (0.16 m) where neither end comes near it.
ARM_LINKS = {
    side: (("upper arm", f"Body_{s}SY", f"Body_{s}EP"), ("forearm", f"Body_{s}EP", f"Body_{s}WP"))
    for side, s in (("right", "R"), ("left", "L"))
}
LINK_POINTS = 3
#: A wheel's rim tube and a lever's handle, as thick as the largest the worlds have (m): the
#: estimate does not measure them.
WHEEL_HALF_THICKNESS_M = 0.02
LEVER_RADIUS_M = 0.025
#: Joint-space samples per move: a 2 rad move is then judged every 0.08 rad (3 cm at the fingers).
SWEEP_SAMPLES = 25


@dataclass(frozen=True)
class ValveShape:
    """A valve's solid in one frame: a wheel's disk (centre, unit normal, outer radius, half
    thickness) or a lever's capsule (pivot = centre, unit direction, length, radius)."""

    kind: str
    centre: np.ndarray
    axis: np.ndarray  # a wheel's face normal or a lever's handle direction
    size_m: float  # outer radius or handle length
    thickness_m: float  # half thickness or capsule radius

    @classmethod
    def of_estimate(cls, est) -> ValveShape:
        """From a tracker estimate (`perception.tracker.ValveEstimate`), in its (odometry) frame."""
        if est.kind == "wheel":
            n = np.asarray(est.normal, float)
            return cls(
                "wheel",
                np.asarray(est.centre, float),
                n / np.linalg.norm(n),
                float(est.size_m) + WHEEL_HALF_THICKNESS_M,
                WHEEL_HALF_THICKNESS_M,
            )
        if est.kind == "lever" and est.direction is not None:
            d = np.asarray(est.direction, float)
            return cls("lever", np.asarray(est.centre, float), d / np.linalg.norm(d), float(est.size_m), LEVER_RADIUS_M)
        raise ValueError(f"no shape for a {est.kind!r} estimate without a direction")

    def moved(self, T: pin.SE3) -> ValveShape:
        """The same solid in the frame T maps this one's into."""
        return ValveShape(self.kind, T.act(self.centre), T.rotation @ self.axis, self.size_m, self.thickness_m)

    def around(self, points: np.ndarray, beyond_rim_m: float, in_front_m: float) -> np.ndarray:
        """Which points (N, 3) lie in the cylinder about a wheel's axis out to `beyond_rim_m` past
        its rim, from behind it to `in_front_m` in front of its face: its wall, panel or stand
        behind, and in front the space the hand has turned it in. A lever: none."""
        rel = np.atleast_2d(np.asarray(points, float)) - self.centre
        if self.kind != "wheel":
            return np.zeros(len(rel), bool)
        along = rel @ self.axis
        radial = np.linalg.norm(rel - along[:, None] * self.axis, axis=1)
        return (along < in_front_m) & (radial < self.size_m + beyond_rim_m)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance (m) from each point (N, 3) to the solid's surface; negative inside."""
        rel = np.atleast_2d(np.asarray(points, float)) - self.centre
        along = rel @ self.axis
        if self.kind == "lever":
            t = np.clip(along, 0.0, self.size_m)
            return np.linalg.norm(rel - t[:, None] * self.axis, axis=1) - self.thickness_m
        radial = np.linalg.norm(rel - along[:, None] * self.axis, axis=1)
        off_face = np.abs(along) - self.thickness_m
        past_rim = radial - self.size_m
        outside = np.hypot(np.maximum(past_rim, 0.0), np.maximum(off_face, 0.0))
        return np.where((past_rim <= 0.0) & (off_face <= 0.0), np.maximum(past_rim, off_face), outside)


class Solid(Protocol):
    """Anything the arm's points can be measured against, in the IK's robot frame."""

    def distance(self, points: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True)
class Solids:
    """The union of solids: the distance to the nearest of them."""

    members: tuple[Solid, ...]

    def distance(self, points: np.ndarray) -> np.ndarray:
        p = np.atleast_2d(np.asarray(points, float))
        return np.min([m.distance(p) for m in self.members], axis=0) if self.members else np.full(len(p), math.inf)


@dataclass(frozen=True)
class Sweep:
    """The nearest the arm came to a solid on a move: distance (m), when (0 start, 1 end) and which
    of its points."""

    clearance_m: float
    at: float
    frame: str


def sweep(
    robot,
    ik_model,
    start: Mapping[str, float],
    end: Mapping[str, float],
    solid: Solid,
    hand: str = "right",
    samples: int = SWEEP_SAMPLES,
    data: pin.Data | None = None,
) -> Sweep:
    """The arm's nearest approach to `solid` (in the IK's robot frame) on the joint-space line from
    `start` to `end` (joints by name; the IK model's other joints stay locked).

    robot: the `RobotModel`; ik_model: the `motion.ik.IKModel` that fixes the pelvis (robot frame);
    data: the caller's own `robot.model.createData()` to compute in (making one costs tens of ms,
    far more than a sweep: a planner judging many moves keeps one).
    """
    frames, links = ARM_FRAMES[hand], ARM_LINKS[hand]
    names = (
        *frames,
        *(f"{link} {k + 1}/{LINK_POINTS + 1}" for link, _, _ in links for k in range(LINK_POINTS)),
    )
    ids = [robot.frame_id(f) for f in frames]
    ends = [(robot.frame_id(a), robot.frame_id(b)) for _, a, b in links]
    along = np.arange(1, LINK_POINTS + 1)[:, None] / (LINK_POINTS + 1)
    a, b = ik_model.configuration(start), ik_model.configuration(end)
    data = robot.model.createData() if data is None else data
    at = np.linspace(0.0, 1.0, samples)
    pts = []
    for s in at:
        pin.framesForwardKinematics(robot.model, data, ik_model.full_configuration(a + s * (b - a)))
        p = [np.array([data.oMf[i].translation for i in ids])]
        for i, j in ends:
            pa, pb = data.oMf[i].translation, data.oMf[j].translation
            p.append(pa + along * (pb - pa))
        pts.append(np.vstack(p))
    d = solid.distance(np.concatenate(pts))  # one query for the whole move, not one per sample
    k = int(np.argmin(d))
    return Sweep(float(d[k]), float(at[k // len(names)]), names[k % len(names)])


def route_clearance(
    robot,
    ik_model,
    postures: list[Mapping[str, float]],
    solid: Solid,
    hand: str = "right",
    data: pin.Data | None = None,
) -> float:
    """The nearest the arm comes to `solid` on the joint-space lines through `postures` (m)."""
    return min(
        sweep(robot, ik_model, a, b, solid, hand, data=data).clearance_m
        for a, b in zip(postures, postures[1:], strict=False)
    )
