"""Quantities with units in mission files: `30 s`, `360 deg`, `0.3 m`, or a bare number in the declared unit.

Each parameter declares its unit; a value given in another unit of the same dimension is converted,
one of another dimension is an error naming both. Conversion only: no parameter knows its meaning here.
"""

from __future__ import annotations

import math
import re
from typing import Final

#: unit -> (dimension, factor to the dimension's base unit)
UNITS: Final[dict[str, tuple[str, float]]] = {
    "s": ("time", 1.0),
    "ms": ("time", 1e-3),
    "min": ("time", 60.0),
    "m": ("length", 1.0),
    "cm": ("length", 1e-2),
    "mm": ("length", 1e-3),
    "rad": ("angle", 1.0),
    "deg": ("angle", math.pi / 180.0),
    "N": ("force", 1.0),
    "Nm": ("torque", 1.0),
    "Hz": ("frequency", 1.0),
    "m/s": ("speed", 1.0),
    "rad/s": ("angular speed", 1.0),
    "deg/s": ("angular speed", math.pi / 180.0),
    "1": ("ratio", 1.0),
    "%": ("ratio", 0.01),
}
_QUANTITY = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([A-Za-z/%]+)\s*$")


class UnitError(ValueError):
    """A value whose unit is unknown or of the wrong dimension."""


def to_unit(value: object, unit: str) -> float:
    """`value` (a number in `unit`, or a string "<number> <unit>") expressed in `unit`."""
    if unit not in UNITS:
        raise UnitError(f"unknown unit {unit!r}")
    if isinstance(value, bool):
        raise UnitError(f"expected a number in {unit}, got {value!r}")
    if isinstance(value, (int, float)):
        number = float(value)
    elif isinstance(value, str):
        m = _QUANTITY.match(value)
        if not m:
            raise UnitError(f"expected a number in {unit} or a quantity like '30 {unit}', got {value!r}")
        given = m.group(2)
        if given not in UNITS:
            raise UnitError(f"unknown unit {given!r} in {value!r}; known: {', '.join(UNITS)}")
        dim, factor = UNITS[given]
        want_dim, want_factor = UNITS[unit]
        if dim != want_dim:
            raise UnitError(f"{value!r} is a {dim}, expected a {want_dim} (in {unit})")
        number = float(m.group(1)) * factor / want_factor
    else:
        raise UnitError(f"expected a number in {unit}, got {type(value).__name__} {value!r}")
    if not math.isfinite(number):
        raise UnitError(f"expected a finite number, got {value!r}")
    return number
