"""Whether a world puts anything where the robot stands at its start, and how far the valve is.

The robot standing at its start in the home posture fits in a vertical cylinder of
`ROBOT_RADIUS_M` about its start (x, y), from the floor up to `ROBOT_HEIGHT_M` (a test measures
the MuJoCo model against both). Each object a world builds (the valve, its wall or stand, each
distractor) is bounded by plan capsules: a horizontal segment with a radius, over a height
range; an object overlaps the robot when one of its capsules reaches into the cylinder at a
height the cylinder spans. The mount's sizes follow `sim_worlds.scene` (a test builds the scene
and checks the bounds hold its geoms). It measures and reports; it builds nothing and imports
no physics.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from lowlevel.config_files import KeyPath

if TYPE_CHECKING:
    from sim_worlds.world_file import Valve, World

ROBOT_RADIUS_M = 0.45  # the fingertips of the home posture reach 0.44 m from the start's vertical
ROBOT_HEIGHT_M = 1.30  # the head's top is 1.27 m above the floor
VALVE_MAX_DISTANCE_M = 5.0  # valve centre to the robot's start, horizontally
ARENA_HALF_M = 8.0  # the floor is 16 m x 16 m about the origin

# The mount in the valve's frame (x along the face normal, y lateral), as sim_worlds.scene builds it.
_STEM_M = 0.12
_WALL_HALF_M = (0.05, 1.5, 1.1)
_STAND_FOOT_HALF_M = 0.25


@dataclass(frozen=True)
class Capsule:
    """A bound of part of an object: points within `radius` of the plan segment a-b, between z_lo and z_hi."""

    what: str
    a: tuple[float, float]
    b: tuple[float, float]
    radius: float
    z_lo: float
    z_hi: float


def _frame(x: float, y: float, yaw_deg: float) -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
    yaw = math.radians(yaw_deg)
    normal = (math.cos(yaw), math.sin(yaw))
    return (x, y), normal, (-normal[1], normal[0])


def _along(c: tuple[float, float], d: tuple[float, float], s: float) -> tuple[float, float]:
    return (c[0] + s * d[0], c[1] + s * d[1])


def _segment(what: str, c: tuple[float, float], d: tuple[float, float], half: float, radius: float,
             z_lo: float, z_hi: float) -> Capsule:
    return Capsule(what, _along(c, d, -half), _along(c, d, half), radius, z_lo, z_hi)


def valve_capsules(valve: "Valve") -> list[Capsule]:
    """The valve (wheel or lever), its stem and its mount."""
    c, n, lat = _frame(valve.position[0], valve.position[1], valve.yaw_deg)
    z = valve.position[2]
    parts = [Capsule("the valve's stem", _along(c, n, -_STEM_M - 0.02), _along(c, n, 0.03), 0.04, z - 0.04, z + 0.04)]
    if valve.type == "wheel":
        r, tube = valve.radius_m, valve.rim_tube_radius_m
        parts.append(_segment("the valve wheel", c, lat, r, tube, z - r - tube, z + r + tube))
    else:
        length = valve.handle_length_m
        parts.append(Capsule("the valve's handle", c, _along(_along(c, lat, length), n, 0.03), 0.05,
                             z - length - 0.02, z + 0.05))
    if valve.mount == "wall":
        half_x, half_y, half_z = _WALL_HALF_M
        parts.append(_segment("the valve's wall", _along(c, n, -_STEM_M - half_x), lat, half_y, half_x,
                              0.0, 2 * half_z))
    else:
        parts.append(_segment("the valve's stand", _along(c, n, -_STEM_M - 0.04), lat, 0.12, 0.08, 0.0, z + 0.12))
        parts.append(_segment("the valve stand's foot", _along(c, n, -_STEM_M - 0.06), lat, _STAND_FOOT_HALF_M,
                              _STAND_FOOT_HALF_M, 0.0, 0.02))
    return parts


def distractor_capsules(d) -> list[Capsule]:
    """One distractor (disk, ring, pipe, ball or box) in its own frame, yawed about z."""
    c, n, lat = _frame(d.position[0], d.position[1], d.yaw_deg)
    z = d.position[2]
    what = f"the {d.kind}"
    if d.kind == "disk":
        return [_segment(what, c, lat, d.radius_m, d.thickness_m / 2, z - d.radius_m, z + d.radius_m)]
    if d.kind == "ring":
        outer = d.radius_m + d.tube_radius_m
        return [_segment(what, c, lat, d.radius_m, d.tube_radius_m, z - outer, z + outer)]
    if d.kind == "pipe":
        if d.vertical:
            return [Capsule(what, c, c, d.radius_m, z - d.length_m / 2, z + d.length_m / 2)]
        return [_segment(what, c, lat, d.length_m / 2, d.radius_m, z - d.radius_m, z + d.radius_m)]
    if d.kind == "ball":
        return [Capsule(what, c, c, d.radius_m, z - d.radius_m, z + d.radius_m)]
    sx, sy, sz = d.size_m  # a box: a capsule along its longer plan side covers it
    if sy >= sx:
        return [_segment(what, c, lat, sy / 2, sx / 2, z - sz / 2, z + sz / 2)]
    return [_segment(what, c, n, sx / 2, sy / 2, z - sz / 2, z + sz / 2)]


def plan_distance(p: tuple[float, float], a: tuple[float, float], b: tuple[float, float]) -> float:
    """Distance in the plane from point p to the segment a-b."""
    dx, dy = b[0] - a[0], b[1] - a[1]
    length2 = dx * dx + dy * dy
    t = 0.0 if length2 == 0.0 else max(0.0, min(1.0, ((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / length2))
    return math.hypot(p[0] - a[0] - t * dx, p[1] - a[1] - t * dy)


def intrusion_m(capsule: Capsule, start: tuple[float, float]) -> float:
    """How far the capsule reaches into the robot's start cylinder (0 when it stays clear)."""
    if capsule.z_hi <= 0.0 or capsule.z_lo >= ROBOT_HEIGHT_M:
        return 0.0
    return max(0.0, ROBOT_RADIUS_M + capsule.radius - plan_distance(start, capsule.a, capsule.b))


def start_problems(world: "World") -> list[tuple[KeyPath, str]]:
    """(key path, message) for each object inside the robot's start volume, and a valve out of reach."""
    s = world.robot.start
    start = (s.x, s.y)
    rule = (f"nothing may come within {ROBOT_RADIUS_M} m of the robot's start ({s.x:g}, {s.y:g}) below "
            f"{ROBOT_HEIGHT_M} m, where the robot stands")
    problems: list[tuple[KeyPath, str]] = []
    objects: list[tuple[KeyPath, list[Capsule]]] = []
    if world.valve is not None:
        v = world.valve
        distance = math.hypot(v.position[0] - s.x, v.position[1] - s.y)
        if distance > VALVE_MAX_DISTANCE_M:
            problems.append((("valve", "position"), f"the valve is {distance:.2f} m from the robot's start; it must "
                                                    f"be within {VALVE_MAX_DISTANCE_M} m (horizontally)"))
        objects.append((("valve", "position"), valve_capsules(v)))
    for i, d in enumerate(world.distractors):
        objects.append((("distractors", i, "position"), distractor_capsules(d)))
    for path, capsules in objects:
        worst = max(capsules, key=lambda c: intrusion_m(c, start))
        depth = intrusion_m(worst, start)
        if depth > 0.0:
            problems.append((path, f"{worst.what} reaches {depth:.2f} m into the robot at its start; {rule}"))
    return problems
