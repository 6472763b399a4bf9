"""Per-joint position range, maximum speed and torque of the robot, read from its MJCF file.

The MJCF is the one source of these numbers (each joint's `range` and `user="vmax tau_max"`);
this reader uses the XML alone, so the low level never needs MuJoCo to know its limits.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from lowlevel.errors import UserError
from lowlevel.joints import HUBO2PLUS_JOINTS


@dataclass(frozen=True)
class JointLimit:
    lower: float  # rad
    upper: float  # rad
    vmax: float  # rad/s
    tau_max: float  # N m


def read_joint_limits(mjcf_path: str | Path) -> dict[str, JointLimit]:
    """Limits of every actuated Hubo2+ joint (a finger's are its first knuckle's), by Hubo-Ach name."""
    path = Path(mjcf_path)
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as err:
        raise UserError(f"{path}: cannot read the robot model: {err}") from None
    found: dict[str, JointLimit] = {}
    for el in root.iter("joint"):
        name = el.get("name", "")
        key = name[:-3] if name.endswith("_k1") else name
        span, user = el.get("range"), el.get("user")
        if key not in HUBO2PLUS_JOINTS or not span or not user:
            continue
        lo, hi = (float(v) for v in span.split())
        vmax, tau = (float(v) for v in user.split()[:2])
        found[key] = JointLimit(lo, hi, vmax, tau)
    missing = [j for j in HUBO2PLUS_JOINTS if j not in found]
    if missing:
        raise UserError(f"{path}: no range/user limits for joints {', '.join(missing)}")
    return found
