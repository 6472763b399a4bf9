"""Walking: the pattern generator planned alone (fast), and walking the simulated robot in MuJoCo.

In simulation a test harness stands in for the supervisor (the controller alone): every 5 ms it
feeds the WalkingController the newest hubo-state and writes its 12 leg targets to hubo-ref (mode
REF, the rest of the body at HOME_POSTURE). Ground truth (where the feet really are, the centre
of pressure from the contact forces) comes from the physics and is used only to judge the walk.
Walks through the supervisor (forward, turning in place, retargeted) are tests/test_walker.py's;
here the controller is planned alone; `benchmarks/bench_walking.py` walks the controller alone through every
scenario (2 m forward, sideways, 90 deg in place, retarget, stop) and reports its figures.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
import pytest

from executive.pytest_plugin import true_stance
from executive.sim_session import SimSession
from lowlevel.joints import HOME_POSTURE, JOINT_SLOTS
from lowlevel.messages import HUBO_REF_DTYPE, HUBO_STATE_DTYPE, REF, to_bytes
from sim_worlds.lockstep import ORDER_OBSERVER, ORDER_SUPERVISOR
from lowlevel.messages import read_state
from sim_worlds.referee import Referee
from sim_worlds.robot_stack import CONTROL_PERIOD_S
from sim_worlds.scene import ROBOT_MJCF
from sim_worlds.world_file import world_from_text
from motion.footsteps import Stance, feet_of, stance_of, wrap_angle
from motion.walking import LEG_JOINT_NAMES, WalkingController
from motion.walking_types import WalkingConfig, WalkingOutput, WalkStatus
from supervisor.robot_model import RobotModel, polygon_margin

#: The daemon holds the measured posture for its first 0.8 s; the walk begins once it listens.
START_AFTER_S = 1.0


# --- the harness: the supervisor's stand-in and the referee -------------------------------------------


class SupervisorStandIn:
    """Writes hubo-ref every cycle: the walking controller's leg targets, HOME for the rest.

    It also keeps what the supervisor's ZMP guard would check: how far inside the planned support
    polygon the planned ZMP and the foot-sensor ZMP stay.
    """

    name = "walking_harness"

    def __init__(self, session: SimSession, controller: WalkingController):
        self.controller = controller
        self._ref = session.low_level.channels.ref
        self._state = session.low_level.open_channels().state
        self._msg = np.zeros((), HUBO_REF_DTYPE)
        for joint, value in HOME_POSTURE.items():
            self._msg["ref"][JOINT_SLOTS[joint]] = value
        self._msg["mode"][:] = REF
        self.last: WalkingOutput | None = None
        self.min_planned_zmp_margin_m = math.inf
        self.min_sensed_zmp_margin_m = math.inf
        self.controller_wall_s = 0.0  # time spent in the controller (for the benchmark)
        self.cycles = 0

    def step(self, now_s: float) -> None:
        state = read_state(self._state)
        if state is not None and now_s >= START_AFTER_S:
            t0 = time.perf_counter()
            out = self.controller.step(now_s, state)
            self.controller_wall_s += time.perf_counter() - t0
            self.cycles += 1
            for joint, value in out.joints.items():
                self._msg["ref"][JOINT_SLOTS[joint]] = value
            poly = out.support_polygon
            self.min_planned_zmp_margin_m = min(self.min_planned_zmp_margin_m, polygon_margin(poly, out.planned_zmp))
            if out.measured_zmp is not None:
                self.min_sensed_zmp_margin_m = min(self.min_sensed_zmp_margin_m, polygon_margin(poly, out.measured_zmp))
            self.last = out
        self._msg["seq"] += 1
        self._msg["time"] = now_s
        self._ref.put(to_bytes(self._msg))


@dataclass
class WalkResult:
    fell: bool
    fall: str
    start: Stance
    target: Stance
    reached: Stance  # true stance at the end
    dead_reckoned: Stance
    walk_time_s: float  # from the request to STOPPED
    steps: int
    min_cop_margin_m: float
    min_planned_zmp_margin_m: float
    min_sensed_zmp_margin_m: float
    wall_s: float
    controller_wall_s: float
    controller_cycles: int
    events: list[str] = field(default_factory=list)

    @property
    def position_error_m(self) -> float:
        return math.hypot(self.reached.x - self.target.x, self.reached.y - self.target.y)

    @property
    def yaw_error_deg(self) -> float:
        return math.degrees(abs(wrap_angle(self.reached.yaw - self.target.yaw)))

    @property
    def distance_m(self) -> float:
        return math.hypot(self.reached.x - self.start.x, self.reached.y - self.start.y)

    @property
    def speed_m_s(self) -> float:
        return self.distance_m / self.walk_time_s

    @property
    def turn_rate_deg_s(self) -> float:
        return math.degrees(abs(wrap_angle(self.reached.yaw - self.start.yaw))) / self.walk_time_s


def walk(
    target_of,
    *,
    retarget: tuple[float, object] | None = None,
    stop_after_s: float | None = None,
    max_s: float = 40.0,
    config: WalkingConfig = WalkingConfig(),
) -> WalkResult:
    """Walk the simulated robot: `target_of(start)` gives the target from the true start stance.

    `retarget = (after_s, target_of)` changes the target that long after the start; `stop_after_s`
    asks to stop then. Runs until the walk reports STOPPED, the robot falls, or `max_s`.
    """
    wall0 = time.monotonic()
    session = SimSession(world_from_text("valve: null\n"))
    try:
        session.attach_low_level()
        robot = RobotModel(ROBOT_MJCF)
        start = true_stance(session.physics.data, config.limits)
        controller = WalkingController(robot, config, start)
        harness = SupervisorStandIn(session, controller)
        referee = Referee(session.physics)
        session.runner.add(harness, CONTROL_PERIOD_S, ORDER_SUPERVISOR)
        session.runner.add(referee, CONTROL_PERIOD_S, ORDER_OBSERVER)
        session.run(START_AFTER_S + CONTROL_PERIOD_S)
        target = target_of(start)
        controller.start(target)
        t_start = session.runner.now_s
        events = [f"{t_start:.2f} s start -> {target}"]
        pending = [(t_start + retarget[0], "retarget", retarget[1])] if retarget else []
        if stop_after_s is not None:
            pending.append((t_start + stop_after_s, "stop", None))
        while session.runner.now_s < t_start + max_s and controller.status is not WalkStatus.STOPPED:
            due = [p for p in pending if p[0] <= session.runner.now_s + 1e-9]
            for p in due:
                pending.remove(p)
                if p[1] == "retarget":
                    target = p[2](start)
                    controller.retarget(target)
                else:
                    controller.stop()
                events.append(f"{session.runner.now_s:.2f} s {p[1]} at step {controller.current_step()}")
            step = min([0.5] + [p[0] - session.runner.now_s for p in pending])
            session.run(max(step, CONTROL_PERIOD_S))
            if session.falls.fell:
                break
        if stop_after_s is not None:
            target = controller.target
        fall = session.falls.fall
        return WalkResult(
            fell=fall is not None,
            fall="" if fall is None else f"{fall.time_s:.2f} s: {fall.reason}",
            start=start,
            target=target,
            reached=true_stance(session.physics.data, config.limits),
            dead_reckoned=controller.stance(),
            walk_time_s=session.runner.now_s - t_start,
            steps=len(controller.steps),
            min_cop_margin_m=referee.min_cop_margin_m,
            min_planned_zmp_margin_m=harness.min_planned_zmp_margin_m,
            min_sensed_zmp_margin_m=harness.min_sensed_zmp_margin_m,
            wall_s=time.monotonic() - wall0,
            controller_wall_s=harness.controller_wall_s,
            controller_cycles=harness.cycles,
            events=events,
        )
    finally:
        session.close()


def ahead(dx: float, dy: float = 0.0, dyaw_deg: float = 0.0):
    """A target relative to the start stance."""
    return lambda start: start.compose(dx, dy, math.radians(dyaw_deg))


# --- the pattern generator alone: a kinematic walk on a robot that tracks perfectly -------------------


def standing_state() -> np.ndarray:
    state = np.zeros((), HUBO_STATE_DTYPE)
    for joint, value in HOME_POSTURE.items():
        state["joint"]["pos"][JOINT_SLOTS[joint]] = value
    return state


class DryWalk:
    """The controller stepped at 200 Hz against a robot standing in HOME (it reads joints once, at the start)."""

    def __init__(self, robot: RobotModel, config: WalkingConfig = WalkingConfig()):
        self.controller = WalkingController(robot, config, Stance(0.0, 0.0, 0.0))
        self.state = standing_state()
        self.now = 0.0
        self.outputs: list[WalkingOutput] = [self.controller.step(self.now, self.state)]

    def run(self, duration_s: float, until_stopped: bool = False) -> None:
        for _ in range(int(round(duration_s / CONTROL_PERIOD_S))):
            self.now += CONTROL_PERIOD_S
            self.outputs.append(self.controller.step(self.now, self.state))
            if until_stopped and self.controller.status is WalkStatus.STOPPED:
                return


def squared_up(controller: WalkingController) -> bool:
    """The feet side by side at the nominal width, same heading."""
    limits = controller.config.limits
    feet = {st.footstep.side: st.footstep for st in controller.steps}
    if set(feet) != {"right", "left"}:
        return False
    right, left = feet_of(stance_of(feet["right"], feet["left"], limits), limits)
    return all(math.hypot(a.x - b.x, a.y - b.y) < 1e-6 for a, b in ((right, feet["right"]), (left, feet["left"])))


@pytest.mark.parametrize("dx, dy, dyaw_deg", [(0.6, 0.0, 0.0), (0.0, 0.12, 0.0), (0.0, 0.0, -60.0), (-0.2, 0.0, 25.0)])
def test_a_planned_walk_reaches_the_target_with_the_zmp_inside_the_feet(robot, dx, dy, dyaw_deg):
    dry = DryWalk(robot)
    target = Stance(dx, dy, math.radians(dyaw_deg))
    dry.controller.start(target)
    dry.run(30.0, until_stopped=True)
    c = dry.controller
    assert c.status is WalkStatus.STOPPED
    reached = c.stance()
    assert math.hypot(reached.x - dx, reached.y - dy) < 1e-6 and abs(wrap_angle(reached.yaw - target.yaw)) < 1e-6
    # What the supervisor's ZMP guard will check: planned ZMP 1 cm inside the planned support.
    margins = [polygon_margin(o.support_polygon, o.planned_zmp) for o in dry.outputs]
    assert min(margins) > 0.01
    for o in dry.outputs:
        for name, value in o.joints.items():
            j = robot.joints[name]
            assert j.lower <= value <= j.upper, f"{name} = {value:.3f} at {o.time_s:.2f} s"
    durations = {round(st.end_s - st.start_s, 6) for st in c.steps[1:]}
    assert durations == {1.0}  # Hubo2+'s pace: 0.2 s double + 0.8 s single support


def multibody_zmp_error(robot: RobotModel, dry: DryWalk) -> np.ndarray:
    """|ZMP of the planned whole-body motion - ZMP reference| per sample (Pinocchio centroidal dynamics)."""
    model, data = robot.model, robot.model.createData()
    upper = {n: v for n, v in HOME_POSTURE.items() if n not in LEG_JOINT_NAMES}
    qs = [
        robot.configuration({**upper, **o.joints}, o.pelvis.translation, pin.Quaternion(o.pelvis.rotation).coeffs())
        for o in dry.outputs
    ]
    dt, weight = CONTROL_PERIOD_S, robot.mass() * 9.81
    errors = []
    for k in range(1, len(qs) - 1):
        v = pin.difference(model, qs[k - 1], qs[k + 1]) / (2 * dt)
        a = (pin.difference(model, qs[k], qs[k + 1]) - pin.difference(model, qs[k - 1], qs[k])) / dt**2
        pin.computeCentroidalMomentumTimeVariation(model, data, qs[k], v, a)
        com, f, n = data.com[0], data.dhg.linear + np.array([0.0, 0.0, weight]), data.dhg.angular
        zmp = np.array([com[0] - (n[1] + com[2] * f[0]) / f[2], com[1] + (n[0] - com[2] * f[1]) / f[2]])
        errors.append(np.abs(zmp - dry.outputs[k].zmp_reference).max())
    return np.array(errors)


def test_the_swing_leg_correction_keeps_the_whole_body_zmp_on_the_footsteps(robot):
    """Without it the upper body's counter-motion to the swinging leg moves the ZMP by ~5 cm."""
    errors = {}
    for corrected in (True, False):
        config = WalkingConfig(leg_stiffness_nm_per_rad=0.0, swing_momentum=corrected)
        dry = DryWalk(robot, config)
        dry.controller.start(Stance(0.45, 0.0, 0.0))
        dry.run(10.0, until_stopped=True)
        errors[corrected] = multibody_zmp_error(robot, dry)
    assert errors[True].max() < 0.02
    assert errors[False].max() > 0.04


