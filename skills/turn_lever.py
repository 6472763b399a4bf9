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
goal at the lever's stop, 88 deg or more, is pushed along an arc planned 3 deg past the stop, and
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
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from lowlevel.joints import JOINT_SLOTS
from lowlevel.messages import FT_RIGHT_HAND
from motion.footsteps import Stance
from motion.ik import IKError
from motion.lever_plan import (
    CONTACT_IN_PALM,
    HAND_POSTURES,
    PALM_FRAME,
    PELVIS_FRAME,
    PUSH_AXIS_SIGN,
    PUSH_GROUPS,
    STOP_RAD,
    STOP_REACHED_RAD,
    WAYPOINT_TOLERANCE_M,
    LeverGeometry,
    PushPlanner,
)
from motion.odometry import stance_pose
from skills.params import param
from skills.skill import Skill, SkillStatus
from supervisor.requests import GROUPS, Verdict

#: Where the head looks for the lever: down and to the right, where a lever within the right hand's
#: reach is (a level gaze sees over it, and its handle runs out of a straight-ahead image).
#: A high lever is above that view: the head then looks less far down, in turn (yaw, pitch).
LOOK_GAZES: tuple[tuple[float, float], ...] = tuple(
    (math.radians(y), math.radians(p)) for y, p in ((-26.0, 26.0), (-26.0, 10.0), (-20.0, 0.0))
)
LOOK_DWELL_S = 1.5  # how long each gaze is held for perception to confirm a lever
#: hubo-state's fz for a press on the hand along +palm z, as the wrist FT reports it (the sign of
#: the simulated sensor, sim_worlds/sensors.py, the same as the real Hubo's).
FZ_SIGN = 1.0
STANDING_BACK = ("lift", "retreat", "clear", "stand")
LOOK_TIMEOUT_S = LOOK_DWELL_S * len(LOOK_GAZES)  # no lever in any gaze: fail with nothing moved
LIMIT_MARGIN_RAD = 1e-3  # IK targets are kept this far inside the joint limits
#: In the descent, a lever seen turning this much means the hand is on it, whatever the wrist reads
#: (a lever easier to turn than `contact_force` yields before the force builds up).
CONTACT_TURN_RAD = math.radians(3.0)
#: The descent stops this far (m) below the handle's perceived top if neither cue came. A lever that
#: light yields under the hand at 1-2 N, inside the wrist FT's noise, while the arm hides it from
#: the head; so the hand holds still there up to CONFIRM_S for perception to look again: turned, the
#: hand is on it and pushes; seen unturned, the hand missed it; not seen, the skill gives up.
DESCEND_DEPTH_M = 0.04
CONFIRM_S = 2.0
ARRIVE_TOLERANCE_RAD = 0.03  # a posture is reached when every joint is this close
MOVE_TIMEOUT_S = 12.0  # a posture not reached in this long: the supervisor is holding it back
FORCE_FILTER = 0.35  # EMA weight of a new FT reading at 20 Hz (the sensor's noise is ~0.5 N)
STALL_PROGRESS_RAD = math.radians(1.5)  # less progress than this over stall_time: stalled
FORCE_STEP_FRACTION = 0.25  # a stalled lever gets this fraction of push_force more, up to the limit
#: At the stop the handle holds the hand and the admittance's force builds up: a lever seen at the
#: stop that has not moved for this long under most of the push force is at it (the stop holds it).
STOP_SETTLE_S = 0.5
FRESH_S = 0.5  # a lever estimate older than this is not a look at the lever now


