"""A campaign: many worlds, each one lock-step run in its own process, each judged, all reported.

`run_campaign` skips the worlds OUT already judged, runs the others on a pool (local or Ray),
judges each world as it ends (a crashed world process included), records its entry at once,
and finally writes `campaign.json`, the plots and `report.md`. A Ctrl-C stops the worlds still
running and keeps every finished one; running again with the same OUT resumes. It orchestrates;
the judging is executive.judge's, the files executive.campaign_store's, the running the pool's.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import os
import platform
import socket
import subprocess
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from executive.campaign_plots import write_plots
from executive.campaign_report import wilson_95, write_report
from executive.campaign_store import CampaignFile, CampaignStore, SkillAttempt, Totals, WorldEntry
from executive.campaign_world import WorldJob, WorldRun
from executive.campaign_worlds import REPO, CampaignWorld, Faults, touches_held_out
from executive.judge import SKILL_KINDS, Verdict, crashed, judge
from lowlevel.errors import UserError

BY_VALVE_TYPE = "the shipped mission for each world's valve type"
RECORDING = "recording.rrd"


class WorldPool(Protocol):
    slots: int
    description: str

    def run(
        self, jobs: list[WorldJob], on_start: Callable[[WorldJob], None]
    ) -> Iterator[tuple[WorldJob, WorldRun]]: ...


class CampaignProgress(Protocol):
    def begin(self, total: int, judged_before: int, pool: str) -> None: ...
    def started(self, world_id: str) -> None: ...
    def finished(self, entry: WorldEntry) -> None: ...
    def end(self, interrupted: bool) -> None: ...


@dataclass(frozen=True)
class CampaignRequest:
    worlds: list[CampaignWorld]
    out: Path
    mission: Path | None  # None: each world's shipped mission
    faults: Faults | None
    keep_recordings: bool = False


@dataclass(frozen=True)
class CampaignSummary:
    campaign: CampaignFile
    report: Path
    ran: int  # worlds judged by this invocation
    skipped: int  # worlds OUT had already judged
    interrupted: bool


def run_campaign(
    request: CampaignRequest, make_pool: Callable[[], WorldPool], progress: CampaignProgress
) -> CampaignSummary:
    """Run and judge every world of the request OUT has not judged yet; write the campaign's files."""
    t0 = time.monotonic()
    store = CampaignStore(request.out)
    judged = store.judged()
    faults_digest = request.faults.digest() if request.faults else None
    for w in request.worlds:
        if w.id in judged:
            _check_same(judged[w.id], w, faults_digest, request.out)
    todo = [w for w in request.worlds if w.id not in judged]
    by_id = {w.id: w for w in todo}
    interrupted, ran = False, 0
    pool = make_pool() if todo else None
    pool_description = pool.description if pool else "none (every world was already judged)"
    progress.begin(len(request.worlds), len(request.worlds) - len(todo), pool_description)
    if pool is not None:
        jobs = [
            WorldJob(id=w.id, source=w.source, world=w.world, mission=str(w.mission), out_dir=str(store.clear(w.id)))
            for w in todo
        ]
        with contextlib.closing(pool.run(jobs, lambda job: progress.started(job.id))) as runs:
            try:
                for job, run in runs:
                    entry = world_entry(by_id[job.id], run, store, faults_digest, request.keep_recordings)
                    store.record(entry)
                    judged[entry.id] = entry
                    ran += 1
                    progress.finished(entry)
            except KeyboardInterrupt:
                interrupted = True
    progress.end(interrupted)
    complete = all(w.id in judged for w in request.worlds)
    campaign = CampaignFile(
        worlds=_in_order(judged.values()),
        totals=_totals(judged, request, pool_description, complete, time.monotonic() - t0),
    )
    store.write_campaign(campaign)
    plots = write_plots(request.out / "plots", campaign.worlds)
    report = write_report(request.out, campaign, plots)
    return CampaignSummary(campaign, report, ran, len(request.worlds) - len(todo), interrupted)


