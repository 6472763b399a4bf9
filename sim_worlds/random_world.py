"""Random valve worlds inside documented ranges, deterministic per seed (for campaigns and tests).

The ranges (also in the README) are those of the DRC valve task around a robot starting at the
origin facing +x. It returns a validated `World`; building it is `sim_worlds.scene`'s job.
"""

from __future__ import annotations

import math

import numpy as np

from sim_worlds.world_file import World

VALVE_DISTANCE_M = (1.0, 2.5)  # along x, from the robot's start
VALVE_LATERAL_M = (-0.5, 0.5)
VALVE_HEIGHT_M = (0.81, 1.22)  # DRC: 32-48 in
VALVE_YAW_OFF_FACING_DEG = (-30.0, 30.0)
WHEEL_RADIUS_M = (0.10, 0.20)
LEVER_LENGTH_M = (0.25, 0.40)
RESISTANCE_N = (5.0, 22.0)  # DRC: at most 5 lbf at the handle
LIGHTING_SCALE = (0.3, 2.0)
DISTRACTOR_COUNT = (0, 4)
DISTRACTOR_CLEARANCE_M = 0.45  # no distractor centre this close to the valve centre

VALVE_COLORS = ([0.80, 0.08, 0.06], [0.95, 0.55, 0.05], [0.90, 0.80, 0.10], [0.10, 0.65, 0.20])
DISTRACTOR_COLORS = (
    [0.10, 0.30, 0.80],
    [0.55, 0.55, 0.58],
    [0.45, 0.20, 0.60],
    [0.15, 0.15, 0.15],
    [0.80, 0.08, 0.06],
    [0.95, 0.95, 0.95],
)


def _u(rng: np.random.Generator, lo_hi: tuple[float, float]) -> float:
    return float(rng.uniform(*lo_hi))


def random_world(seed: int) -> World:
    """A world drawn from the ranges above; the same seed always gives the same world."""
    rng = np.random.default_rng(seed)
    kind = "wheel" if rng.random() < 0.5 else "lever"
    x, y, z = _u(rng, VALVE_DISTANCE_M), _u(rng, VALVE_LATERAL_M), _u(rng, VALVE_HEIGHT_M)
    yaw = 180.0 + _u(rng, VALVE_YAW_OFF_FACING_DEG)
    yaw = (yaw + 180.0) % 360.0 - 180.0
    color = VALVE_COLORS[int(rng.integers(len(VALVE_COLORS)))]
    valve = {
        "type": kind,
        "position": [x, y, z],
        "yaw_deg": yaw,
        "radius_m": _u(rng, WHEEL_RADIUS_M),
        "handle_length_m": _u(rng, LEVER_LENGTH_M),
        "resistance_n": _u(rng, RESISTANCE_N),
        "color": list(color),
        "mount": "wall" if rng.random() < 0.6 else "stand",
    }
    distractors = []
    face = np.array([math.cos(math.radians(yaw)), math.sin(math.radians(yaw)), 0.0])
    lateral = np.array([-face[1], face[0], 0.0])
    centre = np.array([x, y, z])
    n = int(rng.integers(DISTRACTOR_COUNT[0], DISTRACTOR_COUNT[1] + 1))
    while len(distractors) < n:
        offset = lateral * rng.uniform(-1.4, 1.4) + np.array([0, 0, rng.uniform(-0.5, 0.6)])
        p = centre + offset + face * rng.uniform(0.0, 0.05)
        if np.linalg.norm(p - centre) < DISTRACTOR_CLEARANCE_M or not 0.15 < p[2] < 1.9:
            continue
        kind_d = ("disk", "ring", "pipe", "ball", "box")[int(rng.integers(5))]
        d: dict = {
            "kind": kind_d,
            "position": [float(c) for c in p],
            "yaw_deg": yaw,
            "color": list(DISTRACTOR_COLORS[int(rng.integers(len(DISTRACTOR_COLORS)))]),
        }
        if kind_d in ("disk", "ring"):
            d["radius_m"] = _u(rng, (0.08, 0.22))
        elif kind_d == "pipe":
            d["radius_m"] = _u(rng, (0.02, 0.06))
            d["length_m"] = _u(rng, (0.4, 1.2))
            d["vertical"] = bool(rng.random() < 0.5)
        elif kind_d == "ball":
            d["radius_m"] = _u(rng, (0.05, 0.15))
        else:
            d["size_m"] = [_u(rng, (0.1, 0.3)) for _ in range(3)]
        distractors.append(d)
    return World.model_validate(
        {
            "name": f"random_{seed}",
            "seed": seed,
            "valve": valve,
            "lighting": {"scale": _u(rng, LIGHTING_SCALE)},
            "distractors": distractors,
        },
        strict=False,
    )
