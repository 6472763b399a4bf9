"""A fixed-rate loop on absolute deadlines, for the real-time processes (daemon, supervisor).

Deadlines are start + k x period on the clock, so the rate never drifts; each is waited for
absolutely (a sleep to just before it, then a short spin). A cycle that wakes more than 1 ms
after its deadline is late; deadlines a cycle overran into are skipped and counted, never run
back to back to catch up. It only times and calls `step(now)`; what a cycle does is the caller's.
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
from typing import Final


#: A cycle that wakes more than this after its deadline is late.
LATE_S: Final = 1e-3
#: time.sleep is asked to wake this long before a deadline, and the rest is spun: the kernel's
#: wake-up takes some 50-150 us past the time asked for, which would be the loop's jitter.
SPIN_S: Final = 300e-6


@dataclass
class LoopStats:
    """What a fixed-rate loop kept of its deadlines."""

    cycles: int = 0
    expected_cycles: int = 0  #: deadlines from the first through the loop's end
    late_cycles: int = 0  #: cycles that woke more than LATE_S after their deadline
    missed_deadlines: int = 0  #: deadlines skipped because a cycle overran into them
    max_jitter_s: float = 0.0
    jitter_s: deque = field(default_factory=lambda: deque(maxlen=120_000))  # wake-up minus deadline

    def figures(self) -> dict[str, float]:
        """The figures a process reports: cycles against the deadlines, late cycles, jitter p99 and max (ms)."""
        jitter = sorted(abs(j) for j in self.jitter_s) or [0.0]
        p99 = jitter[min(len(jitter) - 1, int(0.99 * len(jitter)))]
        return {
            "cycles": self.cycles,
            "expected_cycles": self.expected_cycles,
            "late_cycles": self.late_cycles,
            "missed_deadlines": self.missed_deadlines,
            "jitter_p99_ms": round(p99 * 1e3, 3),
            "jitter_max_ms": round(jitter[-1] * 1e3, 3),
        }


def sleep_until(deadline: float, clock: Callable[[], float] = time.monotonic) -> float:
    """Wait for an absolute deadline on `clock`: sleep to just before it, then spin; returns the wake-up time."""
    now = clock()
    if deadline - now > SPIN_S:
        time.sleep(deadline - now - SPIN_S)
        now = clock()
    while now < deadline:
        now = clock()
    return now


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
    """Call `step(now)` at every deadline start + k x period_s until `stop` is set or `duration_s` has passed."""
    stats = stats if stats is not None else LoopStats()
    start = clock()
    k = 0
    while not stop.is_set():
        deadline = start + k * period_s
        now = sleep_until(deadline, clock)
        jitter = now - deadline
        stats.max_jitter_s = max(stats.max_jitter_s, jitter)
        stats.jitter_s.append(jitter)
        if jitter > LATE_S:
            stats.late_cycles += 1
        step(now)
        stats.cycles += 1
        k += 1
        finished = clock()
        due = math.floor((finished - start) / period_s) + 1  # deadlines passed by now, the first included
        if due > k:
            stats.missed_deadlines += due - k
            k = due
        stats.expected_cycles = max(stats.expected_cycles, due)
        if duration_s is not None and finished - start >= duration_s:
            break
    return stats
