"""The real-time loop: absolute deadlines, late cycles and skipped deadlines counted, figures consistent."""

from __future__ import annotations

import threading
import time
import types

from lowlevel import periodic
from lowlevel.periodic import LATE_S, LoopStats, run_periodic, sleep_until


def test_sleep_until_never_wakes_before_the_deadline():
    for _ in range(20):
        deadline = time.monotonic() + 0.002
        assert sleep_until(deadline) >= deadline


def test_an_overrunning_cycle_is_late_its_skipped_deadlines_are_counted_and_not_caught_up():
    period, calls = 0.005, []

    def step(now: float) -> None:
        calls.append(now)
        if len(calls) == 5:
            time.sleep(0.023)  # overruns into the next four deadlines

    stats = run_periodic(step, period, threading.Event(), duration_s=0.2)
    figures = stats.figures()
    assert figures["cycles"] == len(calls) <= figures["expected_cycles"]
    assert stats.missed_deadlines >= 4
    assert figures["cycles"] + stats.missed_deadlines == figures["expected_cycles"]
    assert 0 <= figures["late_cycles"] <= figures["cycles"]
    assert figures["jitter_p99_ms"] <= figures["jitter_max_ms"]


def test_a_cycle_that_wakes_over_a_millisecond_late_is_counted_late(monkeypatch):
    real_sleep, oversleep = time.sleep, [0.003]

    def late_sleep(seconds: float) -> None:  # the kernel wakes the process 3 ms late, once
        real_sleep(seconds + oversleep[0])
        oversleep[0] = 0.0

    monkeypatch.setattr(periodic, "time", types.SimpleNamespace(sleep=late_sleep, monotonic=time.monotonic))
    stats = LoopStats()
    run_periodic(lambda _now: None, 0.01, threading.Event(), duration_s=0.1, stats=stats)
    assert stats.late_cycles >= 1
    assert stats.max_jitter_s >= LATE_S
