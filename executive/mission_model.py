"""A checked mission as data: the world it names, its tree of nodes, its parameters and blackboard keys,
and the vocabulary of the mission format (node kinds, blackboard types, top-level keys).

`executive.mission` builds these from a YAML file after checking all of it; `executive.tree` turns
them into py_trees. Data only: nothing here reads a file or checks anything.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lowlevel.config_files import KeyPath, LoadedYaml

SCHEMA_VERSION = 1
COMPOSITES = ("sequence", "selector", "parallel")
DECORATORS = ("retry", "timeout", "inverter", "repeat", "guard")
LEAVES = ("skill", "condition", "action")
BLACKBOARD_TYPES = ("valve_estimate", "stance", "grasp", "number", "bool", "string")
TOP_KEYS = ("schema_version", "name", "description", "world", "tick_hz", "budget", "parameters", "blackboard", "tree")


@dataclass(frozen=True)
class WorldRef:
    """The world a mission names: a file (`path` as written) or an inline mapping (`inline`).

    `at` is where the mission names it (file:line:col), for errors about the world.
    """

    mission: str  # the mission file
    at: str
    mission_dir: Path
    path: str | None = None
    inline: LoadedYaml | None = None


WorldCheck = Callable[[WorldRef], list[str]]


@dataclass
class Node:
    """One node of the checked tree; `kind` is a composite, decorator or leaf type."""

    kind: str
    name: str
    path: KeyPath
    children: list[Node] = field(default_factory=list)
    options: dict[str, Any] = field(default_factory=dict)  # memory, policy, attempts, duration, count
    leaf: str | None = None  # the registry name for leaves
    params: dict[str, Any] = field(default_factory=dict)
    budget_s: float | None = None


@dataclass
class Mission:
    source: str
    name: str
    description: str
    world: WorldRef | None
    tick_hz: float
    budget_s: float
    parameters: dict[str, Any]
    blackboard: dict[str, dict[str, Any]]
    root: Node
