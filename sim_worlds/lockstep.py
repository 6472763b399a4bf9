"""The lock-step runner: one simulated clock that steps registered components at their own periods.

Time is an integer count of base ticks (1 ms by default), so periods never drift and a run is
deterministic: components due on the same tick always run in the same order (by `order`, then by
registration). It knows nothing of physics or robots; it only schedules `step(now_s)` calls.

With `contain_failures`, an exception escaping a component's step does not escape the runner: the
component is taken off the schedule (its state is unknown), the failure (which component, when,
the error and its traceback) is kept in `failures`, the rest of the tick runs, and `run` returns
after that tick so its caller can stop safely. Without it (tests of one part), the exception
propagates as raised.
"""

from __future__ import annotations

import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

BASE_PERIOD_S = 0.001

# Conventional orders within one tick: sensors and the daemon read state, controllers decide,
# physics integrates last, observers (fall detection, logging) see the result.
ORDER_LOWLEVEL = 10
ORDER_SUPERVISOR = 20
ORDER_EXECUTIVE = 30
ORDER_ACTUATION = 40
ORDER_PHYSICS = 50
ORDER_OBSERVER = 60


class Component(Protocol):
    name: str

    def step(self, now_s: float) -> None: ...


@dataclass(frozen=True)
class ComponentFailure:
    """An exception that escaped one component: its name, the simulated time, the error
    (`Type: message`) and the formatted traceback."""

    component: str
    time_s: float
    error: str
    traceback: str

    @classmethod
    def of(cls, component: str, time_s: float, err: BaseException) -> ComponentFailure:
        return cls(
            component,
            time_s,
            f"{type(err).__name__}: {err}",
            "".join(traceback.format_exception(type(err), err, err.__traceback__)),
        )

    @property
    def reason(self) -> str:
        return f"{self.component} failed at {self.time_s:.3f} s: {self.error}"


@dataclass
class _Scheduled:
    component: Component
    period_ticks: int
    order: int
    seq: int


class LockstepRunner:
    """Steps components on a shared simulated clock; `now_s` is the time of the tick being run."""

    def __init__(self, base_period_s: float = BASE_PERIOD_S, contain_failures: bool = False):
        if base_period_s <= 0:
            raise ValueError(f"base period must be positive, got {base_period_s}")
        self.base_period_s = base_period_s
        self.contain_failures = contain_failures
        self.failures: list[ComponentFailure] = []
        self._tick = 0
        self._entries: list[_Scheduled] = []

    @property
    def now_s(self) -> float:
        return self._tick * self.base_period_s

    @property
    def tick(self) -> int:
        return self._tick

    def add(self, component: Component, period_s: float, order: int) -> None:
        """Schedule `component` every `period_s`, which must be a whole number of base ticks."""
        ticks = round(period_s / self.base_period_s)
        if ticks < 1 or abs(ticks * self.base_period_s - period_s) > 1e-9:
            raise ValueError(
                f"{component.name}: period {period_s} s is not a whole multiple of the {self.base_period_s} s base tick"
            )
        self._entries.append(_Scheduled(component, ticks, order, len(self._entries)))
        self._entries.sort(key=lambda e: (e.order, e.seq))

    def remove(self, component: Component) -> None:
        """Stop stepping `component` (a process that dies, in a test of what survives it)."""
        self._entries = [e for e in self._entries if e.component is not component]

    def is_scheduled(self, component: Component) -> bool:
        return any(e.component is component for e in self._entries)

    def step_once(self) -> None:
        """Run every component due on the current tick, then advance the clock by one tick."""
        now = self.now_s
        failed = []
        for e in self._entries:
            if self._tick % e.period_ticks == 0:
                try:
                    e.component.step(now)
                except Exception as err:
                    if not self.contain_failures:
                        raise
                    name = getattr(e.component, "name", type(e.component).__name__)
                    self.failures.append(ComponentFailure.of(name, now, err))
                    failed.append(e)
        if failed:
            gone = {id(e) for e in failed}
            self._entries = [e for e in self._entries if id(e) not in gone]
        self._tick += 1

    def run(
        self,
        duration_s: float,
        should_stop: Callable[[], bool] | None = None,
        on_tick: Callable[[float], None] | None = None,
    ) -> float:
        """Run for `duration_s` of simulated time, until `should_stop()` or until a component fails
        (with `contain_failures`); returns the time reached."""
        end_tick = self._tick + round(duration_s / self.base_period_s)
        failures = len(self.failures)
        while self._tick < end_tick:
            self.step_once()
            if len(self.failures) > failures:
                break
            if on_tick is not None:
                on_tick(self.now_s)
            if should_stop is not None and should_stop():
                break
        return self.now_s
