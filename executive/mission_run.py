"""Runs a mission in the lock-step simulation: world, stack, tree, recording, result.json.

`run_mission` builds the world's session with the whole stack and the skills' services, builds the
mission's tree, adds the executive at the mission's tick rate and the views and the referee, and
runs until the tree ends, the robot falls, the budget is spent or the user interrupts (Ctrl-C):
each of the last three is a safe stop (the tree halted, the robot held standing for a moment so
the recording shows it settle). It writes the recording and `result.json` and returns the result.
It wires and reports; the executive ticks and the skills act.
"""
from __future__ import annotations

import contextlib
import math
import signal
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from executive.executive import Executive
from executive.mission import Mission, Node
from executive.recording import Recording
from executive.registry import Registry
from executive.result import RunResult
from executive.run_views import BalanceView, CameraView, ObstacleView, StateView, TreeView
from executive.sim_session import CONTROL_PERIOD_S, LOG_PERIOD_S, SimSession, terminal_progress
from executive.tree import BuildContext, build_tree
from lowlevel.messages import HUBO_STATE, read_state
from sim_worlds.lockstep import ORDER_EXECUTIVE, ORDER_OBSERVER
from sim_worlds.referee import Referee
from sim_worlds.world_file import World
from motion.footsteps import Stance
from motion.odometry import stance_pose
from supervisor.answer_log import AnswerLog
from supervisor.requests import Guarantee, Verdict

OBSTACLE_LOG_PERIOD_S = 1.0  # the obstacle map grows slowly: re-logged at most once a second
HOLD_AFTER_STOP_S = 1.0  # after a safe stop: the supervisor holds; the recording shows the robot settle
_TURN_LEAVES = ("turn_valve", "push_lever")


@dataclass(frozen=True)
class RunOptions:
    out_dir: Path
    rrd: Path | None = None  # default out_dir/recording.rrd
    spawn: bool = False


def requested_turn_deg(node: Node) -> float | None:
    """The angle the mission asks the valve to be turned (its first turning leaf's `angle`)."""
    if node.leaf in _TURN_LEAVES and "angle" in node.params:
        return float(node.params["angle"])
    for child in node.children:
        found = requested_turn_deg(child)
        if found is not None:
            return found
    return None


class _Figures:
    """Counts of what the supervisor said and what the bus did, over the run."""

    name = "run_figures"

    def __init__(self, session: SimSession):
        self._answers = AnswerLog(session.namespace)
        self._state = session.namespace.open(HUBO_STATE)
        self.refusals: dict[str, int] = {}
        self.last_refusals: list[str] = []
        self.shaped = 0
        self.util: list[list[float]] = [[], []]
        self._sent0: np.ndarray | None = None
        self.bus = {}

    def step(self, now_s: float) -> None:
        for a in self._answers.new():
            if a.verdict is Verdict.REFUSED:
                key = a.guarantee.name.lower()
                self.refusals[key] = self.refusals.get(key, 0) + 1
                self.last_refusals = (self.last_refusals + [f"{now_s:.2f} s {a.requester}: {a}"])[-10:]
            elif a.verdict is Verdict.SHAPED:
                self.shaped += 1
        state = read_state(self._state)
        if state is None:
            return
        bus = state["bus"]
        for i in range(2):
            self.util[i].append(float(bus[i]["utilisation"]))
        self.bus = {name: {"frames_sent": int(bus[i]["frames_sent"]), "frames_dropped": int(bus[i]["frames_dropped"]),
                           "frames_corrupt": int(bus[i]["frames_corrupt"])} for i, name in enumerate(("lower", "upper"))}

    def bus_figures(self) -> dict:
        out = {}
        for i, name in enumerate(("lower", "upper")):
            u = np.array(self.util[i]) if self.util[i] else np.zeros(1)
            out[name] = {**self.bus.get(name, {}), "utilisation_mean_pct": round(100 * float(u.mean()), 1),
                         "utilisation_max_pct": round(100 * float(u.max()), 1)}
        return out


def cop_margin_by_skill(referee: Referee, executive: Executive, registry: Registry, end_s: float) -> dict[str, float]:
    """The referee's least CoP margin (m) while each skill ran, by skill name, over all its runs
    (the executive's history says when each skill's node ran)."""
    least: dict[str, float] = {}
    started: dict[str, float] = {}
    spans = []
    for t in executive.history:
        if t.new == "RUNNING":
            started.setdefault(t.node, t.time_s)
        elif t.new in ("SUCCESS", "FAILURE") or t.node in started:
            # straight from INVALID: it ended on its first tick
            spans.append((t.node, started.pop(t.node, t.time_s), t.time_s))
    spans += [(node, t0, end_s) for node, t0 in started.items()]
    for node, t0, t1 in spans:
        kind = executive.nodes[node].kind
        spec = registry.get(kind)
        margin = referee.min_cop_margin_between(t0, t1) if spec is not None and spec.kind == "skill" else None
        if margin is not None:
            least[kind] = round(min(least.get(kind, math.inf), margin), 4)
    return dict(sorted(least.items()))


def run_mission(mission: Mission, registry: Registry, world: World, world_source: str, options: RunOptions,
                progress: Callable[[float], None] | None = None) -> RunResult:
    out = options.out_dir
    out.mkdir(parents=True, exist_ok=True)
    rrd = options.rrd or out / "recording.rrd"
    recording = Recording(rrd, spawn=options.spawn)
    session = SimSession(world, recording)
    try:
        result = _execute(mission, registry, session, world_source, rrd, progress)
    finally:
        session.close()
    result.write(out / "result.json")
    return result


