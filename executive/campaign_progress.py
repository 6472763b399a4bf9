"""A campaign's progress for the person watching: a live rich progress bar on a terminal, plain lines elsewhere.

Both show the worlds done of the total, OK and failed so far, the elapsed time, an estimate of
the rest and the worlds running now. They display; they decide nothing about the campaign.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from executive.campaign_store import WorldEntry

_SHOWN_RUNNING = 6  # running worlds named on the bar; more are counted


def make_progress(stream: TextIO | None = None) -> RichProgress | PlainProgress:
    console = Console(file=stream or sys.stdout)
    return RichProgress(console) if console.is_terminal else PlainProgress(stream or sys.stdout)


class _Counts:
    def __init__(self) -> None:
        self.total = self.done = self.ok = self.failed = self.before = 0
        self.running: list[str] = []
        self.t0 = time.monotonic()

    def begin(self, total: int, judged_before: int) -> None:
        self.total, self.done, self.before, self.t0 = total, judged_before, judged_before, time.monotonic()

    def finished(self, entry: WorldEntry) -> None:
        self.done += 1
        self.ok += entry.ok
        self.failed += not entry.ok
        if entry.id in self.running:
            self.running.remove(entry.id)

    def running_text(self) -> str:
        shown = ", ".join(self.running[:_SHOWN_RUNNING])
        extra = len(self.running) - _SHOWN_RUNNING
        return shown + (f" +{extra} more" if extra > 0 else "") if shown else "-"

    def remaining_s(self) -> float | None:
        ran = self.done - self.before
        if ran == 0:
            return None
        return (time.monotonic() - self.t0) / ran * (self.total - self.done)


def _clock(seconds: float | None) -> str:
    if seconds is None:
        return "?"
    s = int(round(seconds))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


class PlainProgress:
    """One line when the campaign starts, when a world starts and when one is judged."""

    def __init__(self, stream: TextIO):
        self._out, self._c = stream, _Counts()

    def _print(self, text: str) -> None:
        print(text, file=self._out, flush=True)

    def begin(self, total: int, judged_before: int, pool: str) -> None:
        self._c.begin(total, judged_before)
        skipped = f", {judged_before} already judged (skipped)" if judged_before else ""
        self._print(f"campaign: {total} worlds{skipped}; pool: {pool}")

    def started(self, world_id: str) -> None:
        self._c.running.append(world_id)
        self._print(f"  started {world_id} (running: {self._c.running_text()})")

    def finished(self, entry: WorldEntry) -> None:
        c = self._c
        c.finished(entry)
        verdict = "OK" if entry.ok else f"FAILED ({entry.skill or '-'}: {entry.cause}) {entry.reasons[0]}"
        self._print(
            f"[{c.done}/{c.total}] {entry.id} {entry.valve or '-'}: {verdict}; {c.ok} OK, {c.failed} failed, "
            f"{_clock(time.monotonic() - c.t0)} elapsed, about {_clock(c.remaining_s())} left; "
            f"running: {c.running_text()}"
        )

    def end(self, interrupted: bool) -> None:
        if interrupted:
            self._print(f"interrupted: {self._c.done} of {self._c.total} worlds judged")


class RichProgress:
    """A live bar: done of total, OK and failed, elapsed, remaining, and the worlds running now."""

    def __init__(self, console: Console):
        self._console, self._c = console, _Counts()
        self._bar = Progress(
            TextColumn("campaign"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("[green]{task.fields[ok]} OK[/] [red]{task.fields[failed]} failed[/]"),
            TimeElapsedColumn(),
            TextColumn("left"),
            TimeRemainingColumn(),
            TextColumn("running: {task.fields[running]}"),
            console=console,
        )
        self._task: TaskID | None = None

    def begin(self, total: int, judged_before: int, pool: str) -> None:
        self._c.begin(total, judged_before)
        skipped = f", {judged_before} already judged (skipped)" if judged_before else ""
        self._console.print(f"campaign: {total} worlds{skipped}; pool: {pool}")
        self._bar.start()
        self._task = self._bar.add_task("campaign", total=total, completed=judged_before, ok=0, failed=0, running="-")

    def started(self, world_id: str) -> None:
        self._c.running.append(world_id)
        self._bar.update(self._task, running=self._c.running_text())

    def finished(self, entry: WorldEntry) -> None:
        c = self._c
        c.finished(entry)
        if not entry.ok:
            self._bar.console.print(
                f"[red]FAILED[/] {entry.id}: {entry.skill or '-'}: {entry.cause}: {entry.reasons[0]}"
            )
        self._bar.update(self._task, completed=c.done, ok=c.ok, failed=c.failed, running=c.running_text())

    def end(self, interrupted: bool) -> None:
        self._bar.stop()
