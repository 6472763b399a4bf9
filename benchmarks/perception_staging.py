"""Valve perception's views: the conditions of issue 6 as world documents, and where the robot stands to see them.

Each condition (`nominal`, `lighting`, `at_range`, `noisy`, `yawed`, `distractors`, `occluded`,
`absent`, `other_colour`) turns a `sim_worlds.random_world` world and a random generator into a
`Staged` view: the world, what the detector is asked for (the valve's colour and spoke count) and
where to aim. Everything random follows from the generator. Used by `benchmarks.bench_perception`;
it renders nothing and scores nothing.
"""

from __future__ import annotations

import colorsys
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from perception.valve_detector import ValveTarget
from sim_worlds.random_world import DISTRACTOR_COLORS, VALVE_COLORS, random_world
from sim_worlds.world_file import World

CAMERA_OFFSET_X_M = 0.09  # head camera ahead of the pelvis, at the home posture
CAMERA_HEIGHT_M = 1.19
OCCLUDER_STANDOFF_M = 0.25


@dataclass
class Staged:
    """A world to render and what to ask the detector for."""

    world: World
    target: ValveTarget
    aim: np.ndarray  # the valve's centre, or where it would be: the robot is placed from it
    occluder: int | None = None  # index of the occluding distractor, to measure the occlusion
    valve_is_target: bool = True  # False: the world's valve is not the one asked for


def _valve_frame(v: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    yaw = math.radians(v["yaw_deg"])
    normal = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    return np.array(v["position"], dtype=float), normal, np.cross([0.0, 0.0, 1.0], normal)


def _place_robot(
    doc: dict, aim: np.ndarray, range_m: float, rng: np.random.Generator, bearing_deg: float = 20.0
) -> None:
    """Stand the robot (facing +x) so that its head camera is `range_m` from `aim`."""
    dz = aim[2] - CAMERA_HEIGHT_M
    horizontal = math.sqrt(max(range_m**2 - dz**2, 0.09))
    bearing = math.radians(rng.uniform(-bearing_deg, bearing_deg))
    cam_xy = aim[:2] - horizontal * np.array([math.cos(bearing), math.sin(bearing)])
    doc["robot"] = {"start": {"x": float(cam_xy[0] - CAMERA_OFFSET_X_M), "y": float(cam_xy[1]), "yaw_deg": 0.0}}


def _target(color: list[float], spokes: int = 3) -> ValveTarget:
    """What the mission tells perception: the valve's colour and its model's spoke count (the
    detector decides wheel or lever itself)."""
    return ValveTarget(tuple(color), spokes=spokes)


def _base(seed: int, rng: np.random.Generator, range_m: tuple[float, float] = (1.0, 2.0)) -> dict:
    doc = random_world(seed).model_dump()
    doc["lighting"] = {"scale": 1.0}
    doc["distractors"] = []
    aim = np.array(doc["valve"]["position"])
    _place_robot(doc, aim, rng.uniform(*range_m), rng)
    return doc


def _staged(doc: dict, occluder: int | None = None) -> Staged:
    world = World.model_validate(doc, strict=False)
    return Staged(
        world, _target(doc["valve"]["color"], doc["valve"]["spokes"]), np.array(doc["valve"]["position"]), occluder
    )


def nominal(seed: int, rng: np.random.Generator) -> Staged:
    return _staged(_base(seed, rng))


def lighting(scale: float) -> Callable[[int, np.random.Generator], Staged]:
    def make(seed: int, rng: np.random.Generator) -> Staged:
        doc = _base(seed, rng)
        doc["lighting"] = {"scale": scale}
        return _staged(doc)

    return make


def at_range(range_m: float) -> Callable[[int, np.random.Generator], Staged]:
    def make(seed: int, rng: np.random.Generator) -> Staged:
        return _staged(_base(seed, rng, (range_m, range_m)))

    return make


def noisy(seed: int, rng: np.random.Generator) -> Staged:
    doc = _base(seed, rng)
    doc["sensors"] = {**doc["sensors"], "depth_noise_m_at_1m": 0.004, "color_noise": 6.0}
    return _staged(doc)


def yawed(seed: int, rng: np.random.Generator) -> Staged:
    doc = _base(seed, rng)
    doc["valve"]["yaw_deg"] = 150.0 if seed % 2 else -150.0
    _place_robot(doc, np.array(doc["valve"]["position"]), rng.uniform(1.0, 2.0), rng, bearing_deg=3.0)
    return _staged(doc)


def _distractor(kind: str, position: np.ndarray, yaw_deg: float, color: list[float], rng: np.random.Generator) -> dict:
    d: dict = {"kind": kind, "position": [float(c) for c in position], "yaw_deg": yaw_deg, "color": list(color)}
    if kind in ("disk", "ring"):
        d["radius_m"] = float(rng.uniform(0.08, 0.22))
    elif kind == "pipe":
        d.update(
            radius_m=float(rng.uniform(0.02, 0.06)),
            length_m=float(rng.uniform(0.4, 1.2)),
            vertical=bool(rng.random() < 0.5),
        )
    elif kind == "ball":
        d["radius_m"] = float(rng.uniform(0.05, 0.15))
    else:
        d["size_m"] = [float(rng.uniform(0.1, 0.3)) for _ in range(3)]
    return d


def _scatter(
    doc: dict,
    around: np.ndarray,
    normal: np.ndarray,
    lateral: np.ndarray,
    count: int,
    target_color: list[float],
    rng: np.random.Generator,
) -> None:
    """Distractors as random_world places them, about half of them in the target's colour."""
    yaw = math.degrees(math.atan2(normal[1], normal[0]))
    while len(doc["distractors"]) < count:
        p = (
            around
            + lateral * rng.uniform(-0.9, 0.9)
            + np.array([0, 0, rng.uniform(-0.45, 0.45)])
            + normal * rng.uniform(0.0, 0.05)
        )
        if np.linalg.norm(p - around) < 0.45 or not 0.15 < p[2] < 1.9:
            continue
        kind = ("disk", "ring", "pipe", "ball", "box")[int(rng.integers(5))]
        color = target_color if rng.random() < 0.5 else DISTRACTOR_COLORS[int(rng.integers(len(DISTRACTOR_COLORS)))]
        doc["distractors"].append(_distractor(kind, p, yaw, color, rng))


def distractors(seed: int, rng: np.random.Generator) -> Staged:
    doc = _base(seed, rng)
    centre, normal, lateral = _valve_frame(doc["valve"])
    _scatter(doc, centre, normal, lateral, int(rng.integers(3, 6)), doc["valve"]["color"], rng)
    return _staged(doc)


def occluded(seed: int, rng: np.random.Generator) -> Staged:
    """A wheel with a box between it and the camera hiding up to half of it (one side)."""
    doc = _base(seed, rng)
    doc["valve"]["type"] = "wheel"
    v = doc["valve"]
    centre, normal, lateral = _valve_frame(v)
    start = doc["robot"]["start"]
    camera = np.array([start["x"] + CAMERA_OFFSET_X_M, start["y"], CAMERA_HEIGHT_M])
    r = v["radius_m"]
    # The box's inner edge lies on the line of sight to the centre (half hidden), or up to a
    # quarter radius short of it; the box itself reaches well past the rim.
    along = camera - centre
    edge = centre + along * (OCCLUDER_STANDOFF_M / float(along @ normal))
    side = [lateral, -lateral, np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0])][int(rng.integers(4))]
    reach = 2.0 * r + 0.1
    position = edge + side * (reach / 2.0 + rng.uniform(0.0, 0.25) * r)
    horizontal = abs(side[2]) < 0.5
    size = [0.04, reach, 2 * r + 0.2] if horizontal else [0.04, 2 * r + 0.2, reach]
    doc["distractors"] = [
        {
            "kind": "box",
            "position": [float(c) for c in position],
            "yaw_deg": v["yaw_deg"],
            "size_m": size,
            "color": list(DISTRACTOR_COLORS[int(rng.integers(3))]),
        }
    ]
    return _staged(doc, occluder=0)


