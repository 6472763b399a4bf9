"""Resuming a mission from its checkpoint, and keeping the checkpoint while it runs.

`Checkpointer` is a runner component stepped right after the executive: each tick it writes the
checkpoint (executive.checkpoint) with the tree's records, the blackboard, the mission time spent,
the valve turn turn_valve measured so far and the odometry stance. On a restart, `resume_plan`
reads it back into what the new tree needs: the topmost nodes that had finished (each is built
inside a `Replay`, which reports the recorded status once instead of running the node again) and
the mission with its turn_valve angle cut to what remains of the mission's total. The node that
was running is built afresh, so it starts again from the robot's present state (its skill looks
again and grasps again): the blackboard comes back but for what the running node had made untrue
(a hold of the rim once a skill moved the holding hand, see STALE_WHILE), and a skill that had the
hand on the valve (LET_GO_FIRST) runs after a `release` (`LetGoFirst`): the fingers open, the hand
comes off the valve and the arm home, so the skill starts again from the posture it starts from in
a mission. A restarted turn_valve then asks for what remains as the robot measures it then
(`MeasureTurn`): perception's spoke angle, with the wheel in full view, against turn_valve's last
reading at rest before the restart, unwrapped over the spoke pitch against what the skill had
predicted since (the hand's travel), so the part of an arc turned after that reading is counted.
A Retry's count of failures starts again from zero.
It decides what to resume and writes the checkpoint; the executive ticks and the skills act.
"""

from __future__ import annotations

import dataclasses
import math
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
    TurnRest,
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
#: Blackboard keys that describe the robot's body as a skill left it, with the skills that change
#: it: `grasp` says where the hand held the rim when the grasp ended, and while turn_valve turns the
#: wheel with it (or release lets go) it no longer says where the hand is. A node of these kinds
#: running at the restart leaves the key out: the restarted skill takes the rim again itself.
STALE_WHILE = {"grasp": ("turn_valve", "release")}
#: Skills that move the valve with the hand on it: restarted, they run after a release.
LET_GO_FIRST = ("turn_valve", "push_lever")
RELEASE_LEAF = "release"
#: MeasureTurn: fresh spoke angles that must agree (within REST_SPREAD_DEG), and how long it waits
#: for them before it falls back on the checkpoint's turn.
REST_READINGS = 5
REST_SPREAD_DEG = 1.0
MEASURE_TIMEOUT_S = 8.0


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


class LetGoFirst(py_trees.composites.Sequence):
    """A restarted node that had the hand on the valve, after a release of it (and for a turn, a
    measure of what remains): a sequence with memory."""

    def __init__(self, node: py_trees.behaviour.Behaviour, *before: py_trees.behaviour.Behaviour):
        super().__init__(f"{node.name} (after letting go)", memory=True, children=[*before, node])


def _wrap(angle: float, period: float) -> float:
    return (angle + period / 2.0) % period - period / 2.0


def turned_by_spoke(rest: TurnRest, estimate_deg: float, spoke_rad: float) -> float:
    """The turn (deg) that the spoke angle `spoke_rad` now gives, against the last reading at rest:
    of the turns the angle allows modulo the spoke pitch, the nearest to the skill's `estimate_deg`."""
    predicted = math.radians(estimate_deg - rest.turned_deg)
    since = predicted + _wrap(spoke_rad - rest.spoke_rad - predicted, rest.pitch_rad)
    return rest.turned_deg + math.degrees(since)


class MeasureTurn(py_trees.behaviour.Behaviour):
    """The turn so far by perception once the hand is off the wheel; sets the restarted turn's angle
    to what remains of the mission's total. SUCCESS once measured (or, with no agreeing readings
    within MEASURE_TIMEOUT_S, on the checkpoint's turn, saying so)."""

    leaf_type = "measure_turn"

    def __init__(
        self,
        name: str,
        perception,
        clock: Callable[[], float],
        checkpoint: Checkpoint,
        total_deg: float,
        set_angle: Callable[[float], None],
    ):
        super().__init__(name)
        self._perception, self._clock, self._total, self._set_angle = perception, clock, total_deg, set_angle
        self._rest: TurnRest = checkpoint.turn_rest
        self._estimate_deg = checkpoint.turned_deg
        self.measured_deg: float | None = None
        self._readings: list[float] = []
        self._last_update = -math.inf
        self._t0 = 0.0

    def initialise(self) -> None:
        self._readings, self._t0 = [], self._clock()

    def update(self) -> Status:
        now = self._clock()
        est = self._perception.estimate(now)
        if est is not None and est.last_update_s > self._last_update:
            self._last_update = est.last_update_s
            self._readings.append(est.angle_rad)
        recent = self._readings[-REST_READINGS:]
        agree = len(recent) == REST_READINGS and all(
            abs(math.degrees(_wrap(a - recent[-1], self._rest.pitch_rad))) <= REST_SPREAD_DEG for a in recent
        )
        if agree:
            # the mean of the agreeing readings, each taken near the newest (they differ by under the pitch)
            spoke = recent[-1] + sum(_wrap(a - recent[-1], self._rest.pitch_rad) for a in recent) / len(recent)
            turned = turned_by_spoke(self._rest, self._estimate_deg, spoke)
            how = f"by perception's spoke angle ({len(recent)} readings at rest)"
        elif now - self._t0 >= MEASURE_TIMEOUT_S:
            turned, how = self._estimate_deg, "as the checkpoint had it (perception's spoke angle did not settle)"
        else:
            return Status.RUNNING
        self.measured_deg = turned
        left = max(MIN_TURN_DEG, self._total - turned)
        self._set_angle(left)
        self.feedback_message = f"turned {turned:.1f} deg so far {how}: {left:.1f} deg to go"
        return Status.SUCCESS


