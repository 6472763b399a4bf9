"""Mission files: load a YAML mission and check all of it before anything moves.

A mission names its world, its tick rate and budget, typed mission parameters, typed blackboard
keys, and a tree of composites (sequence, selector, parallel), decorators (retry, timeout,
inverter, repeat, guard) and leaves from the registry with their parameters. Every mistake is
reported in one pass as `file:line:col: path: what was found, what was expected`: unknown node
types, unknown or missing parameters, wrong types and units, out-of-range values, undeclared
blackboard keys or ones read before anything writes them, bad YAML. Whether the world the mission
names exists and is valid is checked by a `check_world` the caller passes (the mission format
knows worlds only as a path or a mapping). Loading only reads and checks; building the py_trees
tree is `executive.tree`'s job; the checked mission's types are `executive.mission_model`'s.
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path
from typing import Any

from executive.mission_model import (
    BLACKBOARD_TYPES,
    COMPOSITES,
    DECORATORS,
    LEAVES,
    SCHEMA_VERSION,
    TOP_KEYS,
    Mission,
    Node,
    WorldCheck,
    WorldRef,
)
from executive.registry import Registry, resolve_params
from skills.params import Param
from lowlevel.config_files import ConfigError, KeyPath, LoadedYaml, parse_yaml, read_yaml, short_repr, shorten_values
from lowlevel.units import UNITS

__all__ = [
    "BLACKBOARD_TYPES",
    "SCHEMA_VERSION",
    "Mission",
    "Node",
    "WorldCheck",
    "WorldRef",
    "load_mission",
    "load_mission_doc",
    "mission_from_text",
]

_NODE_FIELDS = {
    "sequence": ("name", "memory", "children", "budget"),
    "selector": ("name", "memory", "children", "budget"),
    "parallel": ("name", "policy", "children", "budget"),
    "retry": ("name", "attempts", "child", "budget"),
    "timeout": ("name", "duration", "child"),
    "inverter": ("name", "child", "budget"),
    "repeat": ("name", "count", "child", "budget"),
    "guard": ("name", "condition", "child", "budget"),
}
_LEAF_FIELDS = ("name", "params", "budget")
_TIME = Param("budget", "float", "time budget", unit="s", min=0.001, max=86400)
_PARAMETER_KEYS = ("type", "value", "unit", "min", "max", "choices", "doc")
_PARAMETER_TYPES = ("float", "int", "bool", "str", "choice")
_IDENTIFIER = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
# What a blackboard key's `initial` may be, by the key's type; structured values start empty.
_INITIAL_TYPES: dict[str, tuple[type, ...]] = {"number": (int, float), "bool": (bool,), "string": (str,)}


class _Checker:
    def __init__(self, doc: LoadedYaml, registry: Registry, check_world: WorldCheck | None):
        self.doc, self.registry, self.check_world = doc, registry, check_world
        self.problems: list[str] = []
        self.parameters: dict[str, tuple[Any, str | None]] = {}  # name -> (value, unit)
        self.bad_parameters: set[str] = set()  # declared, but the declaration is already reported
        self.names: dict[str, KeyPath] = {}

    def problem(self, path: KeyPath, message: str, key: bool = False) -> None:
        self.problems.append(f"{self.doc.where(path, key=key)}: {self.doc.label(path)}: {message}")

    def convert(self, param: Param, value: Any, path: KeyPath) -> Any:
        if isinstance(value, str) and value.startswith("$"):
            ref = value[1:]
            if ref in self.bad_parameters:
                return None
            if ref not in self.parameters:
                self.problem(
                    path,
                    f"{short_repr(value)} names no mission parameter; parameters: "
                    f"{', '.join(self.parameters) or 'none'}",
                )
                return None
            pvalue, punit = self.parameters[ref]
            value = f"{pvalue} {punit}" if punit else pvalue
        try:
            return param.convert(value)
        except ValueError as err:
            self.problem(path, f"{shorten_values(str(err), value)} (expected {param.describe()})")
            return None

    # --- the top level ---------------------------------------------------------------------------

    def mission(self) -> Mission | None:
        data = self.doc.data
        if data is None:
            self.problem((), "the file is empty")
            return None
        if not isinstance(data, dict):
            self.problem((), "expected a mapping with schema_version, name, tree, ...")
            return None
        for key in data:
            if key not in TOP_KEYS:
                self.problem((key,), f"unknown key; expected one of: {', '.join(TOP_KEYS)}", key=True)
        version = data.get("schema_version")
        if type(version) is not int or version != SCHEMA_VERSION:  # not `true`, not 1.0
            self.problem(
                ("schema_version",), f"expected {SCHEMA_VERSION} (the only schema version), got {short_repr(version)}"
            )
        name = data.get("name")
        if not isinstance(name, str) or not name.strip():
            self.problem(("name",), f"expected the mission's name (a non-empty string), got {short_repr(name)}")
        description = data.get("description", "")
        if not isinstance(description, str):
            self.problem(("description",), f"expected text, got {short_repr(description)}")
        world = self.world(data)
        tick = self.convert(
            Param("tick_hz", "float", "tick rate", unit="Hz", min=1, max=100), data.get("tick_hz", 20), ("tick_hz",)
        )
        budget = self.convert(_TIME, data.get("budget", "30 min"), ("budget",))
        self.mission_parameters(data.get("parameters", {}))
        blackboard = self.blackboard(data.get("blackboard", {}))
        if world is not None and self.check_world is not None:
            self.problems.extend(self.check_world(world))
        if "tree" not in data:
            self.problem(("tree",), "required key is missing: the mission's behaviour tree")
            return None
        root = self.node(data["tree"], ("tree",))
        if root is not None:
            self.check_blackboard(root, blackboard)
        if self.problems or root is None:
            return None
        return Mission(
            self.doc.source,
            name,
            description,
            world,
            tick,
            budget,
            {k: v for k, (v, _) in self.parameters.items()},
            blackboard,
            root,
        )

    def world(self, data: dict) -> WorldRef | None:
        if "world" not in data or data["world"] is None:
            return None
        world, at = data["world"], self.doc.where(("world",))
        mission_dir = Path(self.doc.source).parent
        if isinstance(world, str) and any(ord(c) < 32 for c in world):
            self.problem(("world",), f"a world file path has no control characters, got {short_repr(world)}")
            return None
        if isinstance(world, str) and world.strip():
            return WorldRef(self.doc.source, at, mission_dir, path=world)
        if isinstance(world, dict):
            return WorldRef(self.doc.source, at, mission_dir, inline=self.doc.sub(("world",), world))
        got = "an empty path" if isinstance(world, str) else short_repr(world)
        self.problem(("world",), f"expected a world file path or an inline world mapping, got {got}")
        return None

    def mission_parameters(self, params: Any) -> None:
        if params is None:
            return
        if not isinstance(params, dict):
            self.problem(("parameters",), "expected a mapping of parameter name -> {type, value, ...}")
            return
        for name, decl in params.items():
            path = ("parameters", name)
            before = len(self.problems)
            spec = self.parameter_spec(name, decl, path)
            if spec is None or len(self.problems) > before:
                if isinstance(name, str):
                    self.bad_parameters.add(name)
                continue
            value = self.convert(spec, decl["value"], path + ("value",))
            if value is not None:
                self.parameters[name] = (value, spec.unit)
            elif isinstance(name, str):
                self.bad_parameters.add(name)

    def parameter_spec(self, name: Any, decl: Any, path: KeyPath) -> Param | None:
        """The declared parameter, or None with every mistake in its declaration reported."""
        if not isinstance(name, str) or not _IDENTIFIER.match(name):
            self.problem(
                path, f"a parameter's name is letters, digits and _ (used as $name), got {short_repr(name)}", key=True
            )
            return None
        if not isinstance(decl, dict):
            self.problem(path, "expected {type, value, unit?, min?, max?, choices?, doc?}")
            return None
        for k in decl:
            if k not in _PARAMETER_KEYS:
                self.problem(path + (k,), f"unknown key; expected {', '.join(_PARAMETER_KEYS)}", key=True)
        ptype = decl.get("type")
        if not isinstance(ptype, str) or ptype not in _PARAMETER_TYPES:
            self.problem(path + ("type",), f"expected {', '.join(_PARAMETER_TYPES)}, got {short_repr(ptype)}")
            return None
        unit = decl.get("unit")
        if unit is not None and (ptype != "float" or not isinstance(unit, str) or unit not in UNITS):
            why = f"one of {', '.join(UNITS)}" if ptype == "float" else "no unit: only float parameters have one"
            self.problem(path + ("unit",), f"expected {why}, got {short_repr(unit)}")
        bounds: dict[str, float] = {}
        for k in ("min", "max"):
            if decl.get(k) is None:
                continue
            bound = decl[k]
            if ptype not in ("float", "int"):
                self.problem(path + (k,), f"only float and int parameters have a {k}")
            elif isinstance(bound, bool) or not isinstance(bound, (int, float)) or not math.isfinite(bound):
                self.problem(
                    path + (k,), f"expected a finite number (in the parameter's unit), got {short_repr(bound)}"
                )
            else:
                bounds[k] = bound
        if "min" in bounds and "max" in bounds and bounds["min"] > bounds["max"]:
            self.problem(path + ("min",), f"min {bounds['min']:g} is above max {bounds['max']:g}")
        choices = decl.get("choices")
        if ptype == "choice":
            if not isinstance(choices, list) or not choices or not all(isinstance(c, str) and c for c in choices):
                self.problem(
                    path + ("choices",),
                    f"a choice parameter needs a non-empty list of strings, got {short_repr(choices)}",
                )
                choices = []
        elif choices is not None:
            self.problem(path + ("choices",), "only choice parameters have choices")
        doc = decl.get("doc", "")
        if not isinstance(doc, str):
            self.problem(path + ("doc",), f"expected text, got {short_repr(doc)}")
        if "value" not in decl:
            self.problem(path, "required key 'value' is missing")
        known_unit = unit if isinstance(unit, str) and unit in UNITS else None
        return Param(
            name,
            ptype,
            doc if isinstance(doc, str) else "",
            unit=known_unit,
            min=bounds.get("min"),
            max=bounds.get("max"),
            choices=tuple(choices) if ptype == "choice" else (),
        )

    def blackboard(self, decls: Any) -> dict[str, dict[str, Any]]:
        if decls is None:
            return {}
        if not isinstance(decls, dict):
            self.problem(("blackboard",), "expected a mapping of key -> {type, initial?, doc?}")
            return {}
        out = {}
        for key, decl in decls.items():
            path = ("blackboard", key)
            if not isinstance(key, str) or not key:
                self.problem(path, f"a blackboard key is a non-empty string, got {short_repr(key)}", key=True)
                continue
            btype = decl.get("type") if isinstance(decl, dict) else decl
            if not isinstance(decl, dict) or not isinstance(btype, str) or btype not in BLACKBOARD_TYPES:
                self.problem(
                    path,
                    f"expected {{type: ...}} with a type among {', '.join(BLACKBOARD_TYPES)}, got {short_repr(btype)}",
                )
                continue
            for k in decl:
                if k not in ("type", "initial", "doc"):
                    self.problem(path + (k,), "unknown key; expected type, initial, doc", key=True)
            if not isinstance(decl.get("doc", ""), str):
                self.problem(path + ("doc",), f"expected text, got {short_repr(decl['doc'])}")
            if "initial" in decl:
                self.initial_value(btype, decl["initial"], path + ("initial",))
            out[key] = dict(decl)
        return out

    def initial_value(self, btype: str, value: Any, path: KeyPath) -> None:
        kinds = _INITIAL_TYPES.get(btype)
        if kinds is None:
            if value is not None:
                self.problem(
                    path, f"a {btype} key starts empty (initial: null) until a skill writes it, got {short_repr(value)}"
                )
        elif (
            (isinstance(value, bool) and bool not in kinds)
            or not isinstance(value, kinds)
            or (isinstance(value, float) and not math.isfinite(value))
        ):
            self.problem(path, f"expected a {'finite number' if btype == 'number' else btype}, got {short_repr(value)}")

    # --- nodes -----------------------------------------------------------------------------------

    def node(self, raw: Any, path: KeyPath) -> Node | None:
        if not isinstance(raw, dict) or len(raw) != 1:
            self.problem(
                path,
                "a node is a mapping with exactly one key, its type "
                f"({', '.join((*COMPOSITES, *DECORATORS, *LEAVES))})",
            )
            return None
        ((kind, body),) = raw.items()
        here = path + (kind,)
        if kind in LEAVES:
            return self.leaf(kind, body, here)
        if kind not in _NODE_FIELDS:
            self.problem(
                path + (kind,),
                f"unknown node type {short_repr(kind)}; expected one of "
                f"{', '.join((*COMPOSITES, *DECORATORS, *LEAVES))}",
                key=True,
            )
            return None
        if not isinstance(body, dict):
            self.problem(here, f"expected the {kind}'s fields ({', '.join(_NODE_FIELDS[kind])})")
            return None
        for k in body:
            if k not in _NODE_FIELDS[kind]:
                self.problem(
                    here + (k,), f"unknown field for {kind}; expected {', '.join(_NODE_FIELDS[kind])}", key=True
                )
        node = Node(kind, self.node_name(body.get("name"), kind, here), here)
        if "budget" in body:
            node.budget_s = self.convert(_TIME, body["budget"], here + ("budget",))
        if kind in COMPOSITES:
            children = body.get("children")
            if not isinstance(children, list) or not children:
                self.problem(here + ("children",), f"a {kind} needs a non-empty list of children")
            else:
                built = [self.node(c, here + ("children", i)) for i, c in enumerate(children)]
                node.children = [c for c in built if c is not None]
            if kind == "parallel":
                policy = body.get("policy", "all")
                if policy not in ("all", "one"):
                    self.problem(
                        here + ("policy",), f"expected all (success when all succeed) or one, got {short_repr(policy)}"
                    )
                node.options["policy"] = policy
            else:
                memory = body.get("memory", kind == "sequence")
                if not isinstance(memory, bool):
                    self.problem(here + ("memory",), f"expected true or false, got {short_repr(memory)}")
                node.options["memory"] = memory
            return node
        if kind == "guard":
            cond = body.get("condition")
            c = self.node(cond, here + ("condition",)) if cond is not None else None
            if cond is None:
                self.problem(here, "a guard needs a condition node")
            elif c is not None and c.kind != "condition":
                self.problem(here + ("condition",), f"a guard's condition must be a condition leaf, got {c.kind}")
            elif c is not None:
                node.children.append(c)
        child = body.get("child")
        if child is None:
            self.problem(here, f"a {kind} needs a child node")
        elif (c := self.node(child, here + ("child",))) is not None:
            node.children.append(c)
        if kind == "retry":
            node.options["attempts"] = self.convert(
                Param("attempts", "int", "", min=1, max=100),
                body.get("attempts", None) if "attempts" in body else 3,
                here + ("attempts",),
            )
        elif kind == "repeat":
            node.options["count"] = self.convert(
                Param("count", "int", "", min=1, max=10000), body.get("count", 1), here + ("count",)
            )
        elif kind == "timeout":
            if "duration" not in body:
                self.problem(here, "a timeout needs a duration (e.g. '30 s')")
            else:
                node.options["duration"] = self.convert(_TIME, body["duration"], here + ("duration",))
        return node

    def node_name(self, name: Any, kind: str, path: KeyPath) -> str:
        if name is None:  # named by where it is: its line, and its column when the line holds two
            mark = self.doc.mark_of(path)
            name = f"{kind}@{mark.line}"
            if name in self.names:
                name = f"{kind}@{mark.line}:{mark.column}"
            self.names[name] = path
            return name
        if not isinstance(name, str) or not name:
            self.problem(path + ("name",), f"expected a non-empty string, got {short_repr(name)}")
            return kind
        if name in self.names:
            first = self.doc.where(self.names[name])
            self.problem(path + ("name",), f"node name {short_repr(name)} is used twice (first at {first})")
        self.names[name] = path
        return name

    def leaf(self, kind: str, body: Any, path: KeyPath) -> Node | None:
        if isinstance(body, str):
            type_name, body = body, {}
        elif isinstance(body, dict):
            candidates = [k for k in body if k not in _LEAF_FIELDS]
            if len(candidates) != 1:
                self.problem(path, f"expected `{kind}: NAME` or `{kind}: {{NAME: ..., params: ...}}`")
                return None
            type_name = candidates[0]
            if body[type_name] is not None:
                self.problem(path + (type_name,), "write the leaf's settings under params, not here")
            body = {k: v for k, v in body.items() if k != type_name}
        else:
            self.problem(path, f"expected the {kind}'s name, or {{name of the {kind}: ...}}")
            return None
        spec = self.registry.get(type_name)
        if spec is None or spec.kind != kind:
            known = ", ".join(self.registry.names(kind)) or "none"
            self.problem(path, f"unknown {kind} {short_repr(type_name)}; registered {kind}s: {known}")
            return None
        for k in body:
            if k not in _LEAF_FIELDS:
                self.problem(path + (k,), f"unknown field; expected {', '.join(_LEAF_FIELDS)}", key=True)
        params = body.get("params") or {}
        node = Node(kind, self.node_name(body.get("name"), type_name, path), path, leaf=type_name)
        if not isinstance(params, dict):
            self.problem(path + ("params",), "expected a mapping of parameter -> value")
            return node
        given, reported = {}, set()
        for key, value in params.items():
            p = spec.param(key)
            if p is not None and isinstance(value, str) and value.startswith("$"):
                given[key] = self.convert(p, value, path + ("params", key))
                if given[key] is None:  # the reference is already reported: not "missing" as well
                    reported.add(key)
            else:
                given[key] = value
        checked = dataclasses.replace(spec, params=tuple(p for p in spec.params if p.name not in reported))
        values, problems = resolve_params(checked, {k: v for k, v in given.items() if v is not None})
        for key, message in problems:
            if key is not None:
                message = shorten_values(message, given.get(key))
            self.problem(
                path + ("params", key) if key is not None else path,
                message,
                key=key is not None and checked.param(key) is None,
            )
        node.params = values
        if "budget" in body:
            node.budget_s = self.convert(_TIME, body["budget"], path + ("budget",))
        return node

    # --- blackboard ------------------------------------------------------------------------------

    def check_blackboard(self, root: Node, declared: dict[str, dict[str, Any]]) -> None:
        written = {k for k, d in declared.items() if "initial" in d}

        def visit(node: Node) -> None:
            if node.leaf is not None:
                spec = self.registry.get(node.leaf)
                for key, ktype in spec.reads:
                    self.key_use(node, key, ktype, declared)
                    if key not in written:
                        self.problem(
                            node.path,
                            f"{node.name} reads blackboard key {key!r} before anything writes it "
                            f"(give it an initial value, or write it earlier)",
                        )
                for key, ktype in spec.writes:
                    self.key_use(node, key, ktype, declared)
                    written.add(key)
            for child in node.children:
                visit(child)

        visit(root)

    def key_use(self, node: Node, key: str, ktype: str, declared: dict[str, dict[str, Any]]) -> None:
        if key not in declared:
            self.problem(
                node.path,
                f"{node.name} uses blackboard key {key!r} ({ktype}), which the mission does "
                f"not declare under blackboard",
            )
        elif declared[key]["type"] != ktype:
            self.problem(("blackboard", key), f"{node.name} uses {key!r} as {ktype}, declared {declared[key]['type']}")


def load_mission_doc(doc: LoadedYaml, registry: Registry, check_world: WorldCheck | None = None) -> Mission:
    """Check a parsed mission (and its world, when `check_world` is given); a ConfigError lists every problem."""
    checker = _Checker(doc, registry, check_world)
    mission = checker.mission()
    if checker.problems:
        raise ConfigError(doc.source, checker.problems)
    return mission


def load_mission(path: str | Path, registry: Registry, check_world: WorldCheck | None = None) -> Mission:
    """Read and check a mission file; a ConfigError lists every problem with its position."""
    return load_mission_doc(read_yaml(path), registry, check_world)


def mission_from_text(
    text: str, registry: Registry, source: str = "<mission>", check_world: WorldCheck | None = None
) -> Mission:
    return load_mission_doc(parse_yaml(text, source), registry, check_world)
