"""`hubo-drc run MISSION`: run a mission in the lock-step simulation, headless, leaving a recording and a result.

The mission (default `missions/valve_wheel.yaml`) is checked before anything is built; its world
is the mission's unless `--world` or `--seed` says otherwise. Exit code 0 when the mission
succeeds, 1 when it fails or is stopped (budget, Ctrl-C, a fall), 2 on bad input. `--realtime`
runs the same mission as separate processes on the wall clock (see `hubo-drc launch`).
`--resume DIR` carries on a lock-step run whose process was killed or interrupted, from
DIR/checkpoint.json: the same mission file and world, the simulation where the checkpoint left it;
its result and recording (recording-N.rrd, N the start) go to DIR again. It parses arguments and
reports; the work is in mission_run.
"""

from __future__ import annotations

import argparse

from pathlib import Path

from executive.launch_cli import launch
from executive.run_args import (
    DEFAULT_MISSION,
    add_mission_arguments,
    check_disturbances,
    default_out_dir,
    load_checked,
    resolve_world,
)
from lowlevel.cli_args import existing_directory
from lowlevel.errors import UserError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "run",
        help="run a mission in simulation (headless, lock-step by default)",
        description="Run a mission and write OUT/recording.rrd and OUT/result.json.",
    )
    add_mission_arguments(p)
    p.add_argument(
        "--realtime",
        action="store_true",
        help="run sim, daemon, supervisor and executive as processes on the wall clock",
    )
    p.add_argument(
        "--resume",
        type=existing_directory,
        metavar="DIR",
        help="carry on the lock-step run in DIR from its checkpoint (its mission and world)",
    )
    p.set_defaults(handler=run_command)


def _resumed(args: argparse.Namespace):
    """The mission, registry, world, source and resume plan of `--resume DIR` (UserError when the
    checkpoint is missing, corrupt or does not fit)."""
    from executive.checkpoint import load_checkpoint
    from executive.checkpoint_resume import resume_plan
    from sim_worlds.world_file import World

    if args.realtime:
        raise UserError("--resume carries on a lock-step run; `hubo-drc launch` resumes a restarted executive itself")
    if args.world is not None or args.seed is not None:
        raise UserError("--resume runs the checkpoint's world: leave out --world and --seed")
    checkpoint = load_checkpoint(args.resume)
    source = str(args.resume / "checkpoint.json")
    mission_file = Path(checkpoint.mission_file)
    if Path(args.mission) != DEFAULT_MISSION and Path(args.mission).resolve() != mission_file.resolve():
        raise UserError(f"{source}: a checkpoint of {mission_file}, not of {args.mission}")
    if not mission_file.is_file():
        raise UserError(f"{source}: its mission file {mission_file} is gone")
    if checkpoint.simulation is None:
        raise UserError(f"{source}: a checkpoint of a real-time run (no simulation snapshot): it resumes under launch")
    mission, registry = load_checked(mission_file)
    plan = resume_plan(mission, mission_file, checkpoint, source)
    world = World.model_validate(checkpoint.world)
    return mission, registry, world, checkpoint.world_source, plan


def run_command(args: argparse.Namespace) -> int:
    if args.realtime:
        return launch(args)
    from executive.mission_run import RunOptions, run_mission
    from executive.sim_session import terminal_progress

    plan, rrd = None, args.rrd
    if args.resume is not None:
        mission, registry, world, source, plan = _resumed(args)
        if args.out is not None and args.out.resolve() != args.resume.resolve():
            raise UserError("--resume writes into the run's own directory: leave out --out")
        out = args.resume
        rrd = rrd or out / f"recording-{plan.checkpoint.starts + 1}.rrd"
    else:
        mission, registry = load_checked(args.mission)
        world, source = resolve_world(mission, args.world, args.seed)
        out = args.out or default_out_dir()
    check_disturbances(world, mission, source)
    result = run_mission(
        mission,
        registry,
        world,
        source,
        RunOptions(out, rrd, args.spawn, resume=plan),
        terminal_progress(mission.budget_s, mission.name),
    )
    print(
        f"{result.outcome}: {result.reason} ({result.sim_time_s:.1f} s simulated in "
        f"{result.wall_time_s:.1f} s, {result.realtime_factor:.1f}x real time)"
    )
    valve = result.extra.get("valve", {})
    if valve.get("requested_deg") is not None:
        print(f"valve:     turned {valve['turned_deg']:.1f} deg of {valve['requested_deg']:.0f} requested")
    print(f"recording: {result.recording}  (open with: rerun {result.recording})")
    print(f"result:    {out / 'result.json'}")
    return 0 if result.outcome == "success" else 1
