"""`hubo-drc validate MISSION`, `hubo-drc nodes`, `hubo-drc schema`: the mission author's commands.

`validate` checks a mission file without running it, its world included (the file it names, or
the inline one): exit 0 and a summary of the tree when both are good, 2 with one line per
problem (file:line:col) when not. `nodes` lists every leaf a mission may use with its parameters
(type, unit, range, default). `schema` writes the JSON Schema for editor completion. They read
and print; nothing moves.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from executive import builtin_leaves, skill_leaves
from executive.mission import Node, load_mission
from executive.mission_schema import SCHEMA_PATH, schema_text
from executive.mission_world import world_file, world_problems
from executive.registry import Registry
from lowlevel.cli_args import existing_file
from lowlevel.errors import UserError


def default_registry() -> Registry:
    """The built-in leaves plus every plugin registered through the `hubo_drc.nodes` entry point."""
    registry = Registry()
    builtin_leaves.register(registry)
    skill_leaves.register(registry)
    registry.load_plugins()
    return registry


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "validate",
        help="check a mission file without running it",
        description="Check a mission file: schema, node types, parameters, units, ranges, blackboard.",
    )
    p.add_argument("mission", type=existing_file, help="mission file (YAML)")
    p.set_defaults(handler=validate_command)
    n = sub.add_parser(
        "nodes",
        help="list the leaves a mission may use, with their parameters",
        description="List the registry's skills, conditions and actions with their parameters.",
    )
    n.set_defaults(handler=nodes_command)
    s = sub.add_parser(
        "schema",
        help="write the JSON Schema of mission files (editor completion)",
        description="Write the JSON Schema of mission files, generated from the registry.",
    )
    s.add_argument(
        "--out", type=Path, default=Path(SCHEMA_PATH), help=f"output file (default {SCHEMA_PATH}; - for stdout)"
    )
    s.set_defaults(handler=schema_command)


def _outline(node: Node, depth: int = 0) -> list[str]:
    label = node.leaf or node.kind
    extra = ", ".join(
        f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in {**node.options, **node.params}.items()
    )
    lines = [f"{'  ' * depth}{label} '{node.name}'" + (f" ({extra})" if extra else "")]
    for child in node.children:
        lines.extend(_outline(child, depth + 1))
    return lines


def validate_command(args: argparse.Namespace) -> int:
    mission = load_mission(args.mission, default_registry(), check_world=world_problems)
    print(f"{args.mission}: mission {mission.name!r} is valid: {mission.tick_hz:g} Hz, budget {mission.budget_s:g} s")
    if mission.world is None:
        print("  world: none named (run it with --world FILE or --seed N)")
    elif mission.world.inline is not None:
        print("  world: inline, valid")
    else:
        print(f"  world: {world_file(mission.world)}, valid")
    print("\n".join(_outline(mission.root, 1)))
    return 0


def nodes_command(args: argparse.Namespace) -> int:
    registry = default_registry()
    for kind in ("skill", "condition", "action"):
        print(f"{kind}s:")
        for name in registry.names(kind):
            spec = registry.get(name)
            print(f"  {name}: {spec.doc}")
            for key, ktype in spec.reads:
                print(f"      reads blackboard {key} ({ktype})")
            for key, ktype in spec.writes:
                print(f"      writes blackboard {key} ({ktype})")
            for p in spec.params:
                default = "required" if p.required else f"default {p.default}{' ' + p.unit if p.unit else ''}"
                print(f"      {p.name}: {p.describe()}, {default}: {p.doc}")
    return 0


def schema_command(args: argparse.Namespace) -> int:
    text = schema_text(default_registry())
    if str(args.out) == "-":
        print(text, end="")
        return 0
    try:
        args.out.write_text(text)
    except OSError as err:
        raise UserError(f"{args.out}: cannot write the schema: {err.strerror}") from None
    print(f"wrote {args.out}")
    return 0
