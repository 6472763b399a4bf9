"""The executive: ticks a mission's py_trees tree on the run's clock and keeps its history.

`Executive.step(now)` is a runner component at the mission's tick rate: it ticks the tree once,
records every node's status transitions (time, node, from, to, the node's feedback) and the time
each node spent RUNNING, and ends the run when the root succeeds or fails, or when the mission's
budget is spent. `stop(reason)` is the safe stop (budget overrun, Ctrl-C, a fall, a crashed
skill): the whole tree is halted, so every running skill halts and leaves the robot safe, and the
supervisor holds the posture it was left in. Times it records are mission time: the run's clock
from its first tick, plus the time spent before a restart when it resumes from a checkpoint (a
`prior`, see executive.checkpoint_resume), whose records and history it carries on. It ticks and
records; the skills move the robot.
"""

from __future__ import annotations

import math
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import py_trees
from py_trees.common import Status

from executive.checkpoint_resume import LetGoFirst, Replay

if TYPE_CHECKING:
    from executive.checkpoint import Checkpoint

Outcome = Literal["success", "failure", "aborted"]


@dataclass(frozen=True)
class Transition:
    time_s: float
    node: str
    old: str
    new: str
    message: str
    figures: dict | None = None  # a skill's measured figures when it ends


@dataclass
class NodeRecord:
    kind: str
    parent: str | None
    status: str = "INVALID"
    running_s: float = 0.0
    ticks: int = 0
    _since: float = math.nan

    def running_until(self, t_s: float) -> float:
        """Time spent running up to mission time `t_s` (a node still running counts until then)."""
        return self.running_s + (0.0 if math.isnan(self._since) else max(0.0, t_s - self._since))

    def to_json(self) -> dict:
        return {
            "kind": self.kind,
            "parent": self.parent,
            "final_status": self.status.lower(),
            "running_s": round(self.running_s, 3),
            "ticks": self.ticks,
        }


@dataclass
class ExecutiveResult:
    outcome: Outcome | None = None
    reason: str = ""
    end_s: float = math.nan


def _walk(root: py_trees.behaviour.Behaviour):
    """Every node with its parent: a Replay stands for the node it wraps; a LetGoFirst's release and
    node are its parent's children."""
    stack = [(root, None)]
    while stack:
        node, parent = stack.pop()
        if isinstance(node, Replay):
            stack.append((node.decorated, parent))
            continue
        if isinstance(node, LetGoFirst):
            stack.extend((c, parent) for c in reversed(list(node.children)))
            continue
        yield node, parent
        stack.extend((c, node) for c in reversed(list(node.children)))


def _replays(root: py_trees.behaviour.Behaviour):
    """Each Replay of the tree with the names of the nodes it covers (the wrapped node and below)."""
    for node in root.iterate():
        if isinstance(node, Replay):
            yield node, {n.name for n, _ in _walk(node.decorated)}


@dataclass(frozen=True)
class TreeError:
    """An exception raised in a tick of the tree: the node that raised it (`name (kind)`), the
    error (`Type: message`) and the formatted traceback."""

    node: str
    error: str
    traceback: str


def _raising_node(err: BaseException) -> py_trees.behaviour.Behaviour | None:
    """The innermost behaviour on the exception's traceback: the node whose code raised."""
    node, tb = None, err.__traceback__
    while tb is not None:
        candidate = tb.tb_frame.f_locals.get("self")
        if isinstance(candidate, py_trees.behaviour.Behaviour):
            node = candidate
        tb = tb.tb_next
    return node


