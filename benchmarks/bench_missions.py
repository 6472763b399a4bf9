"""The valve task end to end: `hubo-drc campaign` on the 10 fixed random worlds, seeds 0-9.

Each world (wheels and levers, varied distance, height, yaw, resistance, colour, lighting and
distractors) gets the shipped mission for its valve type, runs in lock-step in its own process,
and is judged by executive.judge, the one judge the tests use too. OUT (default
runs/bench_missions) gets campaign.json, report.md (the success rate with its 95 % Wilson
interval, per world, per skill, failures by skill and cause) and the plots; a second run with
the same OUT skips the worlds already judged (delete OUT to measure again).
Run from the repository root: `python -m benchmarks.bench_missions [CAMPAIGN FLAGS]`, e.g.
`--jobs 2`, `--seeds 0-4`, `--ray auto`, `--out DIR`; any flag of `hubo-drc campaign` passes through.
Its section of RESULTS.md (`bench_missions`, or `bench_missions.held_out` for a campaign over the
held-out seeds 1000-1199, which are reported and never tuned on) gives the success rate with its
interval, the worlds by valve type and the failures by skill and cause, from OUT/campaign.json.
"""

from __future__ import annotations

import json
import sys
from collections import Counter
from pathlib import Path
from typing import Any

from benchmarks.results import Report, Table
from executive.cli import main as hubo_drc

SEEDS = "0-9"
OUT = "runs/bench_missions"


def campaign_argv(argv: list[str]) -> list[str]:
    """`hubo-drc campaign` with the benchmark's worlds and OUT unless the caller names their own."""

    def given(*flags: str) -> bool:
        return any(a == f or a.startswith(f + "=") for a in argv for f in flags)

    args = ["campaign", *argv]
    if not given("--seeds", "--worlds"):
        args += ["--seeds", SEEDS]
    if not given("--out"):
        args += ["--out", OUT]
    return args


def out_dir(args: list[str]) -> Path:
    """A campaign's OUT from its `hubo-drc campaign` argument list (the default OUT without one)."""
    for k, a in enumerate(args):
        if a == "--out":
            return Path(args[k + 1])
        if a.startswith("--out="):
            return Path(a.split("=", 1)[1])
    return Path(OUT)


def report(campaign: dict[str, Any], source: Path) -> Report:
    """The benchmark's section from a campaign.json: totals, by valve type, failures by cause."""
    totals, worlds = campaign["totals"], campaign["worlds"]
    held_out = bool(totals.get("held_out_seeds"))
    seeds = sorted(w["seed"] for w in worlds if w.get("seed") is not None)
    span = f"seeds {seeds[0]}-{seeds[-1]}" if seeds else "world files"
    rep = Report(
        "bench_missions.held_out" if held_out else "bench_missions",
        f"The shipped mission per valve type over random_world {span} ({len(worlds)} worlds"
        f"{', held out: reported, never tuned on' if held_out else ''}), judged by executive.judge; "
        f"the campaign's own files are in {source}.",
    )
    low, high = totals["wilson_95"]
    rep.add(
        Table(
            "Success rate",
            ["worlds", "OK", "rate", "95 % Wilson interval", "supervisor refusals", "wall time", "commit run"],
            [
                [
                    totals["worlds"],
                    totals["ok"],
                    f"{100 * totals['success_rate']:.1f} %",
                    f"{100 * low:.1f}-{100 * high:.1f} %",
                    totals["refusals"],
                    f"{totals['wall_time_s'] / 60:.0f} min on {totals['pool']}",
                    str(totals.get("commit", ""))[:7],
                ]
            ],
            "OK: success, no fall, no self-collision contact, no actuator at its force limit, a wheel "
            "within 5 deg of the request in its direction, a lever at 88 deg or more.",
        )
    )
    by_valve = Counter((w["valve"], bool(w["ok"])) for w in worlds)
    kinds = sorted({w["valve"] for w in worlds})
    rep.add(
        Table(
            "By valve type",
            ["valve", "worlds", "OK"],
            [[k, by_valve[(k, True)] + by_valve[(k, False)], by_valve[(k, True)]] for k in kinds],
            "Counts of worlds.",
        )
    )
    causes = Counter((w.get("skill") or "(whole run)", w.get("cause") or "-") for w in worlds if not w["ok"])
    rows = [
        [
            skill,
            cause,
            n,
            ", ".join(
                w["id"]
                for w in worlds
                if not w["ok"] and (w.get("skill") or "(whole run)", w.get("cause") or "-") == (skill, cause)
            ),
        ]
        for (skill, cause), n in causes.most_common()
    ]
    rep.add(
        Table(
            "Failures by skill and cause",
            ["skill", "cause", "worlds", "which"],
            rows or [["-", "-", 0, "-"]],
            "Each failed world once, by the skill and cause the judge found first.",
        )
    )
    return rep


def main(argv: list[str]) -> int:
    args = campaign_argv(argv)
    code = hubo_drc(args)
    path = out_dir(args) / "campaign.json"
    if code == 0 and path.exists():
        report(json.loads(path.read_text()), path.parent).write()
    return code


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
