"""Runs a mission in the lock-step simulation: world, stack, tree, recording, result.json.

`run_mission` builds the world's session with the whole stack and the skills' services, builds the
mission's tree, adds the executive at the mission's tick rate and the views and the referee, and
runs until the tree ends, the robot falls, the budget is spent, the user interrupts (Ctrl-C or
SIGTERM) or a component fails: each of the last four is a safe stop (the tree halted, the robot
held standing for a moment so the recording shows it settle). It writes the recording and
`result.json` and returns the result, whatever failed.

A run is never lost: an exception escaping any component's step (perception, the supervisor, a
board, a view of the recording, the executive) is caught by the runner, which takes that
component off the schedule; the run then stops as above, its outcome `aborted` with the reason
naming the component and the error, and the traceback goes to `error.txt` in the run directory
(as do those of a skill that raised in the tree, and of anything failing while the result is
made or the recording closed). A failed supervisor leaves hubo-daemon holding its last hubo-ref.

Every tick of the tree is followed by the checkpoint (OUT/checkpoint.json, with a snapshot of the
simulation), so a run whose process is killed resumes with `RunOptions.resume` (`hubo-drc run
--resume OUT`): the bodies put back where they were, the robot's odometry and blackboard restored,
the finished nodes not run again and the turn cut to what remains; the valve's turn in the result
is judged from where the valve stood when the mission first began. The world's disturbances are
pushed at their mission time or when their node first starts (the executive's transitions say).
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

from executive.checkpoint import CHECKPOINT_FILE, SimSnapshot
from executive.checkpoint_resume import Checkpointer, ResumePlan, restore_blackboard
from executive.executive import Executive, Transition
from executive.mission import Mission, Node
from executive.recording import Recording
from executive.registry import Registry
from executive.result import RunResult
from executive.run_views import BalanceView, CameraView, ObstacleView, StateView, TreeView
from executive.sim_session import CONTROL_PERIOD_S, LOG_PERIOD_S, SimSession
from executive.tree import BuildContext, build_tree
from lowlevel.messages import HUBO_STATE, read_state
from sim_worlds.lockstep import ORDER_EXECUTIVE, ORDER_OBSERVER, Component, ComponentFailure, LockstepRunner
from sim_worlds.physics import DisturbanceSchedule
from sim_worlds.referee import Referee
from sim_worlds.world_file import World
from motion.footsteps import Stance
from motion.odometry import stance_pose
from skills.context import SkillContext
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
    resume: ResumePlan | None = None  # resume from a checkpoint (executive.checkpoint_resume)
    checkpoint: bool = True  # write out_dir/checkpoint.json after every tick (needs the mission's file)
    #: more views of the run in its recording: each makes a component (stepped every `period_s`
    #: after the physics, as the other views are) from the recording and the skills' context
    views: tuple[Callable[[Recording, SkillContext], tuple[Component, float]], ...] = ()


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
        self.bus = {
            name: {
                "frames_sent": int(bus[i]["frames_sent"]),
                "frames_dropped": int(bus[i]["frames_dropped"]),
                "frames_corrupt": int(bus[i]["frames_corrupt"]),
            }
            for i, name in enumerate(("lower", "upper"))
        }

    def bus_figures(self, daemon) -> dict:
        """Per bus: frames on the wire, dropped, corrupted and lost (both: every frame that did not
        arrive whole), utilisation; and the replies hubo-daemon waited for in vain, by board."""
        out: dict = {}
        for i, name in enumerate(("lower", "upper")):
            u = np.array(self.util[i]) if self.util[i] else np.zeros(1)
            counts = self.bus.get(name, {})
            out[name] = {
                **counts,
                "frames_lost": counts.get("frames_dropped", 0) + counts.get("frames_corrupt", 0),
                "utilisation_mean_pct": round(100 * float(u.mean()), 1),
                "utilisation_max_pct": round(100 * float(u.max()), 1),
            }
        health = daemon.health.items() if daemon is not None else ()
        out["lost_replies"] = {f"0x{n:02X}": h.lost_replies for n, h in health if h.lost_replies}
        return out


def skill_spans(executive: Executive, registry: Registry, end_s: float) -> list[tuple[str, float, float]]:
    """(skill kind, start, end) of every run of a skill's node, on the referee's clock (the
    executive's history says when each node ran, in mission time; after a restart the two differ)."""
    started: dict[str, float] = {}
    spans = []
    for t in executive.history:
        if t.new == "RUNNING":
            started.setdefault(t.node, t.time_s)
        elif t.new in ("SUCCESS", "FAILURE") or t.node in started:
            # straight from INVALID: it ended on its first tick
            spans.append((t.node, started.pop(t.node, t.time_s), t.time_s))
    spans += [(node, t0, end_s) for node, t0 in started.items()]
    shift = executive.mission_time(0.0)
    out = []
    for node, t0, t1 in spans:
        t0, t1 = max(0.0, t0 - shift), t1 - shift
        kind = executive.nodes[node].kind
        spec = registry.get(kind)
        if t1 >= t0 and spec is not None and spec.kind == "skill":
            out.append((kind, t0, t1))
    return out


def cop_margin_by_skill(referee: Referee, spans: list[tuple[str, float, float]]) -> dict[str, float]:
    """The referee's least CoP margin (m) while each skill ran, by skill name, over all its runs."""
    least: dict[str, float] = {}
    for kind, t0, t1 in spans:
        margin = referee.min_cop_margin_between(t0, t1)
        if margin is not None:
            least[kind] = round(min(least.get(kind, math.inf), margin), 4)
    return dict(sorted(least.items()))


def torque_limit_cycles_by_skill(referee: Referee, spans: list[tuple[str, float, float]]) -> dict[str, int]:
    """The cycles with an actuator at its force limit while each skill ran, by skill name."""
    cycles: dict[str, int] = {}
    for kind, t0, t1 in spans:
        cycles[kind] = cycles.get(kind, 0) + referee.torque_limit_cycles_between(t0, t1)
    return dict(sorted(cycles.items()))


def run_mission(
    mission: Mission,
    registry: Registry,
    world: World,
    world_source: str,
    options: RunOptions,
    progress: Callable[[float], None] | None = None,
) -> RunResult:
    out = options.out_dir
    out.mkdir(parents=True, exist_ok=True)
    rrd = options.rrd or out / "recording.rrd"
    with _stop_signals() as stop:  # from before the world is built: a signal then still leaves a result
        recording = Recording(rrd, spawn=options.spawn)
        session = SimSession(world, recording, contain_failures=True)
        runner = session.runner
        wall0 = time.monotonic()
        try:
            result = _execute(mission, registry, session, world_source, rrd, progress, stop, options)
        except Exception as err:  # the run's own wiring or reporting failed: still a result
            runner.failures.append(ComponentFailure.of("mission run", runner.now_s, err))
            failure = runner.failures[0]
            result = RunResult(
                outcome="aborted",
                reason=failure.reason,
                fell=session.falls.fell,
                sim_time_s=round(runner.now_s, 3),
                wall_time_s=round(time.monotonic() - wall0, 2),
                mission=mission.name,
                world=world_source,
                seed=world.seed,
                recording=str(rrd),
                extra={"interrupted": stop.received is not None},
            )
        session.close()  # each part even if one fails; what fails joins runner.failures
    failures = runner.failures
    if failures:
        if result.outcome != "aborted":  # an aborted run's reason already names what stopped it
            result.outcome, result.reason = "aborted", failures[0].reason
        result.extra["failures"] = [
            {"component": f.component, "time_s": round(f.time_s, 3), "error": f.error} for f in failures
        ]
        (out / "error.txt").write_text("\n".join(f"{f.reason}\n{f.traceback}" for f in failures))
        result.extra["error_file"] = str(out / "error.txt")
    result.write(out / "result.json")
    return result


def _execute(
    mission: Mission,
    registry: Registry,
    session: SimSession,
    world_source: str,
    rrd: Path,
    progress: Callable[[float], None] | None,
    stop: _Signals,
    options: RunOptions,
) -> RunResult:
    recording, world = session.recording, session.world
    plan = options.resume
    prior = plan.checkpoint if plan is not None else None
    if prior is not None and prior.simulation is not None:
        session.physics.restore(prior.simulation.state)  # before the boards and the daemon read it

    def log(level: str, message: str) -> None:
        try:
            recording.event(session.runner.now_s, message, level=level)
        except Exception as err:  # a recorder that fails must not take the skill that logs with it
            if not any(f.component == "recording" for f in session.runner.failures):
                session.runner.failures.append(ComponentFailure.of("recording", session.runner.now_s, err))

    ctx = session.attach_skills(log=log)
    clock = ctx.clock
    if prior is not None:
        restore_blackboard(mission, plan)
        if prior.odometry is not None:
            ctx.odometry.set_stance(Stance(*prior.odometry))
    root = build_tree(mission, registry, BuildContext(clock=clock, services={"skills": ctx}), plan)
    tree_view = TreeView(recording, root)
    runner = session.runner
    pushes = DisturbanceSchedule(session.physics, list(world.disturbances), prior.spent_s if prior else 0.0)
    for t in prior.history if prior is not None else ():
        if t["new"] == "RUNNING":
            pushes.forget(t["node"])

    def on_transition(t: Transition) -> None:
        tree_view.on_transition(t)
        if t.new == "RUNNING":
            pushes.node_started(t.node, runner.now_s)

    executive = Executive(root, mission.budget_s, clock, on_transition=on_transition, prior=prior)
    referee = Referee(session.physics)
    figures = _Figures(session)
    runner.add(executive, 1.0 / mission.tick_hz, ORDER_EXECUTIVE + 1)
    angle0 = session.valve_angle_deg()
    if prior is not None and prior.simulation is not None:
        angle0 = prior.simulation.valve_angle0_deg
    mission_file = Path(mission.source)
    checkpointer = None
    if options.checkpoint and mission_file.is_file():
        checkpointer = Checkpointer(
            options.out_dir / CHECKPOINT_FILE,
            mission,
            mission_file,
            world.model_dump(mode="json"),
            world_source,
            executive,
            ctx.odometry,
            prior,
            lambda: SimSnapshot(state=session.physics.snapshot(), valve_angle0_deg=angle0),
        )
        runner.add(checkpointer, 1.0 / mission.tick_hz, ORDER_EXECUTIVE + 2)
    runner.add(referee, CONTROL_PERIOD_S, ORDER_OBSERVER)
    runner.add(figures, CONTROL_PERIOD_S, ORDER_OBSERVER)
    runner.add(CameraView(recording, ctx.perception), ctx.perception.period_s, ORDER_OBSERVER)
    start = world.robot.start  # where the odometry frame's origin is in the world (the spawn stance)
    runner.add(
        ObstacleView(
            recording, ctx.perception, stance_pose(Stance(start.x, start.y, math.radians(start.yaw_deg))).homogeneous
        ),
        OBSTACLE_LOG_PERIOD_S,
        ORDER_OBSERVER,
    )
    runner.add(BalanceView(recording, referee, session.supervisor), LOG_PERIOD_S, ORDER_OBSERVER)
    runner.add(StateView(recording, session.namespace, session.supervisor), LOG_PERIOD_S, ORDER_OBSERVER)
    for make_view in options.views:
        view, period_s = make_view(recording, ctx)
        runner.add(view, period_s, ORDER_OBSERVER)
    recording.event(
        0.0,
        f"mission {mission.name!r} in world {world.name!r} ({world_source}), "
        f"budget {mission.budget_s:g} s, {mission.tick_hz:g} Hz",
    )
    wall0 = time.monotonic()
    limit = mission.budget_s + 2.0 * HOLD_AFTER_STOP_S
    if stop.received is None:
        runner.run(
            limit,
            should_stop=lambda: executive.done or session.falls.fell or stop.received is not None,
            on_tick=_progress_hook(progress),
        )
    now = runner.now_s
    fall = session.falls.fall
    failed = runner.failures[0] if runner.failures else None
    if failed is not None:
        why = failed.reason
    elif stop.received is not None:
        why = f"interrupted ({stop.received})"
    elif fall is not None:
        why = f"fell at {fall.time_s:.2f} s: {fall.reason}"
    else:
        why = f"the mission's budget of {mission.budget_s:g} s is spent"
    if not executive.done or failed is not None:
        try:
            executive.stop(why, now)  # the tree halted: every running skill halts and leaves the robot safe
        except Exception as err:
            runner.failures.append(ComponentFailure.of("executive", now, err))
    _hold(runner, session)
    interrupted = stop.received is not None
    if checkpointer is not None:
        # the run ended (its outcome follows): the checkpoint says so, and no resume runs it again;
        # an interrupted run keeps its last tick's checkpoint, to be resumed
        ended = not interrupted and runner.is_scheduled(checkpointer)
        try:
            checkpointer.close(runner.now_s if ended else None)
        except Exception as err:
            runner.failures.append(ComponentFailure.of(checkpointer.name, runner.now_s, err))
    tree_error = executive.tree_error
    if tree_error is not None:
        runner.failures.append(
            ComponentFailure(tree_error.node, executive.result.end_s, tree_error.error, tree_error.traceback)
        )
    wall = time.monotonic() - wall0
    fall = session.falls.fall
    outcome, reason = executive.result.outcome, executive.result.reason
    if runner.failures and not (outcome == "aborted" and tree_error is not None):
        outcome, reason = "aborted", runner.failures[0].reason
    if fall is not None and outcome == "success":
        outcome, reason = "failure", f"fell at {fall.time_s:.2f} s after the mission ended: {fall.reason}"
    log("INFO" if outcome == "success" else "ERROR", f"{outcome}: {reason}")
    angle1 = session.valve_angle_deg()
    requested = requested_turn_deg(mission.root)
    sup = session.supervisor
    throw = referee.throw_figures(world.robot.start.yaw_deg)
    spans = skill_spans(executive, registry, now)
    result = RunResult(
        outcome=outcome,
        reason=reason,
        fell=fall is not None,
        sim_time_s=round(runner.now_s, 3),
        wall_time_s=round(wall, 2),
        mission=mission.name,
        world=world_source,
        seed=world.seed,
        fall={"time_s": fall.time_s, "reason": fall.reason} if fall else None,
        realtime_factor=round(runner.now_s / wall, 2) if wall > 0 else 0.0,
        valve_angle_deg=None if angle1 is None else round(angle1, 2),
        max_tilt_deg=round(session.falls.max_tilt_seen_deg, 3),
        min_pelvis_height_m=round(session.falls.min_pelvis_height_seen_m, 4),
        recording=str(rrd),
        extra={
            "valve": {
                "requested_deg": requested,
                "turned_deg": None if angle0 is None else round(angle1 - angle0, 2),
                "error_deg": None
                if angle0 is None or requested is None
                else round(abs(angle1 - angle0) - requested, 2),
            },
            "supervisor": {
                "refusals": figures.refusals,
                "shaped": figures.shaped,
                "vetoed_references": sup.stats.vetoed_references,
                "last_refusals": figures.last_refusals,
                "faults": sup.stats.faults,
                "last_fault": sup.stats.last_fault,
                "self_collision_refusals": figures.refusals.get(Guarantee.SELF_COLLISION.name.lower(), 0),
                "torque_refusals": figures.refusals.get(Guarantee.TORQUE.name.lower(), 0),
            },
            "referee": {
                **referee.figures(),
                "min_cop_margin_by_skill_m": cop_margin_by_skill(referee, spans),
                "torque_limit_cycles_by_skill": torque_limit_cycles_by_skill(referee, spans),
            },
            "bus": figures.bus_figures(session.low_level.daemon if session.low_level is not None else None),
            **({"throw": throw} if throw is not None else {}),
            "nodes": executive.node_report(),
            "attempts": executive.attempts(),
            "history": executive.history_json(),
            "interrupted": interrupted,
            "disturbances": pushes.applied,
            "resumed": None
            if prior is None
            else {
                "starts": prior.starts + 1,
                "spent_before_s": round(prior.spent_s, 3),
                "turned_before_deg": prior.turned_deg,
            },
        },
    )
    return result


def _hold(runner: LockstepRunner, session: SimSession) -> None:
    """Run on for the hold period (what has not failed keeps stepping: the supervisor or, failing
    it, hubo-daemon holds the robot), unless it fell or the physics itself failed."""
    end = runner.now_s + HOLD_AFTER_STOP_S
    while (
        runner.now_s < end - 0.5 * runner.base_period_s
        and not session.falls.fell
        and runner.is_scheduled(session.physics)
    ):
        runner.run(end - runner.now_s, should_stop=lambda: session.falls.fell)


class _Signals:
    """Which stop signal arrived ("Ctrl-C" or "SIGTERM"), or None."""

    def __init__(self) -> None:
        self.received: str | None = None


@contextlib.contextmanager
def _stop_signals() -> Iterator[_Signals]:
    """SIGINT (Ctrl-C) and SIGTERM set a flag the run checks between ticks, so a stop never lands
    inside a component's step, and a second signal during the safe stop does not cut it short."""
    flag = _Signals()
    if threading.current_thread() is not threading.main_thread():
        yield flag
        return
    names = {signal.SIGINT: "Ctrl-C", signal.SIGTERM: "SIGTERM"}

    def received(signum: int, _frame) -> None:
        flag.received = flag.received or names[signal.Signals(signum)]

    previous = {sig: signal.signal(sig, received) for sig in names}
    try:
        yield flag
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _progress_hook(progress: Callable[[float], None] | None) -> Callable[[float], None] | None:
    if progress is None:
        return None
    next_report = [1.0]

    def on_tick(now: float) -> None:
        if now >= next_report[0]:
            next_report[0] += 1.0
            progress(now)

    return on_tick
