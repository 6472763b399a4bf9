"""The local pool: a campaign's worlds run N at a time on this machine, each in its own process.

`LocalPool.run(jobs, on_start)` yields each (job, WorldRun) as its world process ends, in the
order they end, and calls `on_start(job)` when a world process starts; both happen on the
caller's thread. Closing the iterator (a Ctrl-C in the caller included) stops every world still
running and drops the ones not started: a stopped world is never yielded. It runs world processes;
it neither judges them nor writes anything of the campaign's.
"""

from __future__ import annotations

import queue
import socket
import threading
import traceback
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor

from executive.campaign_world import WorldJob, WorldRun, WorldStopped, run_world_process

_WAIT_S = 1.0  # how often the caller's thread wakes while waiting (a Ctrl-C lands within this)


class LocalPool:
    def __init__(self, jobs: int):
        self.slots = jobs
        self.description = f"this machine, {jobs} world{'s' if jobs != 1 else ''} at a time"

    def run(self, jobs: list[WorldJob], on_start: Callable[[WorldJob], None]) -> Iterator[tuple[WorldJob, WorldRun]]:
        stop = threading.Event()
        events: queue.Queue[tuple[str, WorldJob, WorldRun | None]] = queue.Queue()

        def work(job: WorldJob) -> None:
            if stop.is_set():
                return events.put(("stopped", job, None))
            try:
                run = run_world_process(job, stop, on_start=lambda _pid: events.put(("started", job, None)))
            except WorldStopped:
                return events.put(("stopped", job, None))
            except Exception:  # the launcher itself failed (no interpreter, no disk): judged as a crash
                run = WorldRun(None, traceback.format_exc(limit=4), None, socket.gethostname(), 0.0)
            events.put(("done", job, run))

        pool = ThreadPoolExecutor(max_workers=self.slots, thread_name_prefix="campaign-world")
        try:
            for job in jobs:
                pool.submit(work, job)
            pending = len(jobs)
            while pending:
                try:
                    kind, job, run = events.get(timeout=_WAIT_S)
                except queue.Empty:
                    continue
                if kind == "started":
                    on_start(job)
                    continue
                pending -= 1
                if kind == "done":
                    yield job, run
        finally:
            stop.set()
            pool.shutdown(wait=True, cancel_futures=True)
