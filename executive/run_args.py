"""The arguments `hubo-drc run`, `launch` and `executive` share, and the mission and world they name.

Defined once, so the three commands take the same words with the same checks: the mission file,
`--world`, `--seed`, `--out` (and for run and launch `--rrd`, `--spawn`). `load_checked` and
`resolve_world` turn them into a checked mission and its world, and `check_disturbances` that the
world's pushes name nodes the mission has. It reads and checks; it builds no robot and runs nothing.
"""

from __future__ import annotations

import argparse
import datetime as dt
from pathlib import Path

from executive.mission import Mission, Node, load_mission
from executive.mission_world import mission_world, world_file
from executive.registry import Registry
from lowlevel.cli_args import SEED_MAX, existing_file, integer, output_directory, output_file
from lowlevel.errors import UserError
from sim_worlds.random_world import random_world
from sim_worlds.world_file import World, load_world

DEFAULT_MISSION = Path("missions/valve_wheel.yaml")


def add_mission_arguments(
    p: argparse.ArgumentParser,
    *,
    default_mission: bool = True,
    recording: bool = True,
    out_help: str = "output directory (default: runs/<timestamp>)",
) -> None:
    """The mission (optional, with DEFAULT_MISSION, when `default_mission`), its world, seed and output."""
    if default_mission:
        p.add_argument(
            "mission",
            type=existing_file,
            nargs="?",
            default=DEFAULT_MISSION,
            help=f"mission file (default: {DEFAULT_MISSION})",
        )
    else:
        p.add_argument("mission", type=existing_file, help="mission file")
    p.add_argument("--world", type=existing_file, help="world file instead of the mission's")
    p.add_argument(
        "--seed",
        type=integer(0, SEED_MAX),
        help="without --world: a random world with this seed; with --world or the mission's world: overrides its seed",
    )
    p.add_argument("--out", type=output_directory, help=out_help)
    if recording:
        p.add_argument("--rrd", type=output_file, help="recording file (default: OUT/recording.rrd)")
        p.add_argument("--spawn", action="store_true", help="also stream to a live rerun viewer")


def resolve_world(mission: Mission, world_path: Path | None, seed: int | None) -> tuple[World, str]:
    """The world a run uses (command line over mission), and where it came from."""
    if seed is not None and not 0 <= seed <= SEED_MAX:
        raise UserError(f"--seed must be in [0, {SEED_MAX}], got {seed}")
    if world_path is None and seed is not None:
        return random_world(seed), f"random_world({seed})"
    if world_path is not None:
        world, source = load_world(world_path), str(world_path)
    elif mission.world is not None:
        world = mission_world(mission.world)
        source = (
            f"{mission.source} (inline world)" if mission.world.inline is not None else str(world_file(mission.world))
        )
    else:
        raise UserError(f"{mission.source}: the mission names no world; give one with --world FILE or --seed N")
    if seed is not None:
        world = world.model_copy(update={"seed": seed})
    return world, source


def default_out_dir(root: Path = Path("runs")) -> Path:
    stamp = dt.datetime.now().strftime("%Y-%m-%dT%H-%M-%S")
    out = root / stamp
    n = 1
    while out.exists():
        n += 1
        out = root / f"{stamp}-{n}"
    return out


def load_checked(path: Path) -> tuple[Mission, Registry]:
    """The mission and the registry it was checked against (ConfigError, exit 2, when it is bad)."""
    from executive.validate_cli import default_registry

    if not path.exists():
        raise UserError(f"{path}: no such mission file")
    registry = default_registry()
    return load_mission(path, registry), registry


def mission_node_names(node: Node) -> list[str]:
    return [node.name, *(n for c in node.children for n in mission_node_names(c))]


def check_disturbances(world: World, mission: Mission, source: str) -> None:
    """Every `at_node` of the world's disturbances names a node of the mission (UserError if not)."""
    names = mission_node_names(mission.root)
    for i, d in enumerate(world.disturbances):
        if d.at_node is not None and d.at_node not in names:
            raise UserError(
                f"{source}: disturbances.{i}.at_node: the mission {mission.name!r} has no node {d.at_node!r}; "
                f"its nodes are {', '.join(names)}"
            )
