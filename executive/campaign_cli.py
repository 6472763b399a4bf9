"""`hubo-drc campaign`: a mission on many worlds, each judged, with the success rate and a report;
`hubo-drc campaign compare OUT_A OUT_B`: which worlds changed verdict between two campaigns.

It parses and checks the arguments (every world, faults file and mission is checked before any
world runs), picks the pool (this machine, or Ray with `--ray`), shows progress and prints the
outcome. Exit code 0 when every world was judged (whatever the verdicts), 1 when interrupted,
2 on bad input. The work is in executive.campaign.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import shlex
import signal
from pathlib import Path
from typing import TYPE_CHECKING

from lowlevel.errors import UserError

if TYPE_CHECKING:
    from executive.campaign import CampaignRequest

LOCAL_RAY = "local"
USAGE = (
    "hubo-drc campaign [MISSION] (--seeds A-B | --worlds DIR) [--jobs N] [--ray [ADDRESS]] [--out DIR]\n"
    "                         [--faults FILE] [--keep-recordings]\n"
    "       hubo-drc campaign compare OUT_A OUT_B"
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "campaign",
        usage=USAGE,
        help="run a mission on many worlds and report how often it works",
        description="Run MISSION (default: the shipped mission for each world's valve type) on every world, "
        "each in its own process, judge each run, and write OUT/campaign.json, OUT/report.md and "
        "plots. Run again with the same --out to resume. `campaign compare OUT_A OUT_B` prints "
        "which worlds changed verdict.",
    )
    p.add_argument("mission", nargs="*", metavar="MISSION", help="mission file (or: compare OUT_A OUT_B)")
    which = p.add_mutually_exclusive_group()
    which.add_argument(
        "--seeds",
        metavar="A-B",
        help="random_world seeds A to B, inclusive (1000-1199 are held out: for reporting only)",
    )
    which.add_argument("--worlds", type=Path, metavar="DIR", help="every world file (*.yaml) in DIR")
    p.add_argument(
        "--jobs",
        type=int,
        metavar="N",
        help="worlds at a time (default: this machine's cores; with --ray: the cluster's CPUs)",
    )
    p.add_argument(
        "--ray",
        nargs="?",
        const=LOCAL_RAY,
        metavar="ADDRESS",
        help="run each world as a Ray task: `auto` joins a running cluster, ADDRESS a given one, "
        "alone it starts a local one (needs pip install 'hubo-drc[cluster]')",
    )
    p.add_argument("--out", type=Path, metavar="DIR", help="campaign directory (default: runs/campaigns/<timestamp>)")
    p.add_argument(
        "--faults",
        type=Path,
        metavar="FILE",
        help="a world file whose fault and disturbance keys (sensors, bus) apply to every world",
    )
    p.add_argument("--keep-recordings", action="store_true", help="keep every world's recording, not only failed ones")
    p.set_defaults(handler=campaign_command)


def campaign_command(args: argparse.Namespace) -> int:
    if args.mission[:1] == ["compare"]:
        return compare_command(args.mission[1:])
    from executive.campaign import run_campaign
    from executive.campaign_progress import make_progress
    from executive.campaign_report import rate_text

    # Ctrl-C keeps the finished worlds however the campaign was started: one run in the background
    # of a shell without job control (nohup ... &, some CI runners) inherits SIGINT ignored, and
    # would run on through the SIGINT it is sent.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    request = _request(args)
    out = request.out
    jobs = args.jobs

    def make_pool():
        if args.ray is not None:
            from executive.campaign_ray import RayPool

            print(
                "campaign: starting Ray" if args.ray == LOCAL_RAY else f"campaign: joining Ray at {args.ray}",
                flush=True,
            )
            return RayPool(None if args.ray == LOCAL_RAY else args.ray, jobs, request.keep_recordings)
        from executive.campaign_pool import LocalPool

        return LocalPool(jobs or os.cpu_count() or 1)

    summary = run_campaign(request, make_pool, make_progress())
    t = summary.campaign.totals
    print(rate_text(t.ok, t.worlds))
    print(f"campaign: {out / 'campaign.json'}\nreport:   {summary.report}")
    if summary.interrupted or not t.complete:
        print(f"interrupted: every finished world is kept; resume with: {_resume_command(args, out)}")
        return 1
    return 0


def compare_command(outs: list[str]) -> int:
    from executive.campaign_report import compare_text
    from executive.campaign_store import load_campaign

    if len(outs) != 2:
        raise UserError(f"campaign compare takes two campaign directories (OUT_A OUT_B), got {len(outs)}")
    a, b = (load_campaign(Path(o)) for o in outs)
    print(compare_text(a, b, outs[0], outs[1]))
    return 0


def _request(args: argparse.Namespace) -> CampaignRequest:
    from executive.campaign import CampaignRequest
    from executive.campaign_worlds import dir_worlds, load_faults, parse_seeds, seed_worlds
    from executive.run_cli import load_checked

    if len(args.mission) > 1:
        raise UserError(f"campaign takes at most one MISSION, got {len(args.mission)}: {' '.join(args.mission)}")
    if args.seeds is None and args.worlds is None:
        raise UserError("campaign needs its worlds: --seeds A-B (random worlds) or --worlds DIR (world files)")
    if args.jobs is not None and args.jobs < 1:
        raise UserError(f"--jobs must be at least 1, got {args.jobs}")
    mission = Path(args.mission[0]) if args.mission else None
    if mission is not None:
        load_checked(mission)
    faults = load_faults(args.faults) if args.faults is not None else None
    worlds = (
        seed_worlds(parse_seeds(args.seeds), mission, faults)
        if args.seeds is not None
        else dir_worlds(args.worlds, mission, faults)
    )
    for path in sorted({w.mission for w in worlds} - ({mission.resolve()} if mission else set())):
        load_checked(path)
    out = args.out or Path("runs/campaigns") / dt.datetime.now().strftime("%Y-%m-%dT%H-%M-%S")
    return CampaignRequest(worlds, out, mission, faults, args.keep_recordings)


def _resume_command(args: argparse.Namespace, out: Path) -> str:
    words = ["hubo-drc", "campaign", *args.mission]
    words += ["--seeds", args.seeds] if args.seeds is not None else ["--worlds", str(args.worlds)]
    if args.jobs is not None:
        words += ["--jobs", str(args.jobs)]
    if args.ray is not None:
        words += ["--ray"] + ([] if args.ray == LOCAL_RAY else [args.ray])
    if args.faults is not None:
        words += ["--faults", str(args.faults)]
    if args.keep_recordings:
        words.append("--keep-recordings")
    return shlex.join(words + ["--out", str(out)])
