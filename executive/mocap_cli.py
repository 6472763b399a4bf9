"""`hubo-drc mocap FILE.bvh [--out DIR]`: play a motion-capture clip on the simulated robot.

It runs `missions/mocap.yaml` (the play_mocap skill, lock-step, as `hubo-drc run` does) with FILE
as the clip, writing OUT/result.json (the skill's figures: RMS error per joint, frames shaped or
refused and why) and OUT/recording.rrd, which also shows the person's skeleton from the clip 1 m
to the robot's left, played in step with the robot (`executive.human_view`). It parses arguments
and reports; the work is in the skill and mission_run.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from executive.run_args import default_out_dir, existing_file, output_directory

MISSION = Path(__file__).resolve().parents[1] / "missions" / "mocap.yaml"
HUMAN_BESIDE_M = (0.0, 1.0, 0.0)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "mocap",
        help="play a BVH motion-capture clip on the robot's arms (balanced, through the supervisor)",
        description="Play FILE.bvh and write OUT/result.json and OUT/recording.rrd (the robot and the person).",
    )
    p.add_argument("clip", type=existing_file, help="the BVH file")
    p.add_argument("--out", type=output_directory, help="output directory (default: runs/<timestamp>)")
    p.set_defaults(handler=mocap_command)


def _mission_for(clip: Path, out: Path) -> Path:
    import yaml

    doc = yaml.safe_load(MISSION.read_text())
    doc["parameters"]["clip"]["value"] = str(clip.resolve())
    doc["world"] = str((MISSION.parent / doc["world"]).resolve())
    path = out / "mission.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def mocap_command(args: argparse.Namespace) -> int:
    import math

    from executive.human_view import PERIOD_S, HumanSkeletonView
    from executive.mission_run import RunOptions, run_mission
    from executive.run_args import load_checked, resolve_world
    from executive.sim_session import terminal_progress
    from lowlevel.errors import UserError
    from motion.mocap_retarget import MocapError, load_bvh

    out = args.out or default_out_dir()
    out.mkdir(parents=True, exist_ok=True)
    mission, registry = load_checked(_mission_for(args.clip, out))
    world, source = resolve_world(mission, None, None)
    try:
        clip = load_bvh(args.clip)
    except MocapError as err:
        raise UserError(str(err)) from None
    start = world.robot.start
    yaw = math.radians(start.yaw_deg)
    bx, by, bz = HUMAN_BESIDE_M
    beside = (start.x + math.cos(yaw) * bx - math.sin(yaw) * by, start.y + math.sin(yaw) * bx + math.cos(yaw) * by, bz)

    def human_view(recording, ctx):
        return HumanSkeletonView(recording, clip, ctx.player, beside), PERIOD_S

    result = run_mission(
        mission,
        registry,
        world,
        source,
        RunOptions(out, None, False, views=(human_view,)),
        terminal_progress(mission.budget_s, mission.name),
    )
    print(f"{result.outcome}: {result.reason}")
    print(f"recording: {result.recording}  (the robot and the person beside it; open with: rerun {result.recording})")
    print(f"result:    {out / 'result.json'}")
    return 0 if result.outcome == "success" else 1
