"""`hubo-drc mocap FILE.bvh [--out DIR]`: play a motion-capture clip on the simulated robot.

It runs `missions/mocap.yaml` (the play_mocap skill, lock-step, as `hubo-drc run` does) with FILE
as the clip, writing OUT/result.json (the skill's figures: RMS error per joint, frames shaped or
refused and why) and OUT/recording.rrd, and OUT/human.rrd: the person's skeleton from the clip,
1 m to the robot's left, on the recording's timeline (`rerun OUT/recording.rrd OUT/human.rrd`
opens both). It parses arguments and reports; the work is in the skill and mission_run.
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
        description="Play FILE.bvh and write OUT/result.json, OUT/recording.rrd and OUT/human.rrd.",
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


def write_skeleton(clip_path: Path, rrd: Path, start_s: float = 0.0) -> None:
    """The clip's skeleton as line segments (parent to child) every frame, beside the robot."""
    import numpy as np
    import rerun as rr

    from executive.recording import APP_ID
    from motion.mocap_retarget import load_bvh
    from sim_worlds.rerun_bodies import TIMELINE

    clip = load_bvh(clip_path)
    stream = rr.RecordingStream(APP_ID)
    stream.save(str(rrd))
    offset = np.asarray(HUMAN_BESIDE_M)
    for f in range(clip.frames):
        stream.set_time(TIMELINE, duration=start_s + f * clip.frame_s)
        pts = clip.positions[f] + offset
        strips = [[pts[p], pts[k]] for k, p in enumerate(clip.parents) if p >= 0]
        stream.log("human/skeleton", rr.LineStrips3D(strips, colors=[(230, 160, 60)]))
        stream.log("human/joints", rr.Points3D(pts, radii=0.02, colors=[(230, 160, 60)]))
    stream.flush()


def mocap_command(args: argparse.Namespace) -> int:
    from executive.mission_run import RunOptions, run_mission
    from executive.run_args import load_checked, resolve_world
    from executive.sim_session import terminal_progress
    from motion.mocap_retarget import MocapError
    from lowlevel.errors import UserError

    out = args.out or default_out_dir()
    out.mkdir(parents=True, exist_ok=True)
    mission, registry = load_checked(_mission_for(args.clip, out))
    world, source = resolve_world(mission, None, None)
    try:
        write_skeleton(args.clip, out / "human.rrd")
    except MocapError as err:
        raise UserError(str(err)) from None
    result = run_mission(
        mission,
        registry,
        world,
        source,
        RunOptions(out, None, False),
        terminal_progress(mission.budget_s, mission.name),
    )
    print(f"{result.outcome}: {result.reason}")
    print(
        f"recording: {result.recording} and {out / 'human.rrd'}  (open with: rerun {result.recording} {out / 'human.rrd'})"
    )
    print(f"result:    {out / 'result.json'}")
    return 0 if result.outcome == "success" else 1