def _execute(mission: Mission, registry: Registry, session: SimSession, world_source: str, rrd: Path,
             progress: Callable[[float], None] | None) -> RunResult:
    recording, world = session.recording, session.world

    def log(level: str, message: str) -> None:
        recording.event(session.runner.now_s, message, level=level)

    ctx = session.attach_skills(log=log)
    clock = ctx.clock
    root = build_tree(mission, registry, BuildContext(clock=clock, services={"skills": ctx}))
    tree_view = TreeView(recording, root)
    executive = Executive(root, mission.budget_s, clock, on_transition=tree_view.on_transition)
    referee = Referee(session.physics)
    figures = _Figures(session)
    runner = session.runner
    runner.add(executive, 1.0 / mission.tick_hz, ORDER_EXECUTIVE + 1)
    runner.add(referee, CONTROL_PERIOD_S, ORDER_OBSERVER)
    runner.add(figures, CONTROL_PERIOD_S, ORDER_OBSERVER)
    runner.add(CameraView(recording, ctx.perception), ctx.perception.period_s, ORDER_OBSERVER)
    start = world.robot.start  # where the odometry frame's origin is in the world (the spawn stance)
    runner.add(ObstacleView(recording, ctx.perception,
                            stance_pose(Stance(start.x, start.y, math.radians(start.yaw_deg))).homogeneous),
               OBSTACLE_LOG_PERIOD_S, ORDER_OBSERVER)
    runner.add(BalanceView(recording, referee, session.supervisor), LOG_PERIOD_S, ORDER_OBSERVER)
    runner.add(StateView(recording, session.namespace, session.supervisor), LOG_PERIOD_S, ORDER_OBSERVER)
    angle0 = session.valve_angle_deg()
    recording.event(0.0, f"mission {mission.name!r} in world {world.name!r} ({world_source}), "
                         f"budget {mission.budget_s:g} s, {mission.tick_hz:g} Hz")
    wall0 = time.monotonic()
    limit = mission.budget_s + 2.0 * HOLD_AFTER_STOP_S
    with _interrupt_flag() as interrupted:
        runner.run(limit, should_stop=lambda: executive.done or session.falls.fell or interrupted.is_set(),
                   on_tick=_progress_hook(progress))
    interrupted = interrupted.is_set()
    now = runner.now_s
    fall = session.falls.fall
    if not executive.done:
        why = ("interrupted (Ctrl-C)" if interrupted else f"fell at {fall.time_s:.2f} s: {fall.reason}" if fall
               else f"the mission's budget of {mission.budget_s:g} s is spent")
        executive.stop(why, now)
    if not session.falls.fell:
        runner.run(HOLD_AFTER_STOP_S, should_stop=lambda: session.falls.fell)
    wall = time.monotonic() - wall0
    fall = session.falls.fall
    outcome, reason = executive.result.outcome, executive.result.reason
    if fall is not None and outcome == "success":
        outcome, reason = "failure", f"fell at {fall.time_s:.2f} s after the mission ended: {fall.reason}"
    recording.event(runner.now_s, f"{outcome}: {reason}", level="INFO" if outcome == "success" else "ERROR")
    angle1 = session.valve_angle_deg()
    requested = requested_turn_deg(mission.root)
    sup = session.supervisor
    result = RunResult(
        outcome=outcome, reason=reason, fell=fall is not None, sim_time_s=round(runner.now_s, 3),
        wall_time_s=round(wall, 2), mission=mission.name, world=world_source, seed=world.seed,
        fall={"time_s": fall.time_s, "reason": fall.reason} if fall else None,
        realtime_factor=round(runner.now_s / wall, 2) if wall > 0 else 0.0,
        valve_angle_deg=None if angle1 is None else round(angle1, 2),
        max_tilt_deg=round(session.falls.max_tilt_seen_deg, 3),
        min_pelvis_height_m=round(session.falls.min_pelvis_height_seen_m, 4),
        recording=str(rrd),
        extra={
            "valve": {"requested_deg": requested,
                      "turned_deg": None if angle0 is None else round(angle1 - angle0, 2),
                      "error_deg": None if angle0 is None or requested is None
                      else round(abs(angle1 - angle0) - requested, 2)},
            "supervisor": {"refusals": figures.refusals, "shaped": figures.shaped,
                           "vetoed_references": sup.stats.vetoed_references, "last_refusals": figures.last_refusals,
                           "self_collision_refusals": figures.refusals.get(Guarantee.SELF_COLLISION.name.lower(), 0),
                           "torque_refusals": figures.refusals.get(Guarantee.TORQUE.name.lower(), 0)},
            "referee": {**referee.figures(),
                        "min_cop_margin_by_skill_m": cop_margin_by_skill(referee, executive, registry, now)},
            "bus": figures.bus_figures(),
            "nodes": executive.node_report(),
            "attempts": executive.attempts(),
            "history": executive.history_json(),
            "interrupted": interrupted,
        },
    )
    return result


@contextlib.contextmanager
def _interrupt_flag() -> Iterator[threading.Event]:
    """Ctrl-C sets a flag the run checks between ticks, so a stop never lands inside a component's step."""
    flag = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return
    previous = signal.signal(signal.SIGINT, lambda *_: flag.set())
    try:
        yield flag
    finally:
        signal.signal(signal.SIGINT, previous)


def _progress_hook(progress: Callable[[float], None] | None) -> Callable[[float], None] | None:
    if progress is None:
        return None
    next_report = [1.0]

    def on_tick(now: float) -> None:
        if now >= next_report[0]:
            next_report[0] += 1.0
            progress(now)

    return on_tick