def _distinct_color(color: list[float], rng: np.random.Generator) -> list[float]:
    """Another valve colour whose hue is far from this one's (orange and yellow are too close)."""
    hue = colorsys.rgb_to_hsv(*color)[0] * 360.0
    far = [
        list(c) for c in VALVE_COLORS if abs((colorsys.rgb_to_hsv(*c)[0] * 360.0 - hue + 180.0) % 360.0 - 180.0) > 45.0
    ]
    return far[int(rng.integers(len(far)))]


def absent(seed: int, rng: np.random.Generator) -> Staged:
    """No valve; distractors where it would be, about half in the colour of the valve asked for."""
    doc = _base(seed, rng)
    centre, normal, lateral = _valve_frame(doc["valve"])
    target = doc["valve"]["color"]
    doc["valve"] = None
    _scatter(doc, centre, normal, lateral, int(rng.integers(2, 6)), target, rng)
    # The first one goes where the valve would have been, in the middle of the view, in its colour.
    kind = ("disk", "ring", "pipe", "ball", "box")[int(rng.integers(5))]
    doc["distractors"][0] = _distractor(kind, centre, math.degrees(math.atan2(normal[1], normal[0])), target, rng)
    world = World.model_validate(doc, strict=False)
    return Staged(world, _target(target), centre)


def other_colour(seed: int, rng: np.random.Generator) -> Staged:
    """A valve alone in view, of another colour than the one asked for."""
    doc = _base(seed, rng)
    staged = _staged(doc)
    return Staged(staged.world, _target(_distinct_color(doc["valve"]["color"], rng)), staged.aim, valve_is_target=False)