def test_status_runs_stopped_walking_stopping_stopped(robot):
    dry = DryWalk(robot)
    assert dry.controller.status is WalkStatus.STOPPED and dry.outputs[-1].step_index == -1
    dry.controller.start(Stance(0.3, 0.0, 0.0))
    assert dry.controller.status is WalkStatus.WALKING
    dry.run(20.0, until_stopped=True)
    seen = [o.status for o in dry.outputs]
    changes = [s for k, s in enumerate(seen) if k == 0 or s is not seen[k - 1]]
    assert changes == [WalkStatus.STOPPED, WalkStatus.WALKING, WalkStatus.STOPPING, WalkStatus.STOPPED]
    indices = sorted({o.step_index for o in dry.outputs})
    assert indices == [-1] + list(range(len(dry.controller.steps)))
    single = [o for o in dry.outputs if len(o.support) == 1]
    assert single and all(o.step_index >= 0 for o in single)


def test_retarget_replans_from_the_next_step_on(robot):
    dry = DryWalk(robot)
    c = dry.controller
    c.start(Stance(1.0, 0.0, 0.0))
    dry.run(2.9)  # in the second step's swing
    i = c.current_step()
    assert i == 1
    before = c.steps
    new_target = Stance(0.4, 0.15, math.radians(30.0))
    c.retarget(new_target)
    after = c.steps
    assert after[: i + 1] == before[: i + 1]  # the step under way is kept as it was
    assert after[i + 1] != before[i + 1] and after[i + 1].footstep.side != after[i].footstep.side
    assert after[i + 1].start_s == pytest.approx(before[i].end_s)
    dry.run(30.0, until_stopped=True)
    reached = c.stance()
    assert math.hypot(reached.x - 0.4, reached.y - 0.15) < 1e-6
    assert min(polygon_margin(o.support_polygon, o.planned_zmp) for o in dry.outputs) > 0.01


