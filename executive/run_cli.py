"""`hubo-drc run MISSION`: run a mission in the lock-step simulation, headless, leaving a recording and a result.

The mission (default `missions/valve_wheel.yaml`) is checked before anything is built; its world
is the mission's unless `--world` or `--seed` says otherwise. Exit code 0 when the mission
succeeds, 1 when it fails or is stopped (budget, Ctrl-C, a fall), 2 on bad input. `--realtime`
runs the same mission as separate processes on the wall clock (see `hubo-drc launch`). It parses
arguments and reports; the work is in mission_run.
"""

from __future__ import annotations

import argparse

from executive.launch_cli import launch
from executive.run_args import add_mission_arguments, default_out_dir, load_checked, resolve_world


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
    p.set_defaults(handler=run_command)


def run_command(args: argparse.Namespace) -> int:
    if args.realtime:
        return launch(args)
    from executive.mission_run import RunOptions, run_mission
    from executive.sim_session import terminal_progress

    mission, registry = load_checked(args.mission)
    world, source = resolve_world(mission, args.world, args.seed)
    out = args.out or default_out_dir()
    result = run_mission(
        mission,
        registry,
        world,
        source,
        RunOptions(out, args.rrd, args.spawn),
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
