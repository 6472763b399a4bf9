"""A fixed-rate loop on absolute deadlines, for the real-time processes (daemon, supervisor).

Deadlines are start + k x period, so the rate never drifts; a cycle that overruns is counted as
late and the deadlines it missed are skipped, never run back to back to catch up. It only times
and calls `step(now)`; what a cycle does is the caller's.
"""

from __future__ import annotations

import json
import math
import signal
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field


@dataclass
class LoopStats:
    cycles: int = 0
    late_cycles: int = 0
    max_jitter_s: float = 0.0
    jitter_s: deque = field(default_factory=lambda: deque(maxlen=120_000))  # wake-up minus deadline

    def figures(self) -> dict[str, float]:
        """The figures a process prints when it stops: cycles, late cycles, jitter p99 and max (ms)."""
        jitter = sorted(abs(j) for j in self.jitter_s) or [0.0]
        p99 = jitter[min(len(jitter) - 1, int(0.99 * len(jitter)))]
        return {
            "cycles": self.cycles,
            "late_cycles": self.late_cycles,
            "jitter_p99_ms": round(p99 * 1e3, 3),
            "jitter_max_ms": round(jitter[-1] * 1e3, 3),
        }


def stop_on_signals() -> threading.Event:
    """An event set by SIGINT or SIGTERM: how a real-time process is asked to stop cleanly."""
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    return stop


def report_figures(figures: dict, path=None) -> None:
    """Print a process's figures as JSON, and write them to `path` too when given."""
    text = json.dumps(figures, indent=2)
    print(text, flush=True)
    if path is not None:
        path.write_text(text + "\n")


def run_periodic(
    step: Callable[[float], None],
    period_s: float,
    stop: threading.Event,
    duration_s: float | None = None,
    clock: Callable[[], float] = time.monotonic,
    stats: LoopStats | None = None,
) -> LoopStats:
    """Call `step(now)` every `period_s` until `stop` is set or `duration_s` has passed."""
    stats = stats if stats is not None else LoopStats()
    start = clock()
    k = 0
    while not stop.is_set():
        deadline = start + k * period_s
        now = clock()
        if now < deadline:
            time.sleep(deadline - now)
            now = clock()
        stats.max_jitter_s = max(stats.max_jitter_s, now - deadline)
        stats.jitter_s.append(now - deadline)
        step(now)
        stats.cycles += 1
        k += 1
        finished = clock()
        if finished > start + k * period_s:
            stats.late_cycles += 1
            k = max(k, math.floor((finished - start) / period_s) + 1)
        if duration_s is not None and finished - start >= duration_s:
            break
    return stats
