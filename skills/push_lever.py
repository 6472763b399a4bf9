"""Push a lever valve down with the whole body: the thesis's "jump on the valve", compliance faked.

`PushLever` ("push_lever") turns a lever valve (a handle on a hinge, horizontal at 0 deg, pushed
down to 90 deg) the way the thesis planned it for a stiff, position-controlled Hubo: the right
hand's edge rests on top of the handle near its end, and the whole body pushes it down along its
arc, the pelvis lowering (legs: hip/knee/ankle pitch, feet held) while the arm and waist follow
the arc (whole-body IK). Compliance is faked with an admittance law on the wrist force/torque
sensor: the hand's commanded place along the arc yields to the measured push force,

    s_cmd += K_a (F_des - F_meas) dt,     K_a = push_speed / push_force,

so the force on the handle stays near `push_force` whatever the lever's resistance, and a stiff
lever stalls the hand instead of pushing the robot over. A stalled lever gets more force, step by
step up to `force_limit`; if it still does not move, the skill fails. The angle turned comes from
perception (the lever's estimated angle) and, cross-checked, from the hand's measured arc.

Phases: look (a confident lever estimate) -> plan (the hand's posture: a few orientations of the
hand about the push line, with `pelvis_drop` and then a deeper crouch, are tried, one per tick, by
a dry run of the whole-body IK over the whole approach and arc, and the first that reaches all of
it without a self-collision is kept; none: FAILURE, nothing moved) -> raise (a high lever: hand
below and behind it) -> over (hand pulled back above the handle) -> above (hand over the contact
point) -> descend (until the wrist FT sees contact, or perception sees the lever start to turn) ->
confirm (4 cm down and neither: the hand holds still for perception to look again) -> push (a
goal at the lever's stop, 88 deg or more, is pushed along an arc planned 6 deg past the stop, and
is done once the lever is measured at 88 deg or more and the hand has run that arc or the stop has
held it under the push force; any other goal is done within `angle_tolerance`) ->
lift (hand off along the push line) -> retreat (hand back towards the robot) -> clear -> stand
(the start posture), then SUCCESS. Any failure after the hand moved goes through lift, retreat
and stand before FAILURE; a standing-back move that is refused or out of reach is skipped for the
start posture, so the robot is left standing upright, the hand off the valve.

It moves the robot only through the supervisor (groups legs, waist, right_arm and head, which
keeps the lever in view; the right hand's fingers stay as they are) and knows the valve only from
`ctx.perception`: it must not read the simulator, write hubo-ref, or walk.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
import pinocchio as pin

from lowlevel.joints import JOINT_SLOTS
from lowlevel.messages import FT_RIGHT_HAND
from motion.footsteps import Stance
from motion.arm_path import timed
from motion.ik import IKError
from motion.lever_plan import (
    CONTACT_IN_PALM,
    HAND_POSTURES,
    PALM_FRAME,
    PELVIS_FRAME,
    PUSH_GROUPS,
    STOP_REACHED_RAD,
    WAYPOINT_TOLERANCE_M,
    LeverGeometry,
    PushPlanner,
)
from motion.odometry import stance_pose
from skills.blackboard import BlackboardContract
from skills.phases import PhaseMachine
from skills.push_lever_back import StandingBack
from skills.push_lever_config import (
    ARRIVE_TOLERANCE_RAD,
    CONFIRM_S,
    CONTACT_TURN_RAD,
    DESCEND_DEPTH_M,
    FORCE_STEP_FRACTION,
    LIMIT_MARGIN_RAD,
    LOOK_DWELL_S,
    LOOK_GAZES,
    LOOK_TIMEOUT_S,
    MOVE_TIMEOUT_S,
    STALL_PROGRESS_RAD,
    STOP_SETTLE_S,
    ARC_RUN_TOLERANCE_RAD,
    PushLeverParams,
)
from skills.push_lever_phases import HAND_CLEAR, STANDING_BACK, TRANSITIONS, Phase
from skills.push_lever_senses import LeverSenses
from skills.skill import Skill, SkillStatus
from supervisor.client import SupervisorClient
from supervisor.otg import JointLimits, limits_from_mjcf
from supervisor.requests import GROUPS, Verdict


def _measured_joints(state: np.ndarray, names: tuple[str, ...]) -> dict[str, float]:
    return {n: float(state["joint"]["pos"][JOINT_SLOTS[n]]) for n in names}


class PushLever(StandingBack, Skill):
    name = "push_lever"
    doc = (
        "Push a lever valve down to `angle` with the right hand's edge, lowering the pelvis, the push "
        "force held near `push_force` by an admittance on the wrist FT; lifts off and stands back up."
    )
    Params = PushLeverParams
    blackboard = BlackboardContract(reads=("valve",))

    # --- life cycle ------------------------------------------------------------------------------

    def __init__(self, ctx, params: Any = None):
        super().__init__(ctx, params)
        self.phases = PhaseMachine(TRANSITIONS, Phase.LOOK)
        self._handlers = {
            Phase.LOOK: self._tick_look,
            Phase.PLAN: self._tick_plan,
            Phase.RAISE: self._tick_raise,
            Phase.OVER: self._tick_over,
            Phase.ABOVE: self._tick_above,
            Phase.DESCEND: self._tick_descend,
            Phase.CONFIRM: self._tick_confirm,
            Phase.PUSH: self._tick_push,
            Phase.LIFT: self._tick_lift,
            Phase.RETREAT: self._tick_retreat,
            Phase.CLEAR: self._tick_clear,
            Phase.STAND: self._tick_stand,
        }
        self._client: SupervisorClient | None = None
        self._clear(0.0)

    def _clear(self, now_s: float) -> None:
        """Every reading and command of a push, as it starts."""
        self._planner: PushPlanner | None = None
        self._limits: JointLimits | None = None  # the push groups' speed limits, for timed postures
        self._lever: LeverGeometry | None = None
        self._T_odom_robot = pin.SE3.Identity()  # the robot's floor frame as the lever was seen
        self._radius = 0.0  # where along the handle the hand pushes
        self._done_rad = 0.0  # the lever's angle that ends the push
        self._posture0: dict[str, float] = {}  # every joint as the lever was seen
        self._moved = False
        self._gaze = -1
        self._failure: str | None = None
        self._start_posture: dict[str, float] = {}
        self._targets: dict[str, float] = {}
        self._senses = LeverSenses()
        self._hand, self._pelvis_drop = HAND_POSTURES[0], self.params.pelvis_drop
        self._desired_force = self.params.push_force
        self._angle_cmd = 0.0
        self._angle_start = 0.0
        self._depth = 0.0
        self._on_handle = 0.0  # where the head looks: the arc's fixed point (0) to the handle (1)
        self._progress = (0.0, 0.0)  # (time, angle) of the last progress
        self._last_tick = now_s
        self._push_end_s = math.inf

    def moves_legs(self) -> bool:
        return True  # the pelvis lowers: PUSH_GROUPS hold the legs

    def on_start(self, goal: dict[str, Any]) -> None:
        self._client = self.ctx.client(self.name)
        self._client.answers()  # only answers to this run's requests
        self._clear(self.started_s)
        self.phases.restart(Phase.LOOK, self.started_s)
        unknown = sorted(set(goal) - {"valve"})  # the blackboard's estimate: perception's own is fresher
        if unknown:
            self._failure = f"push_lever takes only a 'valve' goal key, got {unknown}"
        if self.params.force_limit < self.params.push_force:
            self._failure = (
                f"force_limit {self.params.force_limit:g} N is below push_force {self.params.push_force:g} N"
            )

    def on_halt(self) -> None:
        if self._moved:
            for g in PUSH_GROUPS:
                self._client.cancel(g)
            self._moved = False

    def on_tick(self, now_s: float) -> SkillStatus:
        dt, self._last_tick = now_s - self._last_tick, now_s
        if self._phase is Phase.LOOK and self._failure is not None:
            return self.fail(self._failure)
        state = self.ctx.state()
        if state is None:
            return SkillStatus.RUNNING
        refusal = self._refusal()
        if refusal is not None:
            if self._phase is Phase.STAND:
                self.on_halt()
                return self._finish_failed(
                    f"{self._failure + '; ' if self._failure else ''}while standing up: {refusal}"
                )
            if self._phase in STANDING_BACK:
                # A refused step of the way back is skipped: standing upright is what matters.
                self.ctx.log("WARN", f"push_lever: {self._phase} step skipped, {refusal}")
                self._skipped_back_step()
                self._stand_up(now_s, None)
            else:
                self._abort(now_s, f"the supervisor {refusal}")
        if (
            self._phase is not Phase.LOOK
            and self._phase not in STANDING_BACK
            and self.elapsed(now_s) > self.params.timeout
        ):
            self._abort(now_s, f"timed out after {self.params.timeout:g} s at {math.degrees(self._angle()):.1f} deg")
        self._sense(state)
        try:
            return self._handlers[self._phase](now_s, dt, state)
        except IKError as err:
            if self._phase in STANDING_BACK:
                # A step of the way back out of reach is skipped, not a failure of the push.
                self.ctx.log("WARN", f"push_lever: {self._phase} step skipped, whole-body IK failed: {err}")
                self._skipped_back_step()
                return self._stand_up(now_s, None)
            self._abort(now_s, f"whole-body IK failed: {err}")
            return SkillStatus.RUNNING

    # --- phases ----------------------------------------------------------------------------------

    def _tick_look(self, now_s: float, dt: float, state: np.ndarray) -> SkillStatus:
        est = self.ctx.perception.estimate(now_s)
        if est is None or est.kind != "lever" or est.direction is None:
            gaze = min(int(self.phases.elapsed(now_s) / LOOK_DWELL_S), len(LOOK_GAZES) - 1)
            if gaze != self._gaze:
                # Only the head moves to look: an arm or a leg moves once the lever is seen.
                yaw, pitch = LOOK_GAZES[gaze]
                half = pitch / math.sqrt(2.0)  # NK1 and NK2 turn about the diagonals: equal halves pitch
                self._client.target("head", {"NKY": yaw, "NK1": half, "NK2": half}, lease_s=LOOK_TIMEOUT_S + 1.0)
                self._gaze = gaze
            if self.phases.elapsed(now_s) > LOOK_TIMEOUT_S:
                self._client.cancel("head")
                seen = "no confident valve estimate" if est is None else f"the valve seen is a {est.kind}, not a lever"
                return self.fail(f"{seen} after {LOOK_TIMEOUT_S:g} s: nothing moved")
            return SkillStatus.RUNNING
        pelvis = self.ctx.odometry.frame_pose(state, PELVIS_FRAME)
        yaw = math.atan2(pelvis.rotation[1, 0], pelvis.rotation[0, 0])
        T_odom_robot = stance_pose(Stance(float(pelvis.translation[0]), float(pelvis.translation[1]), yaw))
        self._T_odom_robot = T_odom_robot
        self._lever = LeverGeometry.from_estimate(est, T_odom_robot.inverse())
        self._radius = self.params.grip_fraction * self._lever.length_m
        self._angle_start = self._angle_cmd = float(np.clip(est.angle_rad, 0.0, math.pi / 2))
        self._senses.angle_seen = est.angle_rad
        goal = math.radians(self.params.angle)
        # a goal at the stop is done once the lever is seen at it; any other within the tolerance
        self._done_rad = (
            STOP_REACHED_RAD if goal >= STOP_REACHED_RAD else goal - math.radians(self.params.angle_tolerance)
        )
        if self._angle_start >= self._done_rad:
            self.figures["angle_turned_deg"] = 0.0
            return self.succeed(
                f"the lever is already at {math.degrees(est.angle_rad):.1f} deg "
                f"(asked {self.params.angle:g} deg): nothing to push"
            )
        self._start_posture = _measured_joints(state, tuple(j for g in PUSH_GROUPS for j in GROUPS[g]))
        self._posture0 = {**_measured_joints(state, tuple(self.ctx.robot.joints)), **self._start_posture}
        self._planner = PushPlanner(
            self.ctx.robot,
            self._posture0,
            self._lever,
            angle_start=self._angle_start,
            angle_goal=goal,
            grip_fraction=self.params.grip_fraction,
            clearance=self.params.clearance,
            pelvis_drop=self.params.pelvis_drop,
        )
        self._senses.pelvis_z0 = float(pelvis.translation[2])
        self._figure("lever_seen_deg", math.degrees(est.angle_rad))
        self._figure("lever_length_m", self._lever.length_m)
        return self._go(Phase.PLAN, now_s)

    def _tick_plan(self, now_s: float, dt: float, state: np.ndarray) -> SkillStatus:
        """One hand posture per tick: a dry run of every pose the push will ask of the IK."""
        plan = self._planner.try_next()
        if plan is None:
            if not self._planner.exhausted:
                return SkillStatus.RUNNING
            self._client.cancel("head")
            return self.fail(
                "no hand posture reaches the whole push from this stance (dry-run IK: "
                f"{'; '.join(self._planner.misses)}): nothing moved"
            )
        self._hand, self._pelvis_drop = plan.hand, plan.pelvis_drop_m
        self._figure("planned_pelvis_drop_mm", 1000.0 * plan.pelvis_drop_m)
        self._figure("hand_tilt_deg", math.degrees(plan.hand.tilt_rad))
        self._figure("hand_roll_deg", math.degrees(plan.hand.roll_rad))
        self._figure("plan_miss_mm", 1000.0 * plan.miss_m)
        self._planner.reset()
        raised = self._planner.raised_pose(self._hand)
        if raised is None:
            self._solve(self._planner.back_pose(self._hand), 0.0)
            return self._go(Phase.OVER, now_s)
        self._solve(raised, 0.0)
        return self._go(Phase.RAISE, now_s)

    def _tick_raise(self, now_s: float, dt: float, state: np.ndarray) -> SkillStatus:
        if self._hold(now_s, state):
            return SkillStatus.RUNNING
        self._solve(self._planner.back_pose(self._hand), 0.0)
        return self._go(Phase.OVER, now_s)

    def _tick_over(self, now_s: float, dt: float, state: np.ndarray) -> SkillStatus:
        if self._hold(now_s, state):
            return SkillStatus.RUNNING
        self._solve(self._lever.hand_pose(self._angle_cmd, self._radius, -self.params.clearance, self._hand), 0.0)
        return self._go(Phase.ABOVE, now_s)

    def _tick_above(self, now_s: float, dt: float, state: np.ndarray) -> SkillStatus:
        if self._hold(now_s, state):
            return SkillStatus.RUNNING
        self._senses.fz_tare = float(state["ft"][FT_RIGHT_HAND]["fz"])
        self._senses.force = 0.0
        self._depth = -self.params.clearance
        return self._go(Phase.DESCEND, now_s)

    def _tick_descend(self, now_s: float, dt: float, state: np.ndarray) -> SkillStatus:
        turned = self._senses.seen_fresh and self._senses.angle_seen - self._angle_start > CONTACT_TURN_RAD
        if self._senses.force >= self.params.contact_force or turned:
            self._figure("contact_depth_mm", 1000.0 * self._depth)
            self._progress = (now_s, self._angle())
            return self._go(Phase.PUSH, now_s)
        if self._depth > DESCEND_DEPTH_M:
            return self._go(Phase.CONFIRM, now_s)
        self._depth += self.params.descend_speed * dt
        self._stream(self._angle_cmd, dt)
        return SkillStatus.RUNNING

    def _tick_confirm(self, now_s: float, dt: float, state: np.ndarray) -> SkillStatus:
        """The hand held DESCEND_DEPTH_M below the handle's top, no contact felt: look again."""
        if self._senses.seen_fresh and self._senses.angle_seen - self._angle_start > CONTACT_TURN_RAD:
            self._figure("contact_depth_mm", 1000.0 * self._depth)
            self._figure("contact_by_look_deg", math.degrees(self._senses.angle_seen - self._angle_start))
            self._progress = (now_s, self._angle())
            return self._go(Phase.PUSH, now_s)
        # unturned counts only in a look taken since the hand stopped: one from the descent may
        # predate a light lever's yielding
        looked = self._senses.seen_fresh and self._senses.seen_at_s >= self.phases.since_s
        if looked or self.phases.elapsed(now_s) > CONFIRM_S:
            seen = (
                f"the lever seen still at {math.degrees(self._senses.angle_seen):.1f} deg"
                if looked
                else f"the lever not seen since the hand stopped ({CONFIRM_S:g} s)"
            )
            self._abort(
                now_s,
                f"no contact with the handle {1000 * (self._depth + self.params.clearance):.0f} mm "
                f"down (wrist force {self._senses.force:.1f} N; {seen})",
            )
            return SkillStatus.RUNNING
        for g in PUSH_GROUPS:
            self._client.keepalive(g)
        return SkillStatus.RUNNING

    def _tick_push(self, now_s: float, dt: float, state: np.ndarray) -> SkillStatus:
        p = self.params
        # the hand may lead a goal short of the stop by 2 deg (the arm's compliance); a goal at the
        # stop has its arc planned past it
        end = max(self._planner.angle_goal, math.radians(p.angle + 2.0))
        angle = self._angle()
        if angle >= self._done_rad and self._pushed_home(now_s):
            self._figure("angle_turned_deg", math.degrees(angle - self._angle_start))
            return self._go_lift(now_s, None)
        if self._senses.force > 1.5 * p.force_limit:
            self._abort(now_s, f"wrist force {self._senses.force:.0f} N beyond 1.5 x the limit {p.force_limit:g} N")
            return SkillStatus.RUNNING
        if angle - self._progress[1] > STALL_PROGRESS_RAD:
            self._progress = (now_s, angle)
        elif now_s - self._progress[0] > p.stall_time and self._senses.force > 0.8 * self._desired_force:
            if self._desired_force >= p.force_limit:
                self._abort(
                    now_s,
                    f"the lever did not move at the force limit {p.force_limit:g} N "
                    f"(measured {self._senses.force:.0f} N, stuck at {math.degrees(angle):.1f} deg)",
                )
                return SkillStatus.RUNNING
            self._desired_force = min(p.force_limit, self._desired_force + FORCE_STEP_FRACTION * p.push_force)
            self._progress = (now_s, angle)
        # The admittance: the commanded place on the arc yields to the measured force.
        k_a = p.push_speed / p.push_force
        speed = float(np.clip(k_a * (self._desired_force - self._senses.force), -p.push_speed, p.push_speed))
        self._angle_cmd = float(np.clip(self._angle_cmd + speed * dt / self._radius, self._angle_start, end))
        self._senses.count_push()
        self._stream(self._angle_cmd, dt)
        return SkillStatus.RUNNING

    # --- helpers ---------------------------------------------------------------------------------

    def _pushed_home(self, now_s: float) -> bool:
        """Whether the push may end at a lever at its goal: any goal but the stop at once; the stop
        once the hand, as measured, has run its arc past it, or the lever has held the hand under
        most of the push force for STOP_SETTLE_S (the stop holds it there). The command having run
        the arc is not enough: under the push force the arm lags its command by a few degrees of
        arc, which would leave the handle short of the stop."""
        if self._planner.angle_goal <= math.radians(self.params.angle):
            return True
        held = now_s - self._progress[0] > STOP_SETTLE_S and self._senses.force > 0.8 * self._desired_force
        hand = self._senses.angle_arc
        return (math.isfinite(hand) and hand >= self._planner.angle_goal - ARC_RUN_TOLERANCE_RAD) or held

    @property
    def _phase(self) -> Phase:
        return self.phases.phase

    def _go(self, phase: Phase, now_s: float) -> SkillStatus:
        self.phases.advance(phase, now_s)
        return SkillStatus.RUNNING

    def _abort(self, now_s: float, reason: str) -> None:
        """Fail safely: with the hand near the valve, lift off and stand first; else just stop."""
        if self._phase is Phase.LOOK:
            self._failure = reason
            return
        if self._phase in HAND_CLEAR:
            self._stand_up(now_s, reason)
            return
        self._go_lift(now_s, reason)

    def _drop(self) -> float:
        span = math.radians(self.params.angle) - self._angle_start
        frac = (self._angle_cmd - self._angle_start) / span if span > 0 else 0.0
        return self._pelvis_drop * float(np.clip(frac, 0.0, 1.0))

    def _solve(
        self, hand: pin.SE3, drop: float, iterations: int = 300, orient: bool = True, stream: bool = False
    ) -> None:
        """The planner's `reach`, then the targets are sent (`_send`); a pose out of reach raises IKError."""
        res = self._planner.reach(hand, drop, iterations, orient, angle=self._angle_cmd, on_handle=self._on_handle)
        if res.position_error_m > WAYPOINT_TOLERANCE_M:
            raise IKError(f"the hand pose is {1000 * res.position_error_m:.0f} mm out of reach")
        joints = self.ctx.robot.joints
        # The IK may land exactly on a limit, which the supervisor's limit check refuses by rounding.
        self._targets = {
            j: float(np.clip(v, joints[j].lower + LIMIT_MARGIN_RAD, joints[j].upper - LIMIT_MARGIN_RAD))
            for g in PUSH_GROUPS
            for j, v in res.group_targets()[g].items()
        }
        self._send(stream)

    def _stream(self, angle: float, dt: float) -> None:
        """One step of a followed path: the IK warm-started from the last step, a few iterations.
        The gaze slides from the arc's fixed point onto the handle at the descent's speed over the
        clearance (2 s by default) and stays there for the push and the way back: the gaze target
        never jumps, since a jump swings the head and the waist at once, and that swing with the
        arm out shifts the ZMP towards one sole's edge."""
        self._on_handle = min(1.0, self._on_handle + self.params.descend_speed * dt / self.params.clearance)
        self._solve(
            self._lever.hand_pose(angle, self._radius, self._depth, self._hand),
            self._drop(),
            iterations=30,
            stream=True,
        )

    def _send(self, stream: bool = False) -> None:
        """The targets to the supervisor. A posture moves every push group at once, so it goes as
        one timed trajectory of the whole body's straight joint-space line: the line the supervisor
        judges is the one played (per-group targets are each judged with the others where they
        stand, and each group's profile reaches its target in its own time). A followed path's
        step, a few millimetres from the last, goes as per-group targets the profiles retarget
        smoothly each tick."""
        if stream:
            for g in PUSH_GROUPS:
                self._client.target(g, {j: self._targets[j] for j in GROUPS[g]}, speed_scale=self.params.speed_scale)
        else:
            # Timed from the supervisor's reference, where its playback starts: the measured
            # posture lags it under load, and a line timed from there would open with a jump.
            status = self._client.status()
            start = (
                self._targets
                if status is None
                else {j: float(status["reference"][JOINT_SLOTS[j]]) for j in self._targets}
            )
            scale = self.params.speed_scale
            if self._limits is None:
                # The supervisor's profiles at a speed scale s run at s of the speed, s^2 of the
                # acceleration and s^3 of the jerk limits (`timed` scales all three by s): the
                # line is timed as gently, since the accelerations of the whole body are what
                # moves the ZMP.
                full = limits_from_mjcf(self.ctx.robot.mjcf_path, list(self._targets))
                self._limits = replace(full, a_max=full.a_max * scale, j_max=full.j_max * scale**2)
            times, postures = timed(start, [self._targets], self._limits, scale)
            self._client.trajectory(PUSH_GROUPS[0], times, postures, with_groups=PUSH_GROUPS[1:])
        self._moved = True

    def _hold(self, now_s: float, state: np.ndarray) -> bool:
        """True while the last posture is still on its way (its lease renewed); a posture the
        supervisor does not get to in MOVE_TIMEOUT_S is a failure."""
        q = state["joint"]["pos"]
        err, worst = max((abs(float(q[JOINT_SLOTS[j]]) - v), j) for j, v in self._targets.items())
        if err <= ARRIVE_TOLERANCE_RAD:
            return False
        if self.phases.elapsed(now_s) > MOVE_TIMEOUT_S:
            if self._phase in STANDING_BACK:
                # Standing back must end: what the supervisor holds now is where the robot stays.
                return False
            self._abort(
                now_s,
                f"the {self._phase} posture was not reached in {MOVE_TIMEOUT_S:g} s "
                f"(worst joint {worst} {err:.3f} rad off)",
            )
            return True
        for g in PUSH_GROUPS:
            self._client.keepalive(g)
        return True

    def _refusal(self) -> str | None:
        for a in self._client.answers():
            if a.verdict is Verdict.REFUSED:
                return str(a)
        return None

    def _sense(self, state: np.ndarray) -> None:
        """Filtered push force, pelvis height, and the two angles."""
        self._senses.feel(float(state["ft"][FT_RIGHT_HAND]["fz"]), self._hand.tilt_rad)
        if self._phase is Phase.LOOK:
            return
        pelvis = self.ctx.odometry.frame_pose(state, PELVIS_FRAME)
        self._senses.pelvis_min = min(self._senses.pelvis_min, float(pelvis.translation[2]))
        palm = self._T_odom_robot.inverse() * self.ctx.odometry.frame_pose(state, PALM_FRAME)
        if self._phase in (Phase.PUSH, Phase.DESCEND, Phase.CONFIRM):
            contact = palm.translation + palm.rotation @ CONTACT_IN_PALM
            self._senses.angle_arc = self._lever.angle_of(contact, self._radius, self._depth)
        self._senses.look(self.ctx.perception.estimate(self.ctx.clock()), self.ctx.clock())

    def _angle(self) -> float:
        return self._senses.angle(self._angle_start)

    def _figure(self, key: str, value: float) -> None:
        self.figures[key] = round(float(value), 4)

    def _report(self, now_s: float) -> None:
        for key, value in self._senses.figures(self._angle_start, self._push_end_s, self._desired_force).items():
            self._figure(key, value)
        self._figure("sim_time_s", now_s - self.started_s)
