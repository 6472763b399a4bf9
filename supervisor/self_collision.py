"""The self-collision guard: the robot's primitives inflated by 5 % in volume, checked pair by pair with coal.

As in the thesis (0.5.1), the collision model is made of primitives and enlarged so that small
calibration errors cannot turn a "free" posture into a real contact: every shape is scaled by
1.05^(1/3) in each dimension (+5 % volume) about its own centre.

Pairs not checked, and why (the same list the simulator uses, so the guard and the world agree):
- shapes on the same body, and parent-child bodies (they touch at their joint by construction);
- the pairs the MJCF excludes in `<contact><exclude>` (primitives that overlap at every posture:
  pelvis-thighs, torso-head, torso-shoulder links, torso-upper arms, shank-ankle, elbow-hand; and
  each hand against its own wrist's two links, which it sits on);
- pairs that already touch at the home posture once inflated (printed by `pair_report`);
- a hand's own parts (palm and phalanges) against each other: its fingers touch each other and the
  palm whenever it closes, and the simulator does not collide them either.
The hands are in the model: each palm box, and each phalanx as the one capsule along it that
encloses its box and knuckle cylinder (half the shapes, so the broad phase's overlaps within a
closed hand stay few), against the body (torso, hips, thighs, neck, the other arm and the other
hand), the fingers at the posture's finger values.
It answers questions about postures; it never changes a reference.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from lowlevel.joints import HOME_POSTURE
from supervisor.robot_model import RobotModel

INFLATION_VOLUME = 0.05
_HAND_PARTS = ("Proximal", "Medial", "Distal", "Palm")


def hand_of(body: str) -> str | None:
    """'right' or 'left' for a palm or phalanx body, None for the rest of the robot."""
    if any(part in body for part in _HAND_PARTS):
        return "right" if body.startswith("right") else "left" if body.startswith("left") else None
    return None


@dataclass(frozen=True)
class CollisionReport:
    colliding: tuple[tuple[str, str], ...]  # body pairs in contact (inflated shapes)
    min_distance_m: float  # smallest distance over the checked pairs (negative: penetration)
    closest_pair: tuple[str, str]

    @property
    def free(self) -> bool:
        return not self.colliding


def _inflated(geometry: coal.CollisionGeometry, scale: float) -> coal.CollisionGeometry:
    if isinstance(geometry, coal.Box):
        return coal.Box(*(2.0 * scale * np.asarray(geometry.halfSide)))
    if isinstance(geometry, coal.Sphere):
        return coal.Sphere(geometry.radius * scale)
    if isinstance(geometry, coal.Capsule):
        return coal.Capsule(geometry.radius * scale, 2.0 * geometry.halfLength * scale)
    if isinstance(geometry, coal.Cylinder):
        return coal.Cylinder(geometry.radius * scale, 2.0 * geometry.halfLength * scale)
    raise TypeError(f"no inflation rule for {type(geometry).__name__}")


_CYLINDER_RIM_POINTS = 16


def _corners(obj: pin.GeometryObject) -> np.ndarray:
    """The shape's vertices (a cylinder's rims as polygons slightly outside them) in its joint frame."""
    g, M = obj.geometry, obj.placement
    if isinstance(g, coal.Box):
        local = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * g.halfSide
    elif isinstance(g, coal.Cylinder):
        a = np.linspace(0.0, 2.0 * np.pi, _CYLINDER_RIM_POINTS, endpoint=False)
        r = g.radius / np.cos(np.pi / _CYLINDER_RIM_POINTS)  # the polygon circumscribes the rim
        local = np.array([[r * np.cos(t), r * np.sin(t), z] for t in a for z in (-g.halfLength, g.halfLength)])
    else:
        raise TypeError(f"no vertices for a phalanx's {type(g).__name__}")
    return local @ M.rotation.T + M.translation


def _phalanx_capsule(objs: list[pin.GeometryObject], frame: pin.SE3) -> tuple[coal.Capsule, pin.SE3]:
    """The capsule along the phalanx frame's x axis enclosing its shapes, and its placement in the
    joint frame: radius the farthest vertex from the axis, ends as near as every vertex allows."""
    pts = (np.vstack([_corners(o) for o in objs]) - frame.translation) @ frame.rotation  # in the phalanx frame
    rho = np.hypot(pts[:, 1], pts[:, 2])
    radius = float(rho.max())
    reach = np.sqrt(np.maximum(radius**2 - rho**2, 0.0))
    a, b = float(np.min(pts[:, 0] + reach)), float(np.max(pts[:, 0] - reach))
    a, b = min(a, b), max(a, b)
    along_x = pin.SE3(pin.utils.rotate("y", np.pi / 2.0), np.array([0.5 * (a + b), 0.0, 0.0]))
    return coal.Capsule(radius, b - a), frame * along_x


def _excluded_in_mjcf(robot: RobotModel) -> set[frozenset[str]]:
    root = ET.parse(robot.mjcf_path).getroot()
    return {frozenset((e.get("body1", ""), e.get("body2", ""))) for e in root.iter("exclude")}


def _core(geometry: coal.CollisionGeometry) -> tuple[float, float, int]:
    """An enclosing capsule of a shape (coal's primitives are centred on their frame): its segment's
    half-length, its radius and the axis (0, 1, 2) its segment lies on.

    A capsule is its own; a cylinder's segment is its axis, its radius the rim's; a box's segment
    runs along its longest side, its radius the half-diagonal of the other two; a sphere is a point.
    """
    if isinstance(geometry, coal.Capsule):
        return float(geometry.halfLength), float(geometry.radius), 2
    if isinstance(geometry, coal.Cylinder):
        return float(geometry.halfLength), float(geometry.radius), 2
    if isinstance(geometry, coal.Sphere):
        return 0.0, float(geometry.radius), 2
    if isinstance(geometry, coal.Box):
        half = np.asarray(geometry.halfSide, dtype=float)
        axis = int(np.argmax(half))
        return float(half[axis]), float(np.linalg.norm(np.delete(half, axis))), axis
    raise TypeError(f"no enclosing capsule for {type(geometry).__name__}")


def segment_distances(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Distances between segments p1-q1 and p2-q2, row by row (n x 3 each); a segment may be a point.

    The closest points by clamping (Ericson, Real-Time Collision Detection, 5.1.9), vectorised.
    """
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.einsum("ij,ij->i", d1, d1)
    e = np.einsum("ij,ij->i", d2, d2)
    b = np.einsum("ij,ij->i", d1, d2)
    c = np.einsum("ij,ij->i", d1, r)
    f = np.einsum("ij,ij->i", d2, r)
    tiny = 1e-12
    a_ok, e_ok = a > tiny, e > tiny
    safe_a, safe_e = np.where(a_ok, a, 1.0), np.where(e_ok, e, 1.0)
    denom = a * e - b * b
    s = np.where(denom > tiny, np.clip((b * f - c * e) / np.where(denom > tiny, denom, 1.0), 0.0, 1.0), 0.0)
    s = np.where(a_ok, s, 0.0)
    t = np.clip(np.where(e_ok, (b * s + f) / safe_e, 0.0), 0.0, 1.0)
    # The closest s for that t: the same s unless t was clamped or the second segment is a point.
    s = np.where(a_ok, np.clip((b * t - c) / safe_a, 0.0, 1.0), 0.0)
    return np.linalg.norm(p1 + d1 * s[:, None] - p2 - d2 * t[:, None], axis=1)


class SelfCollisionGuard:
    """Checks postures (and the straight joint-space motion between two) for self-collision."""

    def __init__(self, robot: RobotModel, inflation_volume: float = INFLATION_VOLUME):
        self.robot = robot
        self.scale = (1.0 + inflation_volume) ** (1.0 / 3.0)
        model = robot.model
        src = robot.collision_model
        gm = pin.GeometryModel()
        body_of: list[str] = []
        phalanges: dict[int, list[pin.GeometryObject]] = {}
        for obj in src.geometryObjects:
            body = model.frames[obj.parentFrame].name
            if hand_of(body) is not None and "Palm" not in body:
                phalanges.setdefault(obj.parentFrame, []).append(obj)
                continue
            inflated = pin.GeometryObject(
                obj.name, obj.parentJoint, obj.parentFrame, obj.placement, _inflated(obj.geometry, self.scale)
            )
            gm.addGeometryObject(inflated)
            body_of.append(body)
        for frame_id, objs in phalanges.items():
            frame = model.frames[frame_id]
            shape, placement = _phalanx_capsule(objs, frame.placement)
            gm.addGeometryObject(
                pin.GeometryObject(frame.name, objs[0].parentJoint, frame_id, placement, _inflated(shape, self.scale))
            )
            body_of.append(frame.name)
        self._body_of = body_of
        excluded = _excluded_in_mjcf(robot)
        parent_joint = {i: model.parents[i] for i in range(model.njoints)}
        candidates = []
        for i in range(gm.ngeoms):
            for j in range(i + 1, gm.ngeoms):
                a, b = gm.geometryObjects[i], gm.geometryObjects[j]
                if a.parentJoint == b.parentJoint:
                    continue
                if parent_joint[a.parentJoint] == b.parentJoint or parent_joint[b.parentJoint] == a.parentJoint:
                    continue
                if frozenset((body_of[i], body_of[j])) in excluded:
                    continue
                if hand_of(body_of[i]) is not None and hand_of(body_of[i]) == hand_of(body_of[j]):
                    continue
                candidates.append((i, j))
        for i, j in candidates:
            gm.addCollisionPair(pin.CollisionPair(i, j))
        self.geometry_model = gm
        self.geometry_data = pin.GeometryData(gm)
        self._data = model.createData()
        home = robot.configuration(HOME_POSTURE)
        touching_at_home = set(self._colliding_pair_indices(home))
        self.filtered_at_home = tuple(
            sorted(
                {(body_of[gm.collisionPairs[k].first], body_of[gm.collisionPairs[k].second]) for k in touching_at_home}
            )
        )
        if touching_at_home:
            keep = [p for k, p in enumerate(candidates) if k not in touching_at_home]
            gm.removeAllCollisionPairs()
            for i, j in keep:
                gm.addCollisionPair(pin.CollisionPair(i, j))
            self.geometry_data = pin.GeometryData(gm)
        self.pair_names = tuple((body_of[p.first], body_of[p.second]) for p in gm.collisionPairs)
        pairs = [(p.first, p.second) for p in gm.collisionPairs]
        self._first = np.array([i for i, _ in pairs], dtype=np.intp)
        self._second = np.array([j for _, j in pairs], dtype=np.intp)
        cores = [_core(o.geometry) for o in gm.geometryObjects]
        self._core_half = np.array([h for h, _, _ in cores])
        self._core_axis = np.array([axis for _, _, axis in cores], dtype=np.intp)
        radius = np.array([r for _, r, _ in cores])
        self._pair_radius = radius[self._first] + radius[self._second]
        # The broad phase reads the same pair list, so filtered pairs stay filtered.
        self._broadphase = pin.BroadPhaseManager_DynamicAABBTreeCollisionManager(model, gm, self.geometry_data)

    @property
    def pair_count(self) -> int:
        return len(self.pair_names)

    def _colliding_pair_indices(self, q: np.ndarray) -> list[int]:
        pin.computeCollisions(self.robot.model, self._data, self.geometry_model, self.geometry_data, q, False)
        return [k for k, r in enumerate(self.geometry_data.collisionResults) if r.isCollision()]

    def first_collision(self, q: np.ndarray) -> tuple[str, str] | None:
        """The first colliding body pair at q, or None: the fast check run on every reference.

        A dynamic AABB tree prunes the pairs whose boxes are apart (most of them, ~5x faster than
        testing all pairs); only when it finds contact are the pairs tested one by one for a name.
        """
        if not pin.computeCollisions(self.robot.model, self._data, self._broadphase, q, True):
            return None
        if pin.computeCollisions(self.robot.model, self._data, self.geometry_model, self.geometry_data, q, True):
            for k, r in enumerate(self.geometry_data.collisionResults):
                if r.isCollision():
                    return self.pair_names[k]
        return None

    def min_distance(self, q: np.ndarray) -> tuple[float, tuple[str, str]]:
        """The smallest distance over the checked pairs at q (negative: penetration) and its pair.

        Exact, without computing every pair: the distance between two shapes is at least the gap
        between capsules enclosing them (their segments' distance minus both radii; for shapes that
        overlap, their penetration is at most the capsules'). Pairs are computed in order of that
        bound, and the first pair whose bound reaches the smallest distance found so far ends the
        search: no pair left can be closer.
        """
        model, gm, gd = self.robot.model, self.geometry_model, self.geometry_data
        pin.updateGeometryPlacements(model, self._data, gm, gd, q)
        placed = np.array([m.homogeneous for m in gd.oMg])
        centres = placed[:, :3, 3]
        half = placed[np.arange(len(placed)), :3, self._core_axis] * self._core_half[:, None]
        i, j = self._first, self._second
        gap = segment_distances(centres[i] - half[i], centres[i] + half[i], centres[j] - half[j], centres[j] + half[j])
        bound = gap - self._pair_radius
        best, best_k = math.inf, 0
        for k in np.argsort(bound).tolist():
            if bound[k] >= best:
                break
            d = float(pin.computeDistance(gm, gd, k).min_distance)
            if d < best:
                best, best_k = d, k
        return best, self.pair_names[best_k]

    def check(self, q: np.ndarray) -> CollisionReport:
        """Every colliding pair and the smallest distance at q (for status and refusals)."""
        colliding = tuple(self.pair_names[k] for k in self._colliding_pair_indices(q))
        distance, pair = self.min_distance(q)
        return CollisionReport(colliding, distance, pair)

    def check_motion(
        self, q0: np.ndarray, q1: np.ndarray, max_step_rad: float = 0.02, end_checked: bool = False
    ) -> tuple[float, tuple[str, str]] | None:
        """First colliding point on the joint-space segment q0 -> q1: (fraction, pair), or None.

        `end_checked`: q1 itself was just found free by `first_collision`, so it is not tested again.
        """
        steps = max(1, int(np.ceil(np.max(np.abs(q1[7:] - q0[7:])) / max_step_rad)))
        for s in range(1, steps if end_checked else steps + 1):
            t = s / steps
            q = pin.interpolate(self.robot.model, q0, q1, t)
            pair = self.first_collision(q)
            if pair is not None:
                return t, pair
        return None
