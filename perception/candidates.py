"""A valve detector's candidate: a region of the target colour back-projected with the depth, the frame
it came from, and the scoring helpers the wheel and lever fits share (a ramp, the weakest evidence,
the depth noise, a distance to a polyline). It holds and scores; it fits nothing itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from lowlevel.camera_frame import CameraFrame


@dataclass(frozen=True)
class Rejected:
    kind: str
    score: float
    reason: str


@dataclass(frozen=True)
class FrameContext:
    frame: CameraFrame
    T_world_camera: np.ndarray  # the camera pose given with the frame
    mask: np.ndarray  # the target-colour mask, as used for the candidates
    up: np.ndarray  # world up in the camera frame
    rng: np.random.Generator


@dataclass
class Candidate:
    u: np.ndarray
    v: np.ndarray
    points: np.ndarray  # (N, 3) camera frame
    area_px: int
    stride: int  # each point stands for this many mask pixels
    touches_border: bool
    all_u: np.ndarray  # every mask pixel of the candidate (the points are a subsample)
    all_v: np.ndarray


def depth_noise_at_1m(depth: np.ndarray, uu: np.ndarray, vv: np.ndarray) -> float:
    """Per-pixel depth noise (m, one sigma, scaled to 1 m range as noise ~ range^2) around the
    pixels given, from second differences along rows: on a smooth surface z[i-1] - 2 z[i] +
    z[i+1] is noise of variance 6 sigma^2; the median ignores the depth edges."""
    patch = depth[vv.min() : vv.max() + 1, uu.min() : uu.max() + 1].astype(float)
    d2 = (patch[:, :-2] - 2.0 * patch[:, 1:-1] + patch[:, 2:]) / patch[:, 1:-1] ** 2
    d2 = d2[np.isfinite(d2)]
    if len(d2) < 20:
        return 0.0
    return float(np.median(np.abs(d2)) / 0.6745 / math.sqrt(6.0))


def distance_to_polyline(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Distance of each of (N, 2) points to the nearest segment of an (M, 2) polyline."""
    a, b = polyline[:-1], polyline[1:]
    ab = b - a
    t = np.clip(((points[:, None, :] - a[None]) * ab[None]).sum(-1) / np.maximum((ab * ab).sum(-1), 1e-12), 0.0, 1.0)
    nearest = a[None] + t[..., None] * ab[None]
    return np.linalg.norm(points[:, None, :] - nearest, axis=-1).min(1)


def ramp(x: float, lo: float, hi: float) -> float:
    """0 at or below lo, 1 at or above hi, linear between."""
    return float(np.clip((x - lo) / (hi - lo), 0.0, 1.0))


def weakest_of(scores: dict[str, float]) -> tuple[float, str]:
    name = min(scores, key=scores.__getitem__)
    return scores[name], name
