"""`hubo-drc run MISSION`: run a mission in the lock-step simulation, headless, leaving a recording and a result.

The mission (default `missions/valve_wheel.yaml`) is checked before anything is built; its world
is the mission's unless `--world` or `--seed` says otherwise. Exit code 0 when the mission
succeeds, 1 when it fails or is stopped (budget, Ctrl-C, a fall), 2 on bad input. `--realtime`
runs the same mission as separate processes on the wall clock (see `hubo-drc launch`). It parses
arguments and reports; the work is in mission_run.
"""
from __future__ import annotations

import argparse
import datetime as dt
from pathlib import Path

from executive.mission import Mission, load_mission
from executive.mission_world import mission_world, world_file
from lowlevel.errors import UserError
from sim_worlds.random_world import random_world
from sim_worlds.world_file import World, load_world

DEFAULT_MISSION = Path("missions/valve_wheel.yaml")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("run", help="run a mission in simulation (headless, lock-step by default)",
                       description="Run a mission and write OUT/recording.rrd and OUT/result.json.")
    add_mission_arguments(p)
    p.add_argument("--realtime", action="store_true",
                   help="run sim, daemon, supervisor and executive as processes on the wall clock")
    p.set_defaults(handler=run_command)


def add_mission_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("mission", type=Path, nargs="?", default=DEFAULT_MISSION,
                   help=f"mission file (default: {DEFAULT_MISSION})")
    p.add_argument("--world", type=Path, help="world file instead of the mission's")
    p.add_argument("--seed", type=int, help="without --world: a random world with this seed; "
                                            "with --world or the mission's world: overrides its seed")
    p.add_argument("--out", type=Path, help="output directory (default: runs/<timestamp>)")
    p.add_argument("--rrd", type=Path, help="recording file (default: OUT/recording.rrd)")
    p.add_argument("--spawn", action="store_true", help="also stream to a live rerun viewer")


def _check_seed(seed: int | None) -> None:
    if seed is not None and seed < 0:
        raise UserError(f"--seed must be >= 0, got {seed}")


def resolve_world(mission: Mission, world_path: Path | None, seed: int | None) -> tuple[World, str]:
    """The world a run uses (command line over mission), and where it came from."""
    _check_seed(seed)
    if world_path is None and seed is not None:
        return random_world(seed), f"random_world({seed})"
    if world_path is not None:
        world, source = load_world(world_path), str(world_path)
    elif mission.world is not None:
        world = mission_world(mission.world)
        source = f"{mission.source} (inline world)" if mission.world.inline is not None \
            else str(world_file(mission.world))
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


def load_checked(path: Path):
    """The mission and the registry it was checked against (ConfigError, exit 2, when it is bad)."""
    from executive.validate_cli import default_registry

    if not path.exists():
        raise UserError(f"{path}: no such mission file")
    registry = default_registry()
    return load_mission(path, registry), registry


def run_command(args: argparse.Namespace) -> int:
    from executive.mission_run import RunOptions, run_mission
    from executive.sim_session import terminal_progress

    if args.realtime:
        from executive.launch_cli import launch
        return launch(args)
    mission, registry = load_checked(args.mission)
    world, source = resolve_world(mission, args.world, args.seed)
    out = args.out or default_out_dir()
    result = run_mission(mission, registry, world, source, RunOptions(out, args.rrd, args.spawn),
                         terminal_progress(mission.budget_s, mission.name))
    print(f"{result.outcome}: {result.reason} ({result.sim_time_s:.1f} s simulated in "
          f"{result.wall_time_s:.1f} s, {result.realtime_factor:.1f}x real time)")
    valve = result.extra.get("valve", {})
    if valve.get("requested_deg") is not None:
        print(f"valve:     turned {valve['turned_deg']:.1f} deg of {valve['requested_deg']:.0f} requested")
    print(f"recording: {result.recording}  (open with: rerun {result.recording})")
    print(f"result:    {out / 'result.json'}")
    return 0 if result.outcome == "success" else 1


