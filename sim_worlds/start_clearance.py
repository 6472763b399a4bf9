"""Whether a world puts anything where the robot stands at its start, and how far the valve is.

The robot standing at its start in the home posture fits in two stacked boxes in its own frame
(x forward, y left, about its start): its legs (`LEGS`) below its hands, the rest (`BODY`) up
to the top of its head; a test measures the MuJoCo model against them. Each object a world
builds (the valve, its wall or stand, each distractor) is bounded by parts: a convex outline in
the plan (a point, a segment or a rectangle) grown by a radius, over a height range; an object
overlaps the robot when one of its parts meets one of the robot's boxes in the plan at a height
the box spans. The mount's sizes follow
`sim_worlds.scene` (the same test builds scenes just clear of the robot and finds no contact).
It measures and reports; it builds nothing and imports no physics.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from lowlevel.config_files import KeyPath

if TYPE_CHECKING:
    from sim_worlds.world_file import Valve, World


@dataclass(frozen=True)
class Band:
    """Part of the standing robot: a box in the robot's frame at its start, metres."""

    name: str
    z: tuple[float, float]
    x: tuple[float, float]
    y: tuple[float, float]

    def __str__(self) -> str:
        return (
            f"{self.name} x {self.x[0]:g} to {self.x[1]:g} m, y {self.y[0]:g} to {self.y[1]:g} m, "
            f"{self.z[0]:g} to {self.z[1]:g} m high"
        )


# The model in the home posture, plus 2 cm: legs and feet -0.08..0.15 x, +-0.17 y below 0.55 m;
# torso, arms and head -0.14..0.19 x, +-0.41 y, up to 1.27 m.
LEGS = Band("legs", (0.0, 0.55), (-0.10, 0.17), (-0.19, 0.19))
BODY = Band("body", (0.55, 1.30), (-0.16, 0.22), (-0.43, 0.43))
VALVE_MAX_DISTANCE_M = 5.0  # valve centre to the robot's start, horizontally
ARENA_HALF_M = 8.0  # the floor is 16 m x 16 m about the origin

# The mount in the valve's frame (x along the face normal, y lateral), as sim_worlds.scene builds it.
_STEM_M = 0.12
_WALL_HALF_M = (0.05, 1.5, 1.1)
_STAND_FOOT_HALF_M = 0.25

Point = tuple[float, float]


@dataclass(frozen=True)
class Part:
    """A bound of part of an object: the points within `radius` of a convex plan outline, from z_lo to z_hi."""

    what: str
    outline: tuple[Point, ...]  # one point, a segment's two ends, or a rectangle's corners in order
    radius: float
    z_lo: float
    z_hi: float


def _frame(x: float, y: float, yaw_deg: float) -> tuple[Point, Point, Point]:
    yaw = math.radians(yaw_deg)
    normal = (math.cos(yaw), math.sin(yaw))
    return (x, y), normal, (-normal[1], normal[0])


def _at(c: Point, n: Point, lat: Point, along_n: float, along_lat: float = 0.0) -> Point:
    return (c[0] + along_n * n[0] + along_lat * lat[0], c[1] + along_n * n[1] + along_lat * lat[1])


def _segment(what: str, c: Point, n: Point, lat: Point, half_lat: float, radius: float, z: tuple[float, float]) -> Part:
    """A part along the lateral direction through c: a rim, a disk, a horizontal pipe."""
    return Part(what, (_at(c, n, lat, 0.0, -half_lat), _at(c, n, lat, 0.0, half_lat)), radius, *z)


def _rectangle(
    what: str, c: Point, n: Point, lat: Point, half_n: float, half_lat: float, z: tuple[float, float]
) -> Part:
    corners = tuple(_at(c, n, lat, sn * half_n, sl * half_lat) for sn, sl in ((-1, -1), (1, -1), (1, 1), (-1, 1)))
    return Part(what, corners, 0.0, *z)


def valve_parts(valve: Valve) -> list[Part]:
    """The valve (wheel or lever), its stem and its mount."""
    c, n, lat = _frame(valve.position[0], valve.position[1], valve.yaw_deg)
    z = valve.position[2]
    parts = [_rectangle("the valve's stem", _at(c, n, lat, -0.07), n, lat, 0.05, 0.02, (z - 0.02, z + 0.02))]
    if valve.type == "wheel":
        r, tube = valve.radius_m, valve.rim_tube_radius_m
        parts.append(_rectangle("the valve's hub", c, n, lat, 0.02, 0.035, (z - 0.035, z + 0.035)))
        parts.append(_segment("the valve wheel", c, n, lat, r, tube, (z - r - tube, z + r + tube)))
    else:
        length = valve.handle_length_m  # it swings down from lateral, in the valve's face plane
        parts.append(_rectangle("the valve's hub", _at(c, n, lat, 0.005), n, lat, 0.025, 0.03, (z - 0.03, z + 0.03)))
        parts.append(
            Part(
                "the valve's handle",
                (_at(c, n, lat, 0.03), _at(c, n, lat, 0.03, length)),
                0.02,
                z - length - 0.02,
                z + 0.02,
            )
        )
    if valve.mount == "wall":
        half_x, half_y, half_z = _WALL_HALF_M
        parts.append(
            _rectangle("the valve's wall", _at(c, n, lat, -_STEM_M - half_x), n, lat, half_x, half_y, (0.0, 2 * half_z))
        )
    else:
        parts.append(
            _rectangle("the valve's stand", _at(c, n, lat, -_STEM_M - 0.05), n, lat, 0.05, 0.12, (0.0, z + 0.12))
        )
        parts.append(
            _rectangle(
                "the valve stand's foot",
                _at(c, n, lat, -_STEM_M - 0.06),
                n,
                lat,
                _STAND_FOOT_HALF_M,
                _STAND_FOOT_HALF_M,
                (0.0, 0.02),
            )
        )
    return parts


