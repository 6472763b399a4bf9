"""Typed, unit- and range-checked parameters: what a skill or a mission leaf accepts, and its checks.

A skill declares its parameters as a frozen dataclass whose fields carry `param(...)` metadata
(unit, range, documentation); `params_of` turns that into `Param`s the mission loader checks and
documents, and `make_params` builds the dataclass from checked values. Values are in the declared
unit (`360 deg` stays 360.0 for a parameter declared in deg; `0.5 s` for one in ms is 500.0).
It checks and converts values; it knows nothing of what a parameter means.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import dataclass
from typing import Any, Literal

from lowlevel.units import UNITS, UnitError, to_unit

REQUIRED: Any = object()
ParamType = Literal["float", "int", "bool", "str", "choice"]


@dataclass(frozen=True)
class Param:
    name: str
    type: ParamType
    doc: str
    unit: str | None = None
    default: Any = REQUIRED
    min: float | None = None
    max: float | None = None
    choices: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.unit is not None and self.unit not in UNITS:
            raise ValueError(f"parameter {self.name}: unknown unit {self.unit!r}")

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def describe(self) -> str:
        rng = ""
        if self.min is not None or self.max is not None:
            rng = f" in [{'' if self.min is None else f'{self.min:g}'}, {'' if self.max is None else f'{self.max:g}'}]"
        unit = f" {self.unit}" if self.unit else ""
        if self.type == "choice":
            return f"one of {', '.join(self.choices)}"
        return f"{self.type}{unit}{rng}"

    def convert(self, value: Any) -> Any:
        """The value in this parameter's type and unit; ValueError saying what was expected."""
        if self.type == "bool":
            if not isinstance(value, bool):
                raise ValueError(f"expected true or false, got {value!r}")
            return value
        if self.type == "str":
            if not isinstance(value, str):
                raise ValueError(f"expected a string, got {value!r}")
            return value
        if self.type == "choice":
            if value not in self.choices:
                raise ValueError(f"expected one of {', '.join(self.choices)}, got {value!r}")
            return value
        if self.type == "int":
            if isinstance(value, bool) or not isinstance(value, int):
                raise ValueError(f"expected an integer, got {value!r}")
            number: float = value
        else:
            try:
                number = to_unit(value, self.unit) if self.unit else _plain_number(value)
            except UnitError as err:
                raise ValueError(str(err)) from None
        if self.min is not None and number < self.min:
            raise ValueError(f"{number:g}{' ' + self.unit if self.unit else ''} is below the minimum {self.min:g}")
        if self.max is not None and number > self.max:
            raise ValueError(f"{number:g}{' ' + self.unit if self.unit else ''} is above the maximum {self.max:g}")
        return number


def _plain_number(value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise UnitError(f"expected a number, got {value!r}")
    return float(value)


def param(
    default: Any = REQUIRED, doc: str = "", unit: str | None = None, min: float | None = None, max: float | None = None
) -> Any:
    """A dataclass field that is a skill parameter (its type comes from the annotation)."""
    meta = {"doc": doc, "unit": unit, "min": min, "max": max}
    if default is REQUIRED:
        return dataclasses.field(metadata=meta)
    return dataclasses.field(default=default, metadata=meta)


def params_of(cls: type) -> tuple[Param, ...]:
    """The `Param`s of a parameters dataclass, in field order."""
    hints = typing.get_type_hints(cls)
    out = []
    for f in dataclasses.fields(cls):
        hint, meta = hints[f.name], f.metadata
        choices: tuple[str, ...] = ()
        if typing.get_origin(hint) is Literal:
            kind, choices = "choice", tuple(str(c) for c in typing.get_args(hint))
        else:
            kind = {float: "float", int: "int", bool: "bool", str: "str"}.get(hint)
            if kind is None:
                raise TypeError(f"{cls.__name__}.{f.name}: parameters are float, int, bool, str or Literal, not {hint}")
        default = f.default if f.default is not dataclasses.MISSING else REQUIRED
        out.append(
            Param(
                f.name,
                kind,
                meta.get("doc", ""),
                unit=meta.get("unit"),
                default=default,
                min=meta.get("min"),
                max=meta.get("max"),
                choices=choices,
            )
        )
    return tuple(out)


def make_params(cls: type, values: dict[str, Any] | None = None) -> Any:
    """The parameters dataclass from values by name, each converted and range-checked.

    Raises ValueError naming every bad or unknown parameter; missing ones take their defaults.
    """
    values = dict(values or {})
    problems, kwargs = [], {}
    for p in params_of(cls):
        if p.name not in values:
            if p.required:
                problems.append(f"{p.name}: missing ({p.describe()})")
            continue
        try:
            kwargs[p.name] = p.convert(values.pop(p.name))
        except ValueError as err:
            problems.append(f"{p.name}: {err} (expected {p.describe()})")
    problems += [f"{k}: unknown parameter" for k in values]
    if problems:
        raise ValueError(f"{cls.__name__}: " + "; ".join(problems))
    return cls(**kwargs)