@dataclass(frozen=True)
class ResumePlan:
    """What a restarted executive builds from a checkpoint."""

    mission: Mission  # turn_valve's angle cut to the rest of the mission's total
    finished: dict[str, Status]  # the topmost finished nodes, by name: built inside a Replay
    checkpoint: Checkpoint
    stale: frozenset[str] = frozenset()  # blackboard keys not restored (see STALE_WHILE)
    let_go_first: frozenset[str] = frozenset()  # nodes built inside a LetGoFirst (see LET_GO_FIRST)
    totals: dict[str, float] = dataclasses.field(default_factory=dict)  # each turn's angle in the mission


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
    running = {name: n.kind for name, n in checkpoint.nodes.items() if n.status == "RUNNING"}
    stale = frozenset(key for key, kinds in STALE_WHILE.items() if set(running.values()) & set(kinds))
    let_go = frozenset(name for name, kind in running.items() if kind in LET_GO_FIRST)
    totals = {n.name: float(n.params["angle"]) for n in _leaves(mission.root) if n.leaf == TURN_LEAF}
    return ResumePlan(
        dataclasses.replace(mission, root=root), finished_nodes(checkpoint.nodes), checkpoint, stale, let_go, totals
    )


def _leaves(node: Node) -> Iterator[Node]:
    yield node
    for c in node.children:
        yield from _leaves(c)


def restore_blackboard(mission: Mission, plan: ResumePlan) -> None:
    """Put the checkpoint's blackboard values back (the keys the mission declares); a stale key is
    left unset."""
    client = py_trees.blackboard.Client(name="checkpoint")
    for key in mission.blackboard:
        client.register_key(key, access=Access.WRITE)
        if key in plan.stale or key not in plan.checkpoint.blackboard:
            client.unset(key)
        else:
            client.set(key, decode(plan.checkpoint.blackboard[key]))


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
        self._measures = [n for n in executive.root.iterate() if isinstance(n, MeasureTurn)]
        self._turn_rest = prior.turn_rest if prior is not None else None
        self._banked = 0.0  # turns of earlier starts of a turn node in this run
        self._live: dict[str, float] = {}
        self._seen = 0  # transitions already looked at

    def turned_deg(self) -> float:
        """The valve turn turn_valve measured so far, over every run of the mission."""
        for t in self._executive.history[self._seen :]:
            if t.new == "RUNNING" and t.node in self._live:  # the node started again: its skill counts anew
                self._banked += self._live.pop(t.node)
        self._seen = len(self._executive.history)
        # a restarted turn measured by perception: the turn before it is that measure
        base = next((m.measured_deg for m in self._measures if m.measured_deg is not None), self._prior_turned)
        for node in self._turns:
            live = getattr(node.skill, "turned_deg", None)
            if live is not None:
                self._live[node.name] = float(live)
            rest = getattr(node.skill, "rest_reading", None)
            if rest is not None:
                turned, spoke, pitch = rest
                self._turn_rest = TurnRest(turned_deg=base + self._banked + turned, spoke_rad=spoke, pitch_rad=pitch)
        return base + self._banked + sum(self._live.values())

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
            turn_rest=self._turn_rest,
            odometry=(stance.x, stance.y, stance.yaw),
            simulation=self._snapshot() if self._snapshot is not None else None,
        )
        self._writer.submit(checkpoint)

    def close(self, now_s: float | None = None) -> None:
        """A last checkpoint at `now_s` (if given), written before this returns."""
        if now_s is not None:
            self.step(now_s)
        self._writer.close()