class Executive:
    name = "executive"

    def __init__(
        self,
        root: py_trees.behaviour.Behaviour,
        budget_s: float,
        clock: Callable[[], float],
        on_transition: Callable[[Transition], None] | None = None,
        on_end: Callable[[ExecutiveResult], None] | None = None,
        prior: Checkpoint | None = None,
    ):
        self.root, self.budget_s, self._clock = root, budget_s, clock
        self._on_transition, self._on_end = on_transition, on_end
        self.nodes: dict[str, NodeRecord] = {}
        self._behaviours: list[tuple[py_trees.behaviour.Behaviour, str]] = []
        for node, parent in _walk(root):
            # Leaves say what they are (a skill's registry name); composites are known by their class.
            kind = getattr(node, "leaf_type", type(node).__name__)
            self.nodes[node.name] = NodeRecord(kind, parent.name if parent else None)
            self._behaviours.append((node, node.name))
        self.history: list[Transition] = []
        self.result = ExecutiveResult()
        self.started_s: float | None = None
        self.tree_error: TreeError | None = None  # the exception in the tree that stopped it
        self.spent_before_s = 0.0  # mission time spent before this start (a resumed run)
        self._replays = list(_replays(root))
        if prior is not None:
            self._carry_on(prior)

    def _carry_on(self, prior: Checkpoint) -> None:
        """Take over a checkpoint's records and history; the nodes it saw running were cut short."""
        self.spent_before_s = prior.spent_s
        self.history = [Transition(**t) for t in prior.history]
        for name, saved in prior.nodes.items():
            rec = self.nodes.get(name)
            if rec is None:
                continue
            rec.running_s, rec.ticks = saved.running_s, saved.ticks
            rec.status = "INVALID" if saved.status == "RUNNING" else saved.status
            if saved.status == "RUNNING":
                self.history.append(Transition(prior.spent_s, name, "RUNNING", "INVALID", "the executive restarted"))

    def behaviours(self) -> list[tuple[py_trees.behaviour.Behaviour, str]]:
        """The mission's nodes with their names, root first."""
        return list(self._behaviours)

    def mission_time(self, now_s: float) -> float:
        """Mission time at the run's `now_s`: the time spent over every start of the mission."""
        start = now_s if self.started_s is None else self.started_s
        return self.spent_before_s + now_s - start

    @property
    def done(self) -> bool:
        return self.result.outcome is not None

    def step(self, now_s: float) -> None:
        if self.done:
            return
        if self.started_s is None:
            self.started_s = now_s
        if self.mission_time(now_s) >= self.budget_s:
            self.stop(f"the mission's budget of {self.budget_s:g} s is spent", now_s)
            return
        try:
            self.root.tick_once()
        except Exception as err:  # a skill's bug must not leave the robot half-commanded
            node = _raising_node(err)
            where = "the tree" if node is None else f"{node.name} ({getattr(node, 'leaf_type', type(node).__name__)})"
            self.tree_error = TreeError(where, f"{type(err).__name__}: {err}", traceback.format_exc())
            self.stop(f"{where} raised {self.tree_error.error}", now_s)
            return
        t = self.mission_time(now_s)
        self._record(t)
        if self.root.status is Status.SUCCESS:
            self._end("success", f"{self.root.name} succeeded", t)
        elif self.root.status is Status.FAILURE:
            self._end("failure", self._failure_reason(), t)

    def stop(self, reason: str, now_s: float | None = None) -> None:
        """Halt the whole tree (every running skill halts safely) and end the run as aborted."""
        if self.done:
            return
        now = self.mission_time(self._clock() if now_s is None else now_s)
        self.root.stop(Status.INVALID)
        self._record(now)
        self._end("aborted", reason, now)

    def _end(self, outcome: Outcome, reason: str, now_s: float) -> None:
        self.result = ExecutiveResult(outcome, reason, now_s)
        for rec in self.nodes.values():
            if not math.isnan(rec._since):
                rec.running_s += now_s - rec._since
                rec._since = math.nan
        if self._on_end is not None:
            self._on_end(self.result)

    def _failure_reason(self) -> str:
        """The deepest failed node's feedback: the skill that said why."""
        failed = [(n, name) for n, name in self._behaviours if n.status is Status.FAILURE]
        for node, name in reversed(failed):
            if node.feedback_message:
                return f"{name}: {node.feedback_message}"
        return f"{self.root.name} failed"

    def _record(self, now_s: float) -> None:
        frozen = set().union(*(names for r, names in self._replays if r.replaying))
        for node, name in self._behaviours:
            if name in frozen:  # finished before the restart and not run since: the checkpoint's record
                continue
            rec = self.nodes[name]
            new = node.status.name
            if node.status is Status.RUNNING:
                rec.ticks += 1
            if new == rec.status:
                continue
            if rec.status == "RUNNING" and not math.isnan(rec._since):
                rec.running_s += now_s - rec._since
                rec._since = math.nan
            if new == "RUNNING":
                rec._since = now_s
            skill = getattr(node, "skill", None)
            figures = dict(skill.figures) if skill is not None and new in ("SUCCESS", "FAILURE") else None
            t = Transition(now_s, name, rec.status, new, node.feedback_message or "", figures)
            rec.status = new
            self.history.append(t)
            if self._on_transition is not None:
                self._on_transition(t)

    def node_report(self) -> dict[str, dict]:
        return {name: rec.to_json() for name, rec in self.nodes.items()}

    def attempts(self) -> list[dict]:
        """Every run of a node from RUNNING to SUCCESS or FAILURE: node, kind, outcome, duration
        (and a skill's figures)."""
        started: dict[str, float] = {}
        out = []
        for t in self.history:
            if t.new == "RUNNING":
                started[t.node] = t.time_s
            elif t.new in ("SUCCESS", "FAILURE"):
                # Straight from INVALID: it finished on its first tick (e.g. approach already there).
                t0 = started.pop(t.node, t.time_s)
                out.append(
                    {
                        "node": t.node,
                        "kind": self.nodes[t.node].kind,
                        "outcome": t.new.lower(),
                        "duration_s": round(t.time_s - t0, 3),
                        "message": t.message,
                        **({"figures": t.figures} if t.figures is not None else {}),
                    }
                )
        return out

    def history_json(self) -> list[dict]:
        return [
            {
                "t": round(t.time_s, 3),
                "node": t.node,
                "from": t.old.lower(),
                "to": t.new.lower(),
                **({"message": t.message} if t.message else {}),
            }
            for t in self.history
        ]
