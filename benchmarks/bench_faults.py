"""The valve task under faults: `hubo-drc campaign --faults benchmarks/faults.yaml` on 20 random worlds, seeds 0-19.

Every world (wheels and levers) gets its shipped mission, run in lock-step in its own process and
judged by executive.judge, with the faults of benchmarks/faults.yaml on it: 1 % of CAN frames
dropped and 0.1 % corrupted on both buses, and a 40 N push on the torso for 0.2 s when the turn
starts. It writes its section of benchmarks/RESULTS.md: the success rate (with its 95 % Wilson
interval), the falls, the frames lost and the pushes applied, all counts, and a row per world. OUT
(default runs/bench_faults) keeps the campaign; a second run with the same OUT skips the worlds
already judged (delete OUT to measure again). It runs and reports; the judge decides.
Run from the repository root: `python -m benchmarks.bench_faults [CAMPAIGN FLAGS]`, e.g.
`--jobs 2`, `--seeds 0-1`, `--out DIR`; any flag of `hubo-drc campaign` passes through.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from benchmarks.bench_missions import out_dir
from benchmarks.results import BENCHMARKS_DIR, Report, Table
from executive.campaign_report import rate_text, wilson_95
from executive.campaign_store import load_campaign
from executive.cli import main as hubo_drc

SEEDS = "0-19"
OUT = "runs/bench_faults"
FAULTS = BENCHMARKS_DIR / "faults.yaml"


def campaign_argv(argv: list[str]) -> list[str]:
    """`hubo-drc campaign` with the benchmark's worlds, faults and OUT unless the caller names their own."""

    def given(*flags: str) -> bool:
        return any(a == f or a.startswith(f + "=") for a in argv for f in flags)

    args = ["campaign", *argv]
    if not given("--seeds", "--worlds"):
        args += ["--seeds", SEEDS]
    if not given("--faults"):
        args += ["--faults", str(FAULTS)]
    if not given("--out"):
        args += ["--out", OUT]
    return args


def _result(out: Path, result: str | None) -> dict:
    path = out / result if result else None
    return json.loads(path.read_text()) if path is not None and path.exists() else {}


def _lost(result: dict) -> int:
    bus = result.get("bus", {})
    return sum(bus.get(name, {}).get("frames_lost", 0) for name in ("lower", "upper"))


def main(argv: list[str]) -> int:
    args = campaign_argv(argv)
    code = hubo_drc(args)
    out = out_dir(args)
    campaign = load_campaign(out)
    t = campaign.totals
    rows, lost_total, pushes_total, sent_total = [], 0, 0, 0
    for w in campaign.worlds:
        result = _result(out, w.result)
        lost, pushes = _lost(result), len(result.get("disturbances", []))
        sent = sum(result.get("bus", {}).get(n, {}).get("frames_sent", 0) for n in ("lower", "upper"))
        lost_total, pushes_total, sent_total = lost_total + lost, pushes_total + pushes, sent_total + sent
        turned = "-" if w.turned_deg is None else f"{w.turned_deg:.1f} of {w.requested_deg:g}"
        rows.append([w.id, w.valve or "-", "yes" if w.ok else "no", w.cause or "-", turned, w.falls, pushes, lost])
    ci = wilson_95(t.ok, t.worlds)
    report = Report(
        "bench_faults",
        f"The shipped missions on random worlds {SEEDS if '--seeds' not in argv else 'as asked'} under "
        f"{FAULTS.name} (lossy buses, a push as the turn starts), judged by executive.judge. "
        f"{rate_text(t.ok, t.worlds)}.",
    )
    report.add(
        Table(
            "Fault campaign",
            [
                "worlds",
                "ok",
                "success %",
                "Wilson 95 %",
                "falls",
                "pushes applied",
                "frames lost",
                "lost per 1000 sent",
            ],
            [
                [
                    t.worlds,
                    t.ok,
                    f"{100 * t.ok / t.worlds:.1f}" if t.worlds else "-",
                    f"{100 * ci[0]:.1f}-{100 * ci[1]:.1f}" if ci else "-",
                    sum(w.falls for w in campaign.worlds),
                    pushes_total,
                    lost_total,
                    f"{1000 * lost_total / sent_total:.2f}" if sent_total else "-",
                ]
            ],
            "Counts over the campaign's worlds; lost frames are dropped plus corrupted ones on both buses "
            "(result.json's bus.*.frames_lost), of the frames sent on the wire.",
        )
    )
    report.add(
        Table(
            "Per world",
            ["world", "valve", "ok", "cause", "turned deg", "falls", "pushes", "frames lost"],
            rows,
            "The judge's verdict per world; `cause` names why a world failed.",
        )
    )
    report.write()
    return code


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