@dataclass(frozen=True)
class PushLeverParams:
    angle: float = param(90.0, "Angle to push the lever down to, from horizontal", unit="deg", min=5.0, max=90.0)
    push_force: float = param(30.0, "Push force the admittance keeps on the handle", unit="N", min=5.0, max=100.0)
    force_limit: float = param(
        70.0, "Most force a stalled lever gets before the skill gives up", unit="N", min=10.0, max=150.0
    )
    push_speed: float = param(
        0.06,
        "Hand speed along the arc with no resistance (the admittance's top speed)",
        unit="m/s",
        min=0.005,
        max=0.15,
    )
    pelvis_drop: float = param(
        0.08,
        "How far the pelvis lowers over the whole push (if no hand posture reaches "
        "the arc with it, a deeper crouch is planned)",
        unit="m",
        min=0.0,
        max=0.15,
    )
    grip_fraction: float = param(
        0.7, "Where along the handle the hand pushes (fraction of its length)", unit="1", min=0.6, max=1.0
    )
    contact_force: float = param(6.0, "Wrist force that means the hand touched the handle", unit="N", min=2.0, max=30.0)
    clearance: float = param(
        0.06, "Height of the hand above the handle before it descends", unit="m", min=0.02, max=0.15
    )
    descend_speed: float = param(0.03, "Hand speed down onto the handle", unit="m/s", min=0.005, max=0.1)
    angle_tolerance: float = param(
        4.0, "Done when the lever is this close to the requested angle", unit="deg", min=0.5, max=15.0
    )
    stall_time: float = param(
        2.0, "Time without progress at full force that counts as a stall", unit="s", min=0.5, max=10.0
    )
    speed_scale: float = param(
        0.3, "Fraction of the joints' speed limits for the approach and stand-up moves", unit="1", min=0.05, max=1.0
    )
    timeout: float = param(60.0, "Longest the whole skill may take", unit="s", min=5.0, max=300.0)


def _measured_joints(state: np.ndarray, names: tuple[str, ...]) -> dict[str, float]:
    return {n: float(state["joint"]["pos"][JOINT_SLOTS[n]]) for n in names}


