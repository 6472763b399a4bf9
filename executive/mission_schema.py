"""The JSON Schema of mission files, generated from the format and the registry, for editor completion.

Editors that speak JSON Schema for YAML (VS Code's YAML extension, JetBrains IDEs) complete node
types, leaf names and their parameters from it and flag unknown keys while typing. The loader in
`executive.mission` stays the authority (units, ranges against converted values, blackboard
order); the schema is generated from the same registry so the two cannot drift apart (a test
compares the shipped `missions/mission.schema.json` with a fresh one). It describes; it checks nothing.
"""

from __future__ import annotations

import json
from typing import Any

from executive.mission import BLACKBOARD_TYPES, SCHEMA_VERSION
from executive.registry import LeafSpec, Registry
from lowlevel.units import UNITS
from skills.params import Param

SCHEMA_PATH = "missions/mission.schema.json"
_QUANTITY = r"^\s*-?[0-9.eE+-]+\s*[A-Za-z/%]*\s*$"


def _quantity(unit: str | None, doc: str) -> dict[str, Any]:
    if unit is None:
        return {"type": "number", "description": doc}
    return {
        "description": f"{doc} ({unit}; or a string with a unit, e.g. '1.5 {unit}')".strip(),
        "anyOf": [{"type": "number"}, {"type": "string", "pattern": _QUANTITY}],
    }


def _param(p: Param) -> dict[str, Any]:
    ref = {"type": "string", "pattern": r"^\$[A-Za-z_][A-Za-z0-9_]*$", "description": "a mission parameter"}
    if p.type == "bool":
        base = {"type": "boolean", "description": p.doc}
    elif p.type == "str":
        base = {"type": "string", "description": p.doc}
    elif p.type == "choice":
        base = {"enum": list(p.choices), "description": p.doc}
    elif p.type == "int":
        base = {"type": "integer", "description": p.doc}
    else:
        base = _quantity(p.unit, f"{p.doc} [{p.describe()}]")
    if not p.required:
        base["default"] = p.default
    return {"anyOf": [base, ref]} if "anyOf" not in base else {**base, "anyOf": [*base["anyOf"], ref]}


def _leaf(spec: LeafSpec) -> dict[str, Any]:
    params = {
        "type": "object",
        "additionalProperties": False,
        "properties": {p.name: _param(p) for p in spec.params},
        "required": [p.name for p in spec.params if p.required],
    }
    return {
        "type": "object",
        "description": spec.doc,
        "additionalProperties": False,
        "required": [spec.name],
        "properties": {
            spec.name: {"type": "null"},
            "name": {"type": "string"},
            "params": params,
            "budget": {"$ref": "#/$defs/duration"},
        },
    }


def _node_kinds(registry: Registry) -> dict[str, Any]:
    node = {"$ref": "#/$defs/node"}
    children = {"type": "array", "minItems": 1, "items": node}
    common = {"name": {"type": "string"}, "budget": {"$ref": "#/$defs/duration"}}

    def body(props: dict, required: list[str]) -> dict:
        return {
            "type": "object",
            "additionalProperties": False,
            "properties": {**common, **props},
            "required": required,
        }

    kinds = {
        "sequence": body({"memory": {"type": "boolean", "default": True}, "children": children}, ["children"]),
        "selector": body({"memory": {"type": "boolean", "default": False}, "children": children}, ["children"]),
        "parallel": body({"policy": {"enum": ["all", "one"], "default": "all"}, "children": children}, ["children"]),
        "retry": body(
            {"attempts": {"type": "integer", "minimum": 1, "maximum": 100, "default": 3}, "child": node}, ["child"]
        ),
        "timeout": body({"duration": {"$ref": "#/$defs/duration"}, "child": node}, ["duration", "child"]),
        "inverter": body({"child": node}, ["child"]),
        "repeat": body(
            {"count": {"type": "integer", "minimum": 1, "maximum": 10000, "default": 1}, "child": node}, ["child"]
        ),
        "guard": body({"condition": {"$ref": "#/$defs/condition_node"}, "child": node}, ["condition", "child"]),
    }
    out = {
        k: {"type": "object", "additionalProperties": False, "required": [k], "properties": {k: v}}
        for k, v in kinds.items()
    }
    for kind in ("skill", "condition", "action"):
        leaves = [_leaf(registry.get(n)) for n in registry.names(kind)]
        names = {"type": "string", "enum": registry.names(kind)}
        out[kind] = {
            "type": "object",
            "additionalProperties": False,
            "required": [kind],
            "properties": {kind: {"anyOf": [names, *leaves]}},
        }
    return out


def mission_schema(registry: Registry) -> dict[str, Any]:
    kinds = _node_kinds(registry)
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": "https://github.com/hubo-drc/hubo-drc/missions/mission.schema.json",
        "title": "hubo-drc mission",
        "description": "A behaviour-tree mission for the DRC valve task (checked by `hubo-drc validate`).",
        "type": "object",
        "additionalProperties": False,
        "required": ["schema_version", "name", "tree"],
        "properties": {
            "schema_version": {"type": "integer", "const": SCHEMA_VERSION},
            "name": {"type": "string", "minLength": 1},
            "description": {"type": "string"},
            "world": {
                "description": "a world file path (relative to the mission file) or an inline world",
                "anyOf": [{"type": "string", "minLength": 1}, {"type": "object"}],
            },
            "tick_hz": _quantity("Hz", "the tree's tick rate [1, 100]"),
            "budget": {"$ref": "#/$defs/duration"},
            "parameters": {
                "type": "object",
                "additionalProperties": {"$ref": "#/$defs/mission_parameter"},
                "propertyNames": {"pattern": r"^[A-Za-z_][A-Za-z0-9_]*$"},
            },
            "blackboard": {
                "type": "object",
                "additionalProperties": {
                    "type": "object",
                    "additionalProperties": False,
                    "required": ["type"],
                    "properties": {"type": {"enum": list(BLACKBOARD_TYPES)}, "initial": {}, "doc": {"type": "string"}},
                },
            },
            "tree": {"$ref": "#/$defs/node"},
        },
        "$defs": {
            "duration": _quantity("s", "a time"),
            "mission_parameter": {
                "type": "object",
                "additionalProperties": False,
                "required": ["type", "value"],
                "properties": {
                    "type": {"enum": ["float", "int", "bool", "str", "choice"]},
                    "value": {},
                    "unit": {"enum": sorted(UNITS)},
                    "min": {"type": "number"},
                    "max": {"type": "number"},
                    "choices": {"type": "array", "items": {"type": "string"}},
                    "doc": {"type": "string"},
                },
            },
            "node": {"oneOf": [{"$ref": f"#/$defs/{k}"} for k in kinds]},
            "condition_node": {"$ref": "#/$defs/condition"},
            **kinds,
        },
    }


def schema_text(registry: Registry) -> str:
    return json.dumps(mission_schema(registry), indent=2) + "\n"
