"""A campaign's OUT directory: each judged world's entry, and `campaign.json` made from them.

Layout: `OUT/worlds/<id>/` holds a world's `result.json`, its recording (kept when it failed or
when asked), its `stderr.txt`, and `entry.json`, written last and atomically: a world is judged
exactly when its entry exists, so an interrupted campaign resumes by running the worlds without
one. `OUT/campaign.json` holds every judged world of OUT and the totals. The models here are the
file formats. It reads and writes files; it runs and judges nothing.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError

from lowlevel.errors import UserError

ENTRY = "entry.json"
CAMPAIGN = "campaign.json"


class SkillAttempt(BaseModel):
    kind: str
    node: str
    outcome: str
    duration_s: float


class WorldEntry(BaseModel):
    """One judged world, as `campaign.json` lists it."""

    model_config = ConfigDict(extra="forbid")

    id: str
    source: str
    seed: int
    valve: str | None
    mission: str
    faults: str | None  # the faults file's digest, None without --faults
    ok: bool
    reasons: list[str]
    skill: str | None  # the skill a failed world failed in (None: ok, or no single skill)
    node: str | None
    cause: str | None
    outcome: str  # success / failure / aborted, or crashed when the world process died
    reason: str
    requested_deg: float | None
    turned_deg: float | None
    falls: int
    self_collision_cycles: int
    torque_limit_cycles: int
    refusals: dict[str, int]
    refusals_total: int
    sim_time_s: float
    wall_time_s: float
    attempts: list[SkillAttempt]
    features: dict[str, Any]
    host: str
    result: str | None  # paths relative to OUT
    recording: str | None
    stderr_tail: str | None  # kept when the world process crashed


class Totals(BaseModel):
    worlds: int
    ok: int
    failed: int
    success_rate: float | None
    wilson_95: tuple[float, float] | None
    refusals: int
    complete: bool  # every world asked for was judged (False after a Ctrl-C)
    commit: str
    machine: dict[str, Any]
    pool: str
    mission: str  # the MISSION, or "the shipped mission for each world's valve type"
    faults: dict[str, Any] | None
    held_out_seeds: bool  # some worlds are random_world seeds 1000-1199: for reporting only
    wall_time_s: float  # of this invocation
    finished: str  # UTC, ISO 8601


class CampaignFile(BaseModel):
    worlds: list[WorldEntry]
    totals: Totals


class CampaignStore:
    def __init__(self, out: Path):
        self.out = out
        self.worlds_dir = out / "worlds"

    def world_dir(self, world_id: str) -> Path:
        return self.worlds_dir / world_id

    def judged(self) -> dict[str, WorldEntry]:
        """Every world of OUT that has its entry, by id."""
        entries = {}
        for path in sorted(self.worlds_dir.glob(f"*/{ENTRY}")):
            try:
                entry = WorldEntry.model_validate_json(path.read_text())
            except (ValidationError, ValueError) as err:
                raise UserError(
                    f"{path}: not a campaign world entry ({str(err).splitlines()[0]}); "
                    f"delete its directory to run that world again"
                ) from None
            entries[entry.id] = entry
        return entries

    def clear(self, world_id: str) -> Path:
        """An empty directory for a world about to run (what an interrupted run left is removed)."""
        d = self.world_dir(world_id)
        if d.exists():
            shutil.rmtree(d)
        d.mkdir(parents=True)
        return d

    def record(self, entry: WorldEntry) -> None:
        _write_atomic(self.world_dir(entry.id) / ENTRY, entry.model_dump_json(indent=2))

    def write_campaign(self, campaign: CampaignFile) -> Path:
        path = self.out / CAMPAIGN
        _write_atomic(path, campaign.model_dump_json(indent=2))
        return path


def load_campaign(out: Path) -> CampaignFile:
    """A campaign's `campaign.json` (for compare); a missing or foreign file is a UserError."""
    path = out / CAMPAIGN if out.is_dir() else out
    if not path.exists():
        raise UserError(f"{out}: no {CAMPAIGN} (not a campaign's OUT directory)")
    try:
        return CampaignFile.model_validate(json.loads(path.read_text()))
    except (ValidationError, ValueError) as err:
        raise UserError(f"{path}: not a campaign file ({str(err).splitlines()[0]})") from None


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text + "\n")
    os.replace(tmp, path)
