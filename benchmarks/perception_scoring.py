"""Valve perception's ground truth and one frame's score: what the detector should have reported, and how far off it was.

The truth comes from the world file and the simulator's valve joint, never from `perception/`;
a detection farther than WRONG_DETECTION_M from the valve, or of the other kind, is a wrong one,
not an inaccurate one. Used by `benchmarks.bench_perception`; it renders nothing and runs no detector.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from perception.geometry import wrap_angle
from perception.valve_detector import LeverDetection, NotFound, WheelDetection
from sim_worlds.world_file import World

WRONG_DETECTION_M = 0.05  # a detection this far from the valve is a wrong one, not an inaccurate one


@dataclass(frozen=True)
class Truth:
    """The valve's pose in the world, as the detector should report it."""

    kind: str
    centre: np.ndarray
    normal: np.ndarray
    size_m: float  # wheel radius or lever length
    angle_rad: float  # wheel: joint angle; lever: handle angle below horizontal
    spokes: int


def valve_truth(world: World, angle_rad: float) -> Truth:
    v = world.valve
    yaw = math.radians(v.yaw_deg)
    normal = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    size = v.radius_m if v.type == "wheel" else v.handle_length_m
    return Truth(v.type, np.array(v.position, dtype=float), normal, size, angle_rad, v.spokes)


@dataclass
class Score:
    """One frame's outcome; errors are NaN when nothing (or the wrong thing) was detected."""

    found: bool
    wrong: bool
    centre_mm: float = math.nan
    depth_mm: float = math.nan
    normal_deg: float = math.nan
    size_mm: float = math.nan
    angle_deg: float = math.nan
    detect_ms: float = math.nan
    render_ms: float = math.nan
    range_m: float = math.nan
    kind: str = ""
    note: str = ""  # what went wrong, for --show-failures
    seed: int = -1
    first_render: bool = False


def score(det: WheelDetection | LeverDetection | NotFound, truth: Truth, camera_at: np.ndarray) -> Score:
    if isinstance(det, NotFound):
        return Score(False, False, kind=truth.kind, note=det.reason)
    centre = det.centre_world()
    err = centre - truth.centre
    if det.kind != truth.kind or np.linalg.norm(err) > WRONG_DETECTION_M:
        return Score(
            False, True, kind=truth.kind, note=f"{det.kind} detected {np.linalg.norm(err):.2f} m from the {truth.kind}"
        )
    ray = centre - camera_at
    ray /= np.linalg.norm(ray)
    normal_deg = math.degrees(math.acos(float(np.clip(det.normal_world() @ truth.normal, -1.0, 1.0))))
    if isinstance(det, WheelDetection):
        size = det.radius_m - truth.size_m
        angle = float(wrap_angle(det.spoke_angle_rad - truth.angle_rad, 2 * math.pi / truth.spokes))
    else:
        size = det.length_m - truth.size_m
        angle = float(wrap_angle(det.angle_rad - truth.angle_rad))
    return Score(
        True,
        False,
        float(np.linalg.norm(err)) * 1e3,
        abs(float(err @ ray)) * 1e3,
        normal_deg,
        abs(size) * 1e3,
        abs(math.degrees(angle)),
        kind=truth.kind,
    )