def world_entry(
    world: CampaignWorld, run: WorldRun, store: CampaignStore, faults_digest: str | None, keep_recordings: bool
) -> WorldEntry:
    """A world's entry from what its process left: judged, and its recording dropped when it is OK."""
    r = run.result
    verdict: Verdict = judge(r) if r is not None else crashed(run.returncode, run.stderr_tail)
    d = store.world_dir(world.id)
    recording = d / RECORDING
    if verdict.ok and not keep_recordings and recording.exists():
        recording.unlink()
    failure = verdict.failure
    common: dict[str, Any] = dict(
        id=world.id,
        source=world.source,
        seed=world.world.seed,
        valve=world.valve,
        mission=str(world.mission),
        faults=faults_digest,
        ok=verdict.ok,
        reasons=list(verdict.reasons),
        skill=failure.skill if failure else None,
        node=failure.node if failure else None,
        cause=str(failure.cause) if failure else None,
        wall_time_s=run.wall_s,
        features=world.features(),
        host=run.host,
        result=_relative(d / "result.json", store.out),
        recording=_relative(recording, store.out),
    )
    if r is None:
        return WorldEntry(
            **common,
            outcome="crashed",
            reason=verdict.reasons[0],
            requested_deg=None,
            turned_deg=None,
            falls=0,
            self_collision_cycles=0,
            torque_limit_cycles=0,
            refusals={},
            refusals_total=0,
            sim_time_s=0.0,
            attempts=[],
            stderr_tail=run.stderr_tail,
        )
    return WorldEntry(
        **common,
        outcome=r["outcome"],
        reason=r["reason"].split("\n", 1)[0],
        requested_deg=r["valve"]["requested_deg"],
        turned_deg=r["valve"]["turned_deg"],
        falls=int(r["fell"]),
        self_collision_cycles=r["referee"]["self_collision_cycles"],
        torque_limit_cycles=r["referee"]["torque_limit_cycles"],
        refusals=r["supervisor"]["refusals"],
        refusals_total=verdict.refusals,
        sim_time_s=r["sim_time_s"],
        attempts=[
            SkillAttempt(kind=a["kind"], node=a["node"], outcome=a["outcome"], duration_s=a["duration_s"])
            for a in r["attempts"]
            if a["kind"] in SKILL_KINDS
        ],
        stderr_tail=None,
    )


def _relative(path: Path, out: Path) -> str | None:
    return str(path.relative_to(out)) if path.exists() else None


def _check_same(entry: WorldEntry, world: CampaignWorld, faults_digest: str | None, out: Path) -> None:
    """A judged world is skipped only when it was judged on the same world, mission and faults."""
    for what, had, wants in (
        ("world", entry.source, world.source),
        ("mission", entry.mission, str(world.mission)),
        ("faults", entry.faults, faults_digest),
    ):
        if had != wants:
            raise UserError(
                f"{out}: world {world.id} was judged with {what} {had}, this campaign asks for "
                f"{wants}; use another --out, or delete {out / 'worlds' / world.id} to run it again"
            )


def _in_order(entries) -> list[WorldEntry]:
    return sorted(entries, key=lambda e: (not e.source.startswith("random_world("), e.seed, e.id))


def _totals(
    judged: dict[str, WorldEntry], request: CampaignRequest, pool: str, complete: bool, wall_s: float
) -> Totals:
    n = len(judged)
    ok = sum(e.ok for e in judged.values())
    faults = {"source": request.faults.source, "sections": request.faults.sections} if request.faults else None
    ci = wilson_95(ok, n)
    return Totals(
        worlds=n,
        ok=ok,
        failed=n - ok,
        success_rate=round(ok / n, 4) if n else None,
        wilson_95=(round(ci[0], 4), round(ci[1], 4)) if ci else None,
        refusals=sum(e.refusals_total for e in judged.values()),
        complete=complete,
        commit=_commit(),
        machine=_machine(judged),
        pool=pool,
        mission=str(request.mission.resolve()) if request.mission else BY_VALVE_TYPE,
        faults=faults,
        held_out_seeds=touches_held_out(request.worlds),
        wall_time_s=round(wall_s, 1),
        finished=dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
    )


def _commit() -> str:
    """The code's commit (with `+dirty` when the tree has changes), or `unknown` outside git."""
    try:
        sha = subprocess.run(
            ["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True, check=True, timeout=10
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "-C", str(REPO), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return sha + ("+dirty" if dirty else "")


def _machine(judged: dict[str, WorldEntry]) -> dict[str, Any]:
    return {
        "host": socket.gethostname(),
        "processor": platform.processor() or platform.machine(),
        "cpus": os.cpu_count(),
        "python": platform.python_version(),
        "platform": platform.platform(),
        "world_hosts": sorted({e.host for e in judged.values()}),
    }
