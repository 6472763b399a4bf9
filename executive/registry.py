"""The registry of leaf node types a mission may use: skills, conditions and actions, with typed parameters.

A mission file names leaves only from here (plus plugins registered through the `hubo_drc.nodes`
entry point: each is a function `register(registry)`), so a mission cannot run arbitrary code.
Each leaf declares its parameters (type, unit, range, default) and the blackboard keys it reads and
writes; the mission loader checks them before anything moves. It stores specs; it builds nothing.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Any, Literal

from skills.params import Param

ENTRY_POINT_GROUP = "hubo_drc.nodes"
LeafKind = Literal["skill", "condition", "action"]


@dataclass(frozen=True)
class LeafSpec:
    name: str
    kind: LeafKind
    doc: str
    factory: Callable[..., Any]  # (node_name, params: dict, context) -> py_trees Behaviour
    params: tuple[Param, ...] = ()
    reads: tuple[str, ...] = ()
    writes: tuple[str, ...] = ()

    def param(self, name: str) -> Param | None:
        return next((p for p in self.params if p.name == name), None)


@dataclass
class Registry:
    leaves: dict[str, LeafSpec] = field(default_factory=dict)

    def register(self, spec: LeafSpec) -> None:
        if spec.name in self.leaves:
            raise ValueError(f"leaf {spec.name!r} is registered twice")
        self.leaves[spec.name] = spec

    def get(self, name: str) -> LeafSpec | None:
        return self.leaves.get(name)

    def names(self, kind: LeafKind | None = None) -> list[str]:
        return sorted(n for n, s in self.leaves.items() if kind is None or s.kind == kind)

    def load_plugins(self) -> list[str]:
        """Run every `hubo_drc.nodes` entry point's register(registry); returns their names."""
        loaded = []
        for ep in entry_points(group=ENTRY_POINT_GROUP):
            ep.load()(self)
            loaded.append(ep.name)
        return loaded


def resolve_params(spec: LeafSpec, given: Mapping[str, Any]) -> tuple[dict[str, Any], list[tuple[str | None, str]]]:
    """Converted parameters and the problems found: (parameter name or None, message)."""
    values: dict[str, Any] = {}
    problems: list[tuple[str | None, str]] = []
    for key in given:
        if spec.param(key) is None:
            known = ", ".join(p.name for p in spec.params) or "none"
            problems.append((key, f"unknown parameter for {spec.name}; its parameters: {known}"))
    for p in spec.params:
        if p.name not in given:
            if p.required:
                problems.append((None, f"{spec.name} needs parameter {p.name!r} ({p.describe()})"))
            else:
                values[p.name] = p.default
            continue
        try:
            values[p.name] = p.convert(given[p.name])
        except ValueError as err:
            problems.append((p.name, f"{err} (expected {p.describe()})"))
    return values, problems
