"""Builds the py_trees tree of a checked mission: composites, decorators and registry leaves.

Time is the run's clock (simulated in lock-step), never the wall clock: py_trees' own Timeout reads
`time.monotonic`, so timeouts and node budgets use `ClockTimeout` here. A node's `budget` becomes a
ClockTimeout around it. A resumed run's plan (executive.checkpoint_resume) names the nodes that
finished before the restart, each built inside a `Replay`, and those to run after a release of the
valve, inside a `LetGoFirst`. It builds behaviours; it does not tick them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import py_trees
from py_trees.common import ParallelPolicy, Status

from executive.checkpoint_resume import RELEASE_LEAF, TURN_LEAF, LetGoFirst, MeasureTurn, Replay, ResumePlan
from executive.mission import Mission, Node
from executive.registry import Registry


@dataclass
class BuildContext:
    """What leaf factories may use: the run's clock and the services the skills need."""

    clock: Callable[[], float]
    services: dict[str, Any] = field(default_factory=dict)


class ClockTimeout(py_trees.decorators.Decorator):
    """FAILURE when the child is still RUNNING `duration_s` after it started, on the run's clock."""

    def __init__(self, name: str, child: py_trees.behaviour.Behaviour, duration_s: float, clock: Callable[[], float]):
        super().__init__(name=name, child=child)
        self.duration_s, self._clock = duration_s, clock
        self._started = 0.0

    def initialise(self) -> None:
        self._started = self._clock()

    def update(self) -> Status:
        if self.decorated.status is Status.RUNNING and self._clock() - self._started >= self.duration_s:
            self.feedback_message = f"timed out after {self.duration_s:g} s"
            self.decorated.stop(Status.INVALID)
            return Status.FAILURE
        self.feedback_message = self.decorated.feedback_message
        return self.decorated.status


def build_tree(
    mission: Mission, registry: Registry, context: BuildContext, plan: ResumePlan | None = None
) -> py_trees.behaviour.Behaviour:
    """The mission's tree (`plan`: resumed from a checkpoint, the plan's mission is built)."""
    if plan is None:
        return _build(mission.root, registry, context, None)
    return _build(plan.mission.root, registry, context, plan)


def _build(node: Node, registry: Registry, ctx: BuildContext, plan: ResumePlan | None) -> py_trees.behaviour.Behaviour:
    kids = [_build(c, registry, ctx, plan) for c in node.children]
    k = node.kind
    if k == "sequence":
        b = py_trees.composites.Sequence(node.name, memory=node.options["memory"], children=kids)
    elif k == "selector":
        b = py_trees.composites.Selector(node.name, memory=node.options["memory"], children=kids)
    elif k == "parallel":
        policy = ParallelPolicy.SuccessOnAll() if node.options["policy"] == "all" else ParallelPolicy.SuccessOnOne()
        b = py_trees.composites.Parallel(node.name, policy=policy, children=kids)
    elif k == "retry":
        b = py_trees.decorators.Retry(node.name, kids[0], num_failures=node.options["attempts"])
    elif k == "timeout":
        b = ClockTimeout(node.name, kids[0], node.options["duration"], ctx.clock)
    elif k == "inverter":
        b = py_trees.decorators.Inverter(node.name, kids[0])
    elif k == "repeat":
        b = py_trees.decorators.Repeat(node.name, kids[0], num_success=node.options["count"])
    elif k == "guard":
        # A reactive guard: the condition is ticked before the child on every tick, and a failing
        # condition halts the child (a sequence without memory, py_trees' eternal-guard idiom).
        b = py_trees.composites.Sequence(node.name, memory=False, children=kids)
    else:
        spec = registry.get(node.leaf)
        b = spec.factory(node.name, dict(node.params), ctx)
    leaf = b
    if node.budget_s is not None:
        b = ClockTimeout(f"{node.name} budget", b, node.budget_s, ctx.clock)
    return b if plan is None else _resumed(node, b, leaf, registry, ctx, plan)


def _resumed(node: Node, b, leaf, registry: Registry, ctx: BuildContext, plan: ResumePlan):
    """`b` as a resumed run builds it: replayed if it had finished; after letting go if it had the hand on the valve."""
    status = plan.finished.get(b.name, plan.finished.get(node.name))
    if status is not None:
        return Replay(b, status)
    if node.name not in plan.let_go_first:
        return b
    before = [registry.get(RELEASE_LEAF).factory(f"{node.name}: let go first", {}, ctx)]
    if node.leaf == TURN_LEAF and plan.checkpoint.turn_rest is not None:

        def set_angle(angle_deg: float) -> None:
            leaf.skill = type(leaf.skill)(ctx.services["skills"], {**node.params, "angle": angle_deg})

        skills = ctx.services["skills"]
        total = plan.totals[node.name]
        before.append(
            MeasureTurn(
                f"{node.name}: measure the turn", skills.perception, ctx.clock, plan.checkpoint, total, set_angle
            )
        )
    return LetGoFirst(b, *before)
