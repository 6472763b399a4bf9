"""The lock-step runner: periods, fixed order within a tick, and refusal of periods it cannot keep."""

from __future__ import annotations

import pytest

from sim_worlds.lockstep import LockstepRunner


class Probe:
    def __init__(self, name: str, log: list):
        self.name, self.log = name, log

    def step(self, now_s: float) -> None:
        self.log.append((round(now_s, 6), self.name))


def test_components_run_at_their_periods_in_a_fixed_order():
    log: list = []
    r = LockstepRunner(0.001)
    r.add(Probe("physics", log), 0.001, order=50)
    r.add(Probe("daemon", log), 0.005, order=10)
    r.add(Probe("executive", log), 0.02, order=30)
    r.run(0.04)
    assert sum(1 for _, n in log if n == "physics") == 40
    assert sum(1 for _, n in log if n == "daemon") == 8
    assert [t for t, n in log if n == "executive"] == [0.0, 0.02]
    first_tick = [n for t, n in log if t == 0.0]
    assert first_tick == ["daemon", "executive", "physics"]


def test_same_order_keeps_registration_order():
    log: list = []
    r = LockstepRunner()
    r.add(Probe("b", log), 0.002, order=1)
    r.add(Probe("a", log), 0.002, order=1)
    r.step_once()
    assert [n for _, n in log] == ["b", "a"]


def test_a_period_that_is_not_a_whole_number_of_ticks_is_refused():
    r = LockstepRunner(0.001)
    with pytest.raises(ValueError, match="not a whole multiple"):
        r.add(Probe("camera", []), 1 / 30, order=1)


def test_run_stops_when_asked_and_reports_the_time_reached():
    r = LockstepRunner(0.001)
    r.add(Probe("p", []), 0.001, order=1)
    reached = r.run(10.0, should_stop=lambda: r.now_s >= 0.25)
    assert reached == pytest.approx(0.25)


class Breaks(Probe):
    def step(self, now_s: float) -> None:
        super().step(now_s)
        if len([n for _, n in self.log if n == self.name]) == 3:
            raise ValueError("a bug in a component")


def test_a_contained_failure_takes_the_component_off_and_ends_the_run_after_that_tick():
    log: list = []
    r = LockstepRunner(0.001, contain_failures=True)
    r.add(Breaks("perception", log), 0.002, order=30)
    r.add(Probe("physics", log), 0.001, order=50)
    reached = r.run(1.0)
    assert reached == pytest.approx(0.005)  # perception failed in the tick at 4 ms, which still ran physics
    assert log[-1] == (0.004, "physics")
    [failure] = r.failures
    assert failure.component == "perception" and failure.time_s == pytest.approx(0.004)
    assert failure.reason == "perception failed at 0.004 s: ValueError: a bug in a component"
    assert "Traceback (most recent call last)" in failure.traceback
    r.run(0.01)  # the others go on, the failed one is not stepped again
    assert [n for _, n in log].count("perception") == 3 and [n for _, n in log].count("physics") == 15


def test_without_containment_a_failure_propagates():
    r = LockstepRunner(0.001)
    r.add(Breaks("perception", []), 0.001, order=30)
    with pytest.raises(ValueError, match="a bug in a component"):
        r.run(1.0)