def distractor_parts(d) -> list[Part]:
    """One distractor (disk, ring, pipe, ball or box) in its own frame, yawed about z."""
    c, n, lat = _frame(d.position[0], d.position[1], d.yaw_deg)
    z = d.position[2]
    what = f"the {d.kind}"
    if d.kind == "disk":
        return [_segment(what, c, n, lat, d.radius_m, d.thickness_m / 2, (z - d.radius_m, z + d.radius_m))]
    if d.kind == "ring":
        outer = d.radius_m + d.tube_radius_m
        return [_segment(what, c, n, lat, d.radius_m, d.tube_radius_m, (z - outer, z + outer))]
    if d.kind == "pipe":
        if d.vertical:
            return [Part(what, (c,), d.radius_m, z - d.length_m / 2, z + d.length_m / 2)]
        return [_segment(what, c, n, lat, d.length_m / 2, d.radius_m, (z - d.radius_m, z + d.radius_m))]
    if d.kind == "ball":
        return [Part(what, (c,), d.radius_m, z - d.radius_m, z + d.radius_m)]
    sx, sy, sz = d.size_m
    return [_rectangle(what, c, n, lat, sx / 2, sy / 2, (z - sz / 2, z + sz / 2))]


def plan_distance(p: Point, a: Point, b: Point) -> float:
    """Distance in the plane from point p to the segment a-b."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    length2 = dx * dx + dy * dy
    t = 0.0 if length2 == 0.0 else max(0.0, min(1.0, ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / length2))
    return math.hypot(p[0] - a[0] - t * dx, p[1] - a[1] - t * dy)


def _cross(o: Point, a: Point, b: Point) -> float:
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _edges(outline: tuple[Point, ...]) -> list[tuple[Point, Point]]:
    if len(outline) <= 2:
        return [(outline[0], outline[-1])]
    return [(outline[i - 1], outline[i]) for i in range(len(outline))]


def _inside(p: Point, outline: tuple[Point, ...]) -> bool:
    if len(outline) < 3:
        return False
    signs = [_cross(a, b, p) for a, b in _edges(outline)]
    return all(s >= 0.0 for s in signs) or all(s <= 0.0 for s in signs)


def _crossing(a: Point, b: Point, c: Point, d: Point) -> bool:
    return _cross(a, b, c) * _cross(a, b, d) <= 0.0 and _cross(c, d, a) * _cross(c, d, b) <= 0.0 and (a != b and c != d)


def outline_distance(p: tuple[Point, ...], q: tuple[Point, ...]) -> float:
    """Distance in the plane between two convex outlines (points, segments or polygons); 0 when they meet."""
    if any(_inside(v, q) for v in p) or any(_inside(v, p) for v in q):
        return 0.0
    if any(_crossing(a, b, c, d) for a, b in _edges(p) for c, d in _edges(q)):
        return 0.0
    return min(
        min(plan_distance(v, a, b) for v in p for a, b in _edges(q)),
        min(plan_distance(v, a, b) for v in q for a, b in _edges(p)),
    )


def overlaps(part: Part, start: tuple[float, float, float]) -> bool:
    """Whether the part meets the robot standing at its start (x, y, yaw in degrees)."""
    x, y, yaw = start
    cos, sin = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    local = tuple((cos * (px - x) + sin * (py - y), -sin * (px - x) + cos * (py - y)) for px, py in part.outline)
    for band in (LEGS, BODY):
        if part.z_lo < band.z[1] and part.z_hi > band.z[0]:
            box = ((band.x[0], band.y[0]), (band.x[1], band.y[0]), (band.x[1], band.y[1]), (band.x[0], band.y[1]))
            distance = outline_distance(local, box)
            if distance == 0.0 or distance < part.radius:
                return True
    return False


def start_problems(world: World) -> list[tuple[KeyPath, str]]:
    """(key path, message) for each object inside the robot at its start, and a valve out of reach."""
    s = world.robot.start
    start = (s.x, s.y, s.yaw_deg)
    rule = (
        f"the robot stands at ({s.x:g}, {s.y:g}), yaw {s.yaw_deg:g} deg: nothing may come inside its {BODY}, "
        f"or its {LEGS} (x forward, y left of it)"
    )
    problems: list[tuple[KeyPath, str]] = []
    objects: list[tuple[KeyPath, list[Part]]] = []
    if world.valve is not None:
        v = world.valve
        distance = math.hypot(v.position[0] - s.x, v.position[1] - s.y)
        if distance > VALVE_MAX_DISTANCE_M:
            problems.append(
                (
                    ("valve", "position"),
                    f"the valve is {distance:.2f} m from the robot's start; it must "
                    f"be within {VALVE_MAX_DISTANCE_M} m (horizontally)",
                )
            )
        objects.append((("valve", "position"), valve_parts(v)))
    for i, d in enumerate(world.distractors):
        objects.append((("distractors", i, "position"), distractor_parts(d)))
    for path, parts in objects:
        hit = next((p for p in parts if overlaps(p, start)), None)
        if hit is not None:
            problems.append((path, f"{hit.what} overlaps the robot at its start; {rule}"))
    return problems