class PushLever(Skill):
    name = "push_lever"
    doc = (
        "Push a lever valve down to `angle` with the right hand's edge, lowering the pelvis, the push "
        "force held near `push_force` by an admittance on the wrist FT; lifts off and stands back up."
    )
    Params = PushLeverParams
    writes = ("lever_angle_deg",)

    # --- life cycle ------------------------------------------------------------------------------

    def on_start(self, goal: dict[str, Any]) -> None:
        self._client = self.ctx.client(self.name)
        self._client.answers()  # only answers to this run's requests
        self._planner: PushPlanner | None = None
        self._phase = "look"
        self._phase_s = self.started_s
        self._moved = False
        self._gaze = -1
        self._failure: str | None = None
        self._start_posture: dict[str, float] = {}
        self._targets: dict[str, float] = {}
        self._fz_tare = 0.0
        self._force = 0.0
        self._force_sum, self._force_n, self._force_max = 0.0, 0, 0.0
        self._hand, self._pelvis_drop = HAND_POSTURES[0], self.params.pelvis_drop
        self._desired_force = self.params.push_force
        self._pelvis_z0 = math.nan
        self._pelvis_min = math.inf
        self._angle_cmd = 0.0
        self._angle_start = 0.0
        self._depth = 0.0
        self._on_handle = 0.0  # where the head looks: the arc's fixed point (0) to the handle (1)
        self._progress = (0.0, 0.0)  # (time, angle) of the last progress
        self._last_tick = self.started_s
        self._angle_seen = math.nan  # perception's
        self._angle_arc = math.nan  # the hand's
        self._seen_fresh = False
        self._seen_s = -math.inf
        self._seen_at_s = -math.inf
        self._push_end_s = math.inf
        unknown = sorted(set(goal) - {"valve"})  # the blackboard's estimate: perception's own is fresher
        if unknown:
            self._failure = f"push_lever takes only a 'valve' goal key, got {unknown}"
        if self.params.force_limit < self.params.push_force:
            self._failure = (
                f"force_limit {self.params.force_limit:g} N is below push_force {self.params.push_force:g} N"
            )

    def on_halt(self) -> None:
        if getattr(self, "_moved", False):
            for g in PUSH_GROUPS:
                self._client.cancel(g)
            self._moved = False

    def on_tick(self, now_s: float) -> SkillStatus:
        dt, self._last_tick = now_s - self._last_tick, now_s
        if self._phase == "look" and self._failure is not None:
            return self.fail(self._failure)
        state = self.ctx.state()
        if state is None:
            return SkillStatus.RUNNING
        refusal = self._refusal()
        if refusal is not None:
            if self._phase == "stand":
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
        if self._phase not in ("look", *STANDING_BACK) and self.elapsed(now_s) > self.params.timeout:
            self._abort(now_s, f"timed out after {self.params.timeout:g} s at {math.degrees(self._angle()):.1f} deg")
        self._sense(state)
        try:
            return getattr(self, f"_tick_{self._phase}")(now_s, dt, state)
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
            gaze = min(int((now_s - self._phase_s) / LOOK_DWELL_S), len(LOOK_GAZES) - 1)
            if gaze != self._gaze:
                # Only the head moves to look: an arm or a leg moves once the lever is seen.
                yaw, pitch = LOOK_GAZES[gaze]
                half = pitch / math.sqrt(2.0)  # NK1 and NK2 turn about the diagonals: equal halves pitch
                self._client.target("head", {"NKY": yaw, "NK1": half, "NK2": half}, lease_s=LOOK_TIMEOUT_S + 1.0)
                self._gaze = gaze
            if now_s - self._phase_s > LOOK_TIMEOUT_S:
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
        self._angle_seen = est.angle_rad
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
        self._pelvis_z0 = float(pelvis.translation[2])
        self._figure("lever_seen_deg", math.degrees(est.angle_rad))
        self._figure("lever_length_m", self._lever.length_m)
        return self._go("plan", now_s)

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
            return self._go("over", now_s)
        self._solve(raised, 0.0)
        return self._go("raise", now_s)

    def _tick_raise(self, now_s: float, dt: float, state: np.ndarray) -> SkillStatus:
        if self._hold(now_s, state):
            return SkillStatus.RUNNING
        self._solve(self._planner.back_pose(self._hand), 0.0)
        return self._go("over", now_s)

    def _tick_over(self, now_s: float, dt: float, state: np.ndarray) -> SkillStatus:
        if self._hold(now_s, state):
            return SkillStatus.RUNNING
        self._solve(self._lever.hand_pose(self._angle_cmd, self._radius, -self.params.clearance, self._hand), 0.0)
        return self._go("above", now_s)

    def _tick_above(self, now_s: float, dt: float, state: np.ndarray) -> SkillStatus:
        if self._hold(now_s, state):
            return SkillStatus.RUNNING
        self._fz_tare = float(state["ft"][FT_RIGHT_HAND]["fz"])
        self._force = 0.0
        self._depth = -self.params.clearance
        return self._go("descend", now_s)

    def _tick_descend(self, now_s: float, dt: float, state: np.ndarray) -> SkillStatus:
        turned = self._seen_fresh and self._angle_seen - self._angle_start > CONTACT_TURN_RAD
        if self._force >= self.params.contact_force or turned:
            self._figure("contact_depth_mm", 1000.0 * self._depth)
            self._progress = (now_s, self._angle())
            return self._go("push", now_s)
        if self._depth > DESCEND_DEPTH_M:
            return self._go("confirm", now_s)
        self._depth += self.params.descend_speed * dt
        self._stream(self._angle_cmd, dt)
        return SkillStatus.RUNNING

    def _tick_confirm(self, now_s: float, dt: float, state: np.ndarray) -> SkillStatus:
        """The hand held DESCEND_DEPTH_M below the handle's top, no contact felt: look again."""
        if self._seen_fresh and self._angle_seen - self._angle_start > CONTACT_TURN_RAD:
            self._figure("contact_depth_mm", 1000.0 * self._depth)
            self._figure("contact_by_look_deg", math.degrees(self._angle_seen - self._angle_start))
            self._progress = (now_s, self._angle())
            return self._go("push", now_s)
        # unturned counts only in a look taken since the hand stopped: one from the descent may
        # predate a light lever's yielding
        looked = self._seen_fresh and self._seen_at_s >= self._phase_s
        if looked or now_s - self._phase_s > CONFIRM_S:
            seen = (
                f"the lever seen still at {math.degrees(self._angle_seen):.1f} deg"
                if looked
                else f"the lever not seen since the hand stopped ({CONFIRM_S:g} s)"
            )
            self._abort(
                now_s,
                f"no contact with the handle {1000 * (self._depth + self.params.clearance):.0f} mm "
                f"down (wrist force {self._force:.1f} N; {seen})",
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
        if self._force > 1.5 * p.force_limit:
            self._abort(now_s, f"wrist force {self._force:.0f} N beyond 1.5 x the limit {p.force_limit:g} N")
            return SkillStatus.RUNNING
        if angle - self._progress[1] > STALL_PROGRESS_RAD:
            self._progress = (now_s, angle)
        elif now_s - self._progress[0] > p.stall_time and self._force > 0.8 * self._desired_force:
            if self._desired_force >= p.force_limit:
                self._abort(
                    now_s,
                    f"the lever did not move at the force limit {p.force_limit:g} N "
                    f"(measured {self._force:.0f} N, stuck at {math.degrees(angle):.1f} deg)",
                )
                return SkillStatus.RUNNING
            self._desired_force = min(p.force_limit, self._desired_force + FORCE_STEP_FRACTION * p.push_force)
            self._progress = (now_s, angle)
        # The admittance: the commanded place on the arc yields to the measured force.
        k_a = p.push_speed / p.push_force
        speed = float(np.clip(k_a * (self._desired_force - self._force), -p.push_speed, p.push_speed))
        self._angle_cmd = float(np.clip(self._angle_cmd + speed * dt / self._radius, self._angle_start, end))
        self._force_sum += self._force
        self._force_n += 1
        self._force_max = max(self._force_max, self._force)
        self._stream(self._angle_cmd, dt)
        return SkillStatus.RUNNING

    def _tick_lift(self, now_s: float, dt: float, state: np.ndarray) -> SkillStatus:
        if self._hold(now_s, state):
            return SkillStatus.RUNNING
        # Away from the handle (back along the push line) and towards the robot, still crouched.
        away = self._planner.away_pose(self._handle_angle(), self._hand)
        # Out of reach, the hand's place matters more than its orientation; and with neither, the
        # hand goes out to the side from here: straight to the start posture it would sweep down
        # through the handle (world 9: 46 deg more on a light lever, and the robot onto one foot).
        for orient in (True, False):
            try:
                self._solve(away, self._drop(), orient=orient)
                return self._go("retreat", now_s)
            except IKError as err:
                miss = err
        self.ctx.log("WARN", f"push_lever: retreat step skipped, whole-body IK failed: {miss}")
        self._skipped_back_step()
        return self._tick_retreat(now_s, dt, state)

    def _tick_retreat(self, now_s: float, dt: float, state: np.ndarray) -> SkillStatus:
        if self._hold(now_s, state):
            return SkillStatus.RUNNING
        # The hand out to the side, still crouched: the legs then rise with the hand clear of the
        # hip and the thigh, and the arm drops to the start posture without sweeping the wrist
        # across the torso (the pelvis rising while the hand is still beside the thigh brings the
        # hip into the fingers).
        self._solve(self._planner.clear_pose(), self._drop(), orient=False)
        return self._go("clear", now_s)

    def _tick_clear(self, now_s: float, dt: float, state: np.ndarray) -> SkillStatus:
        if self._hold(now_s, state):
            return SkillStatus.RUNNING
        self._targets = dict(self._start_posture)
        self._send()
        return self._go("stand", now_s)

    def _tick_stand(self, now_s: float, dt: float, state: np.ndarray) -> SkillStatus:
        if self._hold(now_s, state):
            return SkillStatus.RUNNING
        self.on_halt()  # release the groups: the supervisor holds the standing posture
        self._report(now_s)
        if self._failure is not None:
            return self.fail(self._failure)
        return self.succeed(
            f"lever pushed to {self.figures['lever_angle_deg']:.1f} deg (asked {self.params.angle:g}), "
            f"mean push {self.figures.get('push_force_mean_n', 0.0):.0f} N, "
            f"pelvis down {self.figures.get('pelvis_drop_mm', 0.0):.0f} mm, standing again"
        )

    # --- helpers ---------------------------------------------------------------------------------

    def _handle_angle(self) -> float:
        """Where the handle is, for the hand's way off it: where the push sent the hand, but never
        past the stop, which holds the handle there."""
        return min(self._angle_cmd, STOP_RAD)

    def _pushed_home(self, now_s: float) -> bool:
        """Whether the push may end at a lever at its goal: any goal but the stop at once; the stop
        once the hand has run its arc past it, or the lever has held the hand under most of the
        push force for STOP_SETTLE_S (the stop holds it there)."""
        if self._planner.angle_goal <= math.radians(self.params.angle):
            return True
        held = now_s - self._progress[0] > STOP_SETTLE_S and self._force > 0.8 * self._desired_force
        return self._angle_cmd >= self._planner.angle_goal - 1e-3 or held

    def _go(self, phase: str, now_s: float) -> SkillStatus:
        self._phase, self._phase_s = phase, now_s
        return SkillStatus.RUNNING

    def _go_lift(self, now_s: float, failure: str | None) -> SkillStatus:
        self._push_end_s = min(self._push_end_s, now_s)
        if failure is not None and self._failure is None:
            self._failure = failure
        off = self._planner.lift_pose(self._handle_angle(), self._hand)
        try:
            self._solve(off, self._drop())
        except IKError:
            try:  # the hand's place matters more than its orientation to get it off the handle
                self._solve(off, self._drop(), orient=False)
            except IKError as err:
                self.ctx.log("WARN", f"push_lever: lift off skipped, whole-body IK failed: {err}")
                self._skipped_back_step()
                return self._stand_up(now_s, None)
        return self._go("lift", now_s)

    def _skipped_back_step(self) -> None:
        self.figures["standing_back_steps_skipped"] = int(self.figures.get("standing_back_steps_skipped", 0)) + 1

    def _stand_up(self, now_s: float, why: str | None) -> SkillStatus:
        """Straight to the start posture (upright, balanced), the rest of the way back skipped;
        `why` (if any) is the failure the skill reports once standing."""
        if why is not None:
            self._failure = why if self._failure is None else f"{self._failure}; {why}"
        self._push_end_s = min(self._push_end_s, now_s)
        self._targets = dict(self._start_posture)
        self._send()
        return self._go("stand", now_s)

    def _abort(self, now_s: float, reason: str) -> None:
        """Fail safely: with the hand near the valve, lift off and stand first; else just stop."""
        if self._phase in ("look",):
            self._failure = reason
            return
        if self._phase in ("plan", "raise", "over", "above"):
            self._stand_up(now_s, reason)
            return
        self._go_lift(now_s, reason)

    def _finish_failed(self, reason: str) -> SkillStatus:
        self._report(self.ctx.clock())
        return self.fail(reason)

    def _drop(self) -> float:
        span = math.radians(self.params.angle) - self._angle_start
        frac = (self._angle_cmd - self._angle_start) / span if span > 0 else 0.0
        return self._pelvis_drop * float(np.clip(frac, 0.0, 1.0))

    def _solve(self, hand: pin.SE3, drop: float, iterations: int = 300, orient: bool = True) -> None:
        """The planner's `reach`, then the targets are sent; a pose out of reach raises IKError."""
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
        self._send()

    def _stream(self, angle: float, dt: float) -> None:
        """One step of a followed path: the IK warm-started from the last step, a few iterations.
        The gaze slides from the arc's fixed point onto the handle at the descent's speed over the
        clearance (2 s by default) and stays there for the push and the way back: a gaze target
        that jumps as the descent begins swings the head and the waist at once and rocked the
        lever mission's robot onto one sole."""
        self._on_handle = min(1.0, self._on_handle + self.params.descend_speed * dt / self.params.clearance)
        self._solve(self._lever.hand_pose(angle, self._radius, self._depth, self._hand), self._drop(), iterations=30)

    def _send(self) -> None:
        for g in PUSH_GROUPS:
            self._client.target(g, {j: self._targets[j] for j in GROUPS[g]}, speed_scale=self.params.speed_scale)
        self._moved = True

    def _hold(self, now_s: float, state: np.ndarray) -> bool:
        """True while the last posture is still on its way (its lease renewed); a posture the
        supervisor does not get to in MOVE_TIMEOUT_S is a failure."""
        q = state["joint"]["pos"]
        err, worst = max((abs(float(q[JOINT_SLOTS[j]]) - v), j) for j, v in self._targets.items())
        if err <= ARRIVE_TOLERANCE_RAD:
            return False
        if now_s - self._phase_s > MOVE_TIMEOUT_S:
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
        """Filtered push force (N, positive pressing the handle), pelvis height, and the two angles."""
        fz = float(state["ft"][FT_RIGHT_HAND]["fz"]) - self._fz_tare
        push = -PUSH_AXIS_SIGN * fz / math.cos(self._hand.tilt_rad) * FZ_SIGN
        self._force += FORCE_FILTER * (push - self._force)
        if self._phase == "look":
            return
        pelvis = self.ctx.odometry.frame_pose(state, PELVIS_FRAME)
        self._pelvis_min = min(self._pelvis_min, float(pelvis.translation[2]))
        palm = self._T_odom_robot.inverse() * self.ctx.odometry.frame_pose(state, PALM_FRAME)
        if self._phase in ("push", "descend", "confirm"):
            contact = palm.translation + palm.rotation @ CONTACT_IN_PALM
            self._angle_arc = self._lever.angle_of(contact, self._radius, self._depth)
        est = self.ctx.perception.estimate(self.ctx.clock())
        self._seen_fresh = est is not None and est.kind == "lever" and est.age_s < FRESH_S
        if self._seen_fresh:
            self._angle_seen, self._seen_s = est.angle_rad, self.ctx.clock()
            self._seen_at_s = self._seen_s - est.age_s  # when the frame behind it was taken

    def _angle(self) -> float:
        """The lever's angle: perception's while it sees the lever, else the hand's arc (the hand
        hides the handle from the head camera for much of the push)."""
        if self._seen_fresh or not math.isfinite(self._angle_arc):
            return self._angle_seen if math.isfinite(self._angle_seen) else self._angle_start
        return self._angle_arc

    def _figure(self, key: str, value: float) -> None:
        self.figures[key] = round(float(value), 4)

    def _report(self, now_s: float) -> None:
        # The lever's final angle: perception's look after the hand let go (nothing hides the
        # handle then), else the last measure during the push.
        final = self._angle_seen if self._seen_s >= self._push_end_s else self._angle()
        self._figure("lever_angle_deg", math.degrees(final))
        if math.isfinite(self._angle_seen):
            self._figure("lever_angle_seen_deg", math.degrees(self._angle_seen))
        if math.isfinite(self._angle_arc):
            self._figure("lever_angle_arc_deg", math.degrees(self._angle_arc))
        if self._force_n:
            self._figure("push_force_mean_n", self._force_sum / self._force_n)
            self._figure("push_force_max_n", self._force_max)
        self._figure("force_reached_n", self._desired_force)
        if math.isfinite(self._pelvis_z0) and math.isfinite(self._pelvis_min):
            self._figure("pelvis_drop_mm", 1000.0 * (self._pelvis_z0 - self._pelvis_min))
        self._figure("sim_time_s", now_s - self.started_s)
        self.outputs["lever_angle_deg"] = self.figures["lever_angle_deg"]