def test_stop_finishes_the_step_under_way_and_closes_the_feet(robot):
    dry = DryWalk(robot)
    c = dry.controller
    c.start(Stance(2.0, 0.0, 0.0))
    dry.run(3.5)
    i = c.current_step()
    c.stop()
    assert c.status is WalkStatus.STOPPING
    assert len(c.steps) == i + 2  # the step under way, then one to bring the other foot alongside
    dry.run(10.0, until_stopped=True)
    assert c.status is WalkStatus.STOPPED and squared_up(c)


def test_stop_during_the_start_hold_takes_no_step(robot):
    dry = DryWalk(robot)
    c = dry.controller
    c.start(Stance(1.0, 0.0, 0.0))
    dry.run(0.5)
    c.stop()
    dry.run(5.0, until_stopped=True)
    assert c.status is WalkStatus.STOPPED
    assert all(len(o.support) == 2 for o in dry.outputs)
    assert math.hypot(c.stance().x, c.stance().y) < 1e-9 and c.steps == ()


def test_bad_requests_raise_and_change_nothing(robot):
    c = WalkingController(robot)
    with pytest.raises(RuntimeError, match="before the first step"):
        c.start(Stance(1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="no hubo-state"):
        c.step(0.0, None)
    dry = DryWalk(robot)
    c = dry.controller
    with pytest.raises(ValueError, match="must be a Stance"):
        c.start((1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="not reached within"):
        c.start(Stance(100.0, 0.0, 0.0))
    assert c.status is WalkStatus.STOPPED and c.steps == ()
    c.start(Stance(0.5, 0.0, 0.0))
    dry.run(2.0)
    planned = c.steps
    with pytest.raises(RuntimeError, match="use retarget"):
        c.start(Stance(0.2, 0.0, 0.0))
    with pytest.raises(ValueError, match="not reached within"):
        c.retarget(Stance(0.0, 100.0, 0.0))
    assert c.steps == planned and c.status is WalkStatus.WALKING and c.target == Stance(0.5, 0.0, 0.0)
    with pytest.raises(ValueError, match="time went back"):
        c.step(dry.now - 1.0, dry.state)
    with pytest.raises(ValueError, match="time must be finite"):
        c.step(math.nan, dry.state)


# --- walking the simulated robot ------------------------------------------------------------------------


def assert_walked_well(r: WalkResult, position_tol_m: float, yaw_tol_deg: float = 1.0) -> None:
    assert not r.fell, r.fall
    assert r.position_error_m < position_tol_m and r.yaw_error_deg < yaw_tol_deg, (
        f"reached {r.reached}, target {r.target}"
    )
    assert r.min_cop_margin_m > 0.005  # the true centre of pressure stayed inside the soles' hull
    assert r.min_sensed_zmp_margin_m > 0.0 and r.min_planned_zmp_margin_m > 0.01


def test_walks_one_metre_forward_in_simulation():
    r = walk(ahead(1.0), max_s=20.0)
    assert_walked_well(r, position_tol_m=0.03)
    assert r.speed_m_s > 0.08  # ~1 s a step of 0.15 m, the start hold and the final settle included


def test_stops_on_request_in_simulation():
    r = walk(ahead(2.0), stop_after_s=3.5, max_s=15.0)
    assert_walked_well(r, position_tol_m=0.02)
    assert r.steps == 4 and 0.2 < r.distance_m < 0.5  # two steps taken, one finished, one to close
    assert r.walk_time_s < 8.0
