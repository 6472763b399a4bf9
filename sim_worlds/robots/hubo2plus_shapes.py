"""The Hubo2+ builder's vocabulary: body, joint and inertia records, rotations and primitive shapes.

`hubo2plus_body` and `hubo2plus_hand` describe the robot with these; `build_hubo2plus` writes them
as MJCF. Units are the reference tables': metres, degrees for limits, 1e-6 kg m^2 for inertias. It
must not depend on MuJoCo or Pinocchio, and it holds no numbers of the robot itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

DEG = math.pi / 180.0
MICRO = 1e-6  # inertias in the tables are in 1e-6 kg m^2


@dataclass(frozen=True)
class Inertia:
    mass: float
    com: tuple[float, float, float]
    diag: tuple[float, float, float]  # 1e-6 kg m^2
    off: tuple[float, float, float] = (0.0, 0.0, 0.0)  # xy, xz, yz in 1e-6 kg m^2

    def mirrored(self) -> Inertia:
        x, y, z = self.com
        xy, xz, yz = self.off
        return Inertia(self.mass, (x, -y, z), self.diag, (-xy, xz, -yz))


@dataclass(frozen=True)
class JointSpec:
    name: str
    axis: tuple[float, float, float]
    lo_deg: float
    hi_deg: float
    vmax: float  # rad/s
    tau: float  # N m
    cls: str


@dataclass
class BodySpec:
    name: str
    pos: tuple[float, float, float]
    inertia: Inertia | None
    joint: JointSpec | None = None
    quat: tuple[float, float, float, float] | None = None
    geoms: list[dict] = field(default_factory=list)
    sites: list[dict] = field(default_factory=list)
    cameras: list[dict] = field(default_factory=list)
    children: list[BodySpec] = field(default_factory=list)


def quat_from_matrix(r: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    m = r
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = ((m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s)
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = ((m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s)
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = ((m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s)
    n = math.sqrt(sum(c * c for c in q))
    w, x, y, z = (c / n for c in q)
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    return (w, x, y, z)


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def box_inertia(mass: float, half: tuple[float, float, float], com=(0.0, 0.0, 0.0)) -> Inertia:
    a, b, c = (2 * h for h in half)
    k = mass / 12.0 / MICRO
    return Inertia(mass, com, (k * (b * b + c * c), k * (a * a + c * c), k * (a * a + b * b)))


def capsule(p0, p1, r: float, **kw) -> dict:
    return dict(type="capsule", fromto=(*p0, *p1), size=(r,), **kw)


def box(centre, half, quat=None, **kw) -> dict:
    g = dict(type="box", pos=centre, size=half, **kw)
    if quat is not None:
        g["quat"] = quat
    return g
