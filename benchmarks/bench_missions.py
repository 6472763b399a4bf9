"""The valve task end to end: `hubo-drc campaign` on the 10 fixed random worlds, seeds 0-9.

Each world (wheels and levers, varied distance, height, yaw, resistance, colour, lighting and
distractors) gets the shipped mission for its valve type, runs in lock-step in its own process,
and is judged by executive.judge, the one judge the tests use too. OUT (default
runs/bench_missions) gets campaign.json, report.md (the success rate with its 95 % Wilson
interval, per world, per skill, failures by skill and cause) and the plots; a second run with
the same OUT skips the worlds already judged (delete OUT to measure again).
Run from the repository root: `python -m benchmarks.bench_missions [CAMPAIGN FLAGS]`, e.g.
`--jobs 2`, `--seeds 0-4`, `--ray auto`, `--out DIR`; any flag of `hubo-drc campaign` passes through.
"""

from __future__ import annotations

import sys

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


def main(argv: list[str]) -> int:
    return hubo_drc(campaign_argv(argv))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
