"""Leaves every mission can use without a skill: wait, succeed, fail, and a fixed condition.

Registered by `register(registry)`; they only pass time on the run's clock or return a status.
"""

from __future__ import annotations

import py_trees
from py_trees.common import Status

from executive.registry import LeafSpec, Registry
from skills.params import Param


class Wait(py_trees.behaviour.Behaviour):
    def __init__(self, name: str, duration_s: float, clock):
        super().__init__(name)
        self.duration_s, self._clock, self._t0 = duration_s, clock, 0.0

    def initialise(self) -> None:
        self._t0 = self._clock()

    def update(self) -> Status:
        return Status.SUCCESS if self._clock() - self._t0 >= self.duration_s else Status.RUNNING


class Fixed(py_trees.behaviour.Behaviour):
    def __init__(self, name: str, status: Status):
        super().__init__(name)
        self._status = status

    def update(self) -> Status:
        return self._status


def register(registry: Registry) -> None:
    registry.register(
        LeafSpec(
            "wait",
            "action",
            "Do nothing for a while (RUNNING until the duration has passed).",
            lambda name, p, ctx: Wait(name, p["duration"], ctx.clock),
            params=(Param("duration", "float", "how long to wait", unit="s", min=0.0, max=3600.0),),
        )
    )
    registry.register(
        LeafSpec("succeed", "action", "Succeed at once.", lambda name, p, ctx: Fixed(name, Status.SUCCESS))
    )
    registry.register(LeafSpec("fail", "action", "Fail at once.", lambda name, p, ctx: Fixed(name, Status.FAILURE)))
    registry.register(
        LeafSpec(
            "is",
            "condition",
            "A fixed condition: true or false (for trying out a tree).",
            lambda name, p, ctx: Fixed(name, Status.SUCCESS if p["value"] else Status.FAILURE),
            params=(Param("value", "bool", "the condition's value"),),
        )
    )
