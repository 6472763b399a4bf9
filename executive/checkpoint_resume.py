"""Resuming a mission from its checkpoint, and keeping the checkpoint while it runs.

`Checkpointer` is a runner component stepped right after the executive: each tick it writes the
checkpoint (executive.checkpoint) with the tree's records, the blackboard, the mission time spent,
the valve turn turn_valve measured so far and the odometry stance. On a restart, `resume_plan`
reads it back into what the new tree needs: the topmost nodes that had finished (each is built
inside a `Replay`, which reports the recorded status once instead of running the node again) and
the mission with its turn_valve angle cut to what remains of the mission's total. The node that
was running is built afresh, so it starts again from the robot's present state (its skill looks
again and grasps again if the hand is off). A Retry's count of failures starts again from zero.
It decides what to resume and writes the checkpoint; the executive ticks and the skills act.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import py_trees
from py_trees.common import Access, Status

from executive.checkpoint import (
    Checkpoint,
    CheckpointWriter,
    NodeState,
    SimSnapshot,
    decode,
    encode,
    file_digest,
)
from executive.mission import Mission, Node
from lowlevel.errors import UserError

TURN_LEAF = "turn_valve"
#: turn_valve's least angle (its `angle` parameter's minimum): a turn resumed within it of the
#: mission's total turns this much more.
MIN_TURN_DEG = 1.0


class Replay(py_trees.decorators.Decorator):
    """A node that finished before the restart: its first tick reports the recorded status without
    ticking the node; a later tick (a Retry or a parent running it again) runs it for real."""

    def __init__(self, child: py_trees.behaviour.Behaviour, status: Status):
        super().__init__(name=f"{child.name} (resumed)", child=child)
        self._pending: Status | None = status
        self.replaying = True  # until the node itself is ticked: its records are the checkpoint's

    def tick(self) -> Iterator[py_trees.behaviour.Behaviour]:
        if self._pending is None:
            self.replaying = False
            yield from super().tick()
            return
        self.status, self._pending = self._pending, None
        self.feedback_message = f"{self.decorated.name} finished before the restart"
        yield self

    def update(self) -> Status:
        self.feedback_message = self.decorated.feedback_message
        return self.decorated.status


@dataclass(frozen=True)
class ResumePlan:
    """What a restarted executive builds from a checkpoint."""

    mission: Mission  # turn_valve's angle cut to the rest of the mission's total
    finished: dict[str, Status]  # the topmost finished nodes, by name: built inside a Replay
    checkpoint: Checkpoint


def finished_nodes(nodes: dict[str, NodeState]) -> dict[str, Status]:
    """The nodes that had finished whose parent had not: replaying them skips their whole subtree."""
    done = {name for name, n in nodes.items() if n.status in ("SUCCESS", "FAILURE")}
    return {name: Status[nodes[name].status] for name in done if nodes[name].parent not in done}


def _with_turn_left(node: Node, turned_deg: float) -> Node:
    children = [_with_turn_left(c, turned_deg) for c in node.children]
    params = node.params
    if node.leaf == TURN_LEAF and "angle" in params:
        params = {**params, "angle": max(MIN_TURN_DEG, float(params["angle"]) - turned_deg)}
    return dataclasses.replace(node, children=children, params=params)


def resume_plan(mission: Mission, mission_file: Path, checkpoint: Checkpoint, source: str) -> ResumePlan:
    """The plan to resume `mission` from `checkpoint` (read from `source`); a checkpoint of another
    mission, of a changed mission file or of a finished run is a UserError."""
    if checkpoint.mission != mission.name:
        raise UserError(f"{source}: a checkpoint of mission {checkpoint.mission!r}, not of {mission.name!r}")
    if checkpoint.mission_digest != file_digest(mission_file):
        raise UserError(f"{source}: {mission_file} changed since the checkpoint was written; it cannot be resumed")
    if checkpoint.done:
        raise UserError(f"{source}: the mission had already ended; there is nothing to resume")
    root = _with_turn_left(mission.root, checkpoint.turned_deg)
    return ResumePlan(dataclasses.replace(mission, root=root), finished_nodes(checkpoint.nodes), checkpoint)


def restore_blackboard(mission: Mission, checkpoint: Checkpoint) -> None:
    """Put the checkpoint's blackboard values back (the keys the mission declares)."""
    client = py_trees.blackboard.Client(name="checkpoint")
    for key, value in checkpoint.blackboard.items():
        if key in mission.blackboard:
            client.register_key(key, access=Access.WRITE)
            client.set(key, decode(value))


class Checkpointer:
    """Writes the checkpoint after every tick of the executive (a runner component); `close` when
    the run ends writes the last one and waits for it."""

    name = "checkpoint"

    def __init__(
        self,
        path: Path,
        mission: Mission,
        mission_file: Path,
        world: dict,
        world_source: str,
        executive,
        odometry,
        prior: Checkpoint | None = None,
        snapshot: Callable[[], SimSnapshot] | None = None,
    ):
        self.path, self._mission, self._executive, self._odometry = Path(path), mission, executive, odometry
        self._writer = CheckpointWriter(self.path)
        self._static = {
            "mission": mission.name,
            "mission_file": str(mission_file),
            "mission_digest": file_digest(mission_file),
            "world": world,
            "world_source": world_source,
        }
        self._prior_turned = prior.turned_deg if prior is not None else 0.0
        self._starts = prior.starts + 1 if prior is not None else 1
        self._snapshot = snapshot
        self._bb = py_trees.blackboard.Client(name="checkpointer")
        for key in mission.blackboard:
            self._bb.register_key(key, access=Access.READ)
        self._turns = [n for n, _ in executive.behaviours() if getattr(n, "leaf_type", None) == TURN_LEAF]
        self._banked = 0.0  # turns of earlier starts of a turn node in this run
        self._live: dict[str, float] = {}
        self._seen = 0  # transitions already looked at

    def turned_deg(self) -> float:
        """The valve turn turn_valve measured so far, over every run of the mission."""
        for t in self._executive.history[self._seen :]:
            if t.new == "RUNNING" and t.node in self._live:  # the node started again: its skill counts anew
                self._banked += self._live.pop(t.node)
        self._seen = len(self._executive.history)
        for node in self._turns:
            live = getattr(node.skill, "turned_deg", None)
            if live is not None:
                self._live[node.name] = float(live)
        return self._prior_turned + self._banked + sum(self._live.values())

    def step(self, now_s: float) -> None:
        ex = self._executive
        if ex.started_s is None:
            return
        stance = self._odometry.stance
        t = ex.mission_time(now_s)
        blackboard = {k: encode(self._bb.get(k)) for k in self._mission.blackboard if self._bb.exists(k)}
        checkpoint = Checkpoint(
            **self._static,
            spent_s=t,
            starts=self._starts,
            done=ex.done,
            nodes={
                name: NodeState(
                    kind=r.kind, parent=r.parent, status=r.status, running_s=r.running_until(t), ticks=r.ticks
                )
                for name, r in ex.nodes.items()
            },
            history=[encode(dataclasses.asdict(t)) for t in ex.history],
            blackboard=blackboard,
            turned_deg=self.turned_deg(),
            odometry=(stance.x, stance.y, stance.yaw),
            simulation=self._snapshot() if self._snapshot is not None else None,
        )
        self._writer.submit(checkpoint)

    def close(self, now_s: float | None = None) -> None:
        """A last checkpoint at `now_s` (if given), written before this returns."""
        if now_s is not None:
            self.step(now_s)
        self._writer.close()
