"""`approach`: walk up to the valve under visual servoing at the footstep level, the head on the valve.

It reads the valve estimate (perception, odometry frame), chooses where to stand with the sparse
reachable map of the right arm (the hand that turns the valve: the stance from which most of the
rim path or the lever arc is reachable; or, with `placement: facing`, squarely in front at a set
stand-off, the envelope the wheel's grasp and turn are tuned for; or, with `placement: lever`, the
first of a few offsets from the lever's grip point from which push_lever's own planner, dry-running
its whole-body IK one candidate per tick, reaches the whole push), and walks there. The stance is
kept relative to the valve (standoff, lateral offset, yaw offset in the valve's floor frame), so as walking drift shows up in
the estimate the target moves with the valve: at every new step of the walk it re-reads the
estimate and retargets the footsteps if the stance moved by more than a threshold. The head
points at the estimate all the while. When the walk stops it compares the stance (odometry) with
the one the newest estimate asks for and takes small correction walks until it is within the
tolerance. Close up (within `blind_range`) a valve that leaves the camera's view is approached on
its last sighting. It fails with a reason if the valve is lost for too long, a walk is refused or
fails, or the budget runs out.

It never reads the simulator and never writes hubo-ref: the valve is what perception says, the legs
move through the walker, the head by `head` group requests.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from lowlevel.joints import JOINT_SLOTS
from motion.footsteps import Footstep, Stance, stance_of
from motion.leg_ik import FOOT_FRAMES
from motion.lever_plan import LeverGeometry, PushPlanner
from motion.odometry import stance_pose
from motion.srm import SparseReachableMap, build_srm, choose_stance, lever_arc_path, wheel_rim_path
from motion.walker import stance_error
from motion.walking import WalkStatus
from perception.tracker import ValveEstimate
from skills.blackboard import BlackboardContract
from skills.context import SkillContext
from skills.params import param
from skills.push_lever import PushLeverParams
from skills.skill import Skill, SkillStatus
from supervisor.client import SupervisorClient

_NECK_FRAME = "Body_NKY"
#: Lever stances tried after (lever_standoff, lever_lateral) when push_lever's planner finds no hand
#: posture from it that holds with the lever 2 cm off, as (standoff, lateral) in m. From a grid of
#: the planner over the random worlds' levers: a low one (0.82-0.90 m, its arc ending near the
#: knee) is reached from further beside the grip point, the arm hanging at the side instead of
#: folding across the torso; a high one (1.2 m) from nearer, the hand reaching up over the handle.
LEVER_STANCES_AFTER: tuple[tuple[float, float], ...] = (
    (0.45, 0.36),
    (0.35, 0.28),
    (0.50, 0.36),
    (0.40, 0.36),
    (0.35, 0.36),
)
#: Within this of a lever stance chosen from further away (or mid-step), the stance is planned
#: again from the closer look once the walk there stands.
LEVER_REPLAN_M = 0.8
#: How far off its estimate a lever may be for a stance's plan to count: the stance tolerance and
#: the estimate's noise together.
LEVER_PLAN_SHIFT_M = 0.02
#: A walk given up is waited for this long at most to stop (finish its step, close the feet).
STOP_WAIT_S = 5.0
#: The push the lever stance is planned for: push_lever's defaults (the whole 90 deg arc).
_PUSH = PushLeverParams()


@dataclass(frozen=True)
class ApproachParams:
    placement: Literal["srm", "facing", "lever"] = param(
        "srm",
        "srm: the stance from which the sparse reachable map reaches the whole rim or arc; facing: "
        "squarely in front at facing_standoff (the envelope the wheel's grasp and turn are tuned for); "
        "lever: facing the lever's face, the pelvis at lever_standoff out and lever_lateral to the pivot's "
        "side of the grip point (where push_lever's hand reaches the whole arc)",
    )
    facing_standoff: float = param(
        0.50, "pelvis to the valve centre (as perceived) for placement facing", unit="m", min=0.3, max=0.8
    )
    lever_standoff: float = param(0.45, "pelvis to the lever's face for placement lever", unit="m", min=0.3, max=0.8)
    lever_lateral: float = param(
        0.28, "pelvis beside the grip point, towards the pivot, for placement lever", unit="m", min=0.0, max=0.6
    )
    lever_grip_fraction: float = param(
        0.7,
        "where along the handle the hand will push (push_lever's grip_fraction), for placement lever",
        unit="1",
        min=0.6,
        max=1.0,
    )
    standoff_min: float = param(0.3, "nearest the pelvis may stand to the valve's face", unit="m", min=0.2, max=1.0)
    standoff_max: float = param(0.7, "farthest the pelvis may stand from the valve's face", unit="m", min=0.3, max=1.5)
    position_tolerance: float = param(
        0.03, "done when the stance is this close to the chosen one", unit="m", min=0.005, max=0.2
    )
    yaw_tolerance: float = param(
        3.0, "done when the heading is this close to the chosen one", unit="deg", min=0.5, max=20.0
    )
    retarget_distance: float = param(
        0.02, "retarget the footsteps when the chosen stance moves this far", unit="m", min=0.005, max=0.5
    )
    retarget_angle: float = param(
        2.0, "retarget the footsteps when the chosen heading turns this far", unit="deg", min=0.5, max=30.0
    )
    lost_timeout: float = param(
        3.0, "fail when no fresh valve estimate has come for this long", unit="s", min=0.2, max=60.0
    )
    blind_range: float = param(
        0.5,
        "within this of the stance, finish on the last sighting if the valve leaves the view",
        unit="m",
        min=0.0,
        max=1.5,
    )
    corrections: int = param(3, "small correction walks allowed after the walk stops", min=0, max=10)
    budget: float = param(90.0, "fail when not done within this time", unit="s", min=1.0, max=600.0)


class Approach(Skill):
    name = "approach"
    doc = (
        "Walk to the stance in front of the valve from which the right hand reaches its path, servoing on the estimate."
    )
    Params = ApproachParams
    blackboard = BlackboardContract(reads=("valve",), writes=("stance",))

    def __init__(self, ctx, params: Any = None):
        super().__init__(ctx, params)
        self._srm: SparseReachableMap | None = None
        self._head: SupervisorClient | None = None  # the head's requester, from the first start
        self._relative: tuple[float, float, float] | None = None  # the stance in the valve's floor frame
        self._lever_search: _LeverStanceSearch | None = None
        self._lever_replanned = False
        self._wanted: Stance | None = None  # the stance as last seen
        self._target: Stance | None = None  # the stance the walk goes to
        self._last_seen = 0.0
        self._last_step = -2
        self._corrections = 0
        self._head_sent = (math.inf, math.inf)
        self._head_sent_s = -math.inf
        self._start_stance = Stance(0.0, 0.0, 0.0)
        self._failing: tuple[str, float] | None = None  # the reason given up for, and when

    def stands_first(self) -> bool:
        return False  # it moves the robot by walking, which the supervisor judges by the walk's own plan

    def on_start(self, goal: dict[str, Any]) -> None:
        p = self.params
        if p.standoff_min >= p.standoff_max:
            raise ValueError(f"approach: standoff_min ({p.standoff_min}) must be below standoff_max ({p.standoff_max})")
        unknown = sorted(set(goal) - {"valve"})  # the blackboard's estimate: perception's own is fresher
        if unknown:
            raise ValueError(f"approach takes only a 'valve' goal key, got {unknown}")
        self._srm = build_srm(self.ctx.robot, "right_arm")
        self._head = self.ctx.client("approach")
        self._relative = None
        self._lever_search = None
        self._lever_replanned = False
        self._wanted = None
        self._target = None
        self._last_seen = self.started_s
        self._last_step = -2
        self._corrections = 0
        self._head_sent = (math.inf, math.inf)
        self._head_sent_s = -math.inf
        self._start_stance = self.ctx.odometry.stance
        self._failing = None

    # --- geometry ------------------------------------------------------------------------------------

    @staticmethod
    def _valve_frame(est: ValveEstimate) -> Stance:
        """The valve on the floor: at its centre, x out of its face (toward the robot's side)."""
        n = np.asarray(est.normal, float)
        return Stance(float(est.centre[0]), float(est.centre[1]), math.atan2(n[1], n[0]))

    def _feet_offset(self) -> Stance:
        """The walking stance (between the soles) in the pelvis's floor frame, at the measured posture."""
        state = self.ctx.state()
        model_stance = self.ctx.odometry.frame_pose(state, "Body_Hip")
        feet = {side: self.ctx.odometry.frame_pose(state, frame) for side, frame in FOOT_FRAMES.items()}
        steps = {
            s: Footstep(
                s, float(m.translation[0]), float(m.translation[1]), math.atan2(m.rotation[1, 0], m.rotation[0, 0])
            )
            for s, m in feet.items()
        }
        here = stance_of(steps["right"], steps["left"])
        pelvis = Stance(
            float(model_stance.translation[0]),
            float(model_stance.translation[1]),
            math.atan2(model_stance.rotation[1, 0], model_stance.rotation[0, 0]),
        )
        return Stance(*pelvis.relative(here))

    def _choose(self, est: ValveEstimate) -> tuple[float, float, float] | None:
        """Where to stand as (dx, dy, dyaw) in the valve's floor frame (None: still planning)."""
        p = self.params
        if p.placement == "facing":
            pelvis = self._valve_frame(est).compose(p.facing_standoff, 0.0, math.pi)
        elif p.placement == "lever":
            if est.kind != "lever":
                raise _NoStance(f"placement lever needs a lever, the valve seen is a {est.kind}")
            if self._lever_search is None:
                offsets = (
                    (p.lever_standoff, p.lever_lateral),
                    *(o for o in LEVER_STANCES_AFTER if o != (p.lever_standoff, p.lever_lateral)),
                )
                self._lever_search = _LeverStanceSearch(
                    self.ctx, est, self._valve_frame(est), offsets, p.lever_grip_fraction
                )
            found = self._lever_search.step()
            if found is None:
                return None
            pelvis = found
            self.figures.update(
                lever_standoff_m=self._lever_search.offset[0],
                lever_lateral_m=self._lever_search.offset[1],
                lever_plans_tried=self._lever_search.tried,
                lever_plan_robust=self._lever_search.robust,
            )
        else:
            if est.kind == "lever":
                n = np.asarray(est.normal, float)
                handle = np.cross(np.array([0.0, 0.0, 1.0]), n)  # the DRC lever starts horizontal
                path = lever_arc_path(est.centre, n, handle, est.size_m)
            else:
                path = wheel_rim_path(est.centre, est.normal, est.size_m)
            best = choose_stance(path, est.normal, [self._srm], standoff_m=(p.standoff_min, p.standoff_max))
            if best.score <= 0.0:
                raise _NoStance(f"no stance within {p.standoff_min:g}-{p.standoff_max:g} m reaches the valve's path")
            self.figures["srm_score"] = round(best.score, 3)
            pelvis = Stance(best.x, best.y, best.yaw)
        offset = self._feet_offset()
        stance = pelvis.compose(offset.x, offset.y, offset.yaw)
        return self._valve_frame(est).relative(stance)

    # --- the head ------------------------------------------------------------------------------------

    def _look_at(self, now_s: float, est: ValveEstimate) -> None:
        state = self.ctx.state()
        if state is None:
            return
        torso = self.ctx.odometry.frame_pose(state, "Body_Torso")
        neck = self.ctx.odometry.frame_pose(state, _NECK_FRAME)
        d = torso.rotation.T @ (np.asarray(est.centre, float) - neck.translation)
        yaw = math.atan2(d[1], d[0])
        pitch = math.atan2(-d[2], math.hypot(d[0], d[1]))  # positive tilts the camera down
        # NK1 and NK2 turn about the two diagonals: equal angles make a pure pitch.
        each = float(np.clip(pitch / math.sqrt(2.0), -0.5, 0.5))
        yaw = float(np.clip(yaw, -1.2, 1.2))
        moved = max(abs(yaw - self._head_sent[0]), abs(each - self._head_sent[1]))
        if moved > math.radians(1.0) or now_s - self._head_sent_s > 1.0:
            self._head.target("head", {"NKY": yaw, "NK1": each, "NK2": each}, speed_scale=0.5, lease_s=2.0)
            self._head_sent, self._head_sent_s = (yaw, each), now_s

    # --- the loop ------------------------------------------------------------------------------------

    def on_tick(self, now_s: float) -> SkillStatus:
        p, walker = self.params, self.ctx.walker
        if self._failing is not None:
            reason, since = self._failing
            if walker.status is WalkStatus.STOPPED or walker.error or now_s - since > STOP_WAIT_S:
                return self.fail(reason)
            return SkillStatus.RUNNING
        if now_s - self.started_s > p.budget:
            return self._give_up(f"not at the valve after the {p.budget:g} s budget")
        if walker.error:
            return self._give_up(f"walk failed: {walker.error}")
        est = self.ctx.perception.estimate(now_s)
        if est is None and self._lever_replanned and self._relative is None:
            # Planning again standing close up, the lever can be out of the camera's view (its
            # handle runs out of the image): it does not move, and the tracker's last estimate
            # is the closest look there was.
            est = self.ctx.perception.tracker.estimate(now_s)
        if est is not None:
            self._last_seen = now_s
            self._look_at(now_s, est)
            try:
                if self._relative is None:
                    self._relative = self._choose(est)
            except _NoStance as err:
                return self._give_up(str(err))
            if self._relative is None:
                return SkillStatus.RUNNING
            wanted = self._valve_frame(est).compose(*self._relative)
            self._wanted = wanted
        elif self._wanted is not None and stance_error(self.ctx.odometry.stance, self._wanted)[0] <= p.blind_range:
            # Close up the valve can leave the camera's view (a lever's handle runs out of the image):
            # the last sighting, a step or two away, is better than giving up at the door.
            wanted = self._wanted
            if now_s - self._head_sent_s > 1.0:
                self._head.keepalive("head", lease_s=2.0)
                self._head_sent_s = now_s
        else:
            if now_s - self._last_seen > p.lost_timeout:
                return self._give_up(
                    f"valve lost: no fresh estimate for {now_s - self._last_seen:.1f} s (timeout {p.lost_timeout:g} s)"
                )
            return SkillStatus.RUNNING
        step = walker.step_index
        if walker.status is WalkStatus.STOPPED:
            if self._replan_lever_standing(wanted):
                return SkillStatus.RUNNING
            here = self.ctx.odometry.stance
            dist, dyaw = stance_error(here, wanted)
            self.figures.update(final_error_m=round(dist, 4), final_error_deg=round(dyaw, 2))
            if dist <= p.position_tolerance and dyaw <= p.yaw_tolerance:
                self.outputs["stance"] = wanted
                moved = math.hypot(here.x - self._start_stance.x, here.y - self._start_stance.y)
                self.figures.update(walked_m=round(moved, 3), corrections=self._corrections)
                self._release_head()
                return self.succeed(f"at the valve: {1000 * dist:.0f} mm, {dyaw:.1f} deg from the chosen stance")
            if self._target is not None:
                if self._corrections >= p.corrections:
                    return self._give_up(
                        f"still {1000 * dist:.0f} mm, {dyaw:.1f} deg off after {self._corrections} correction walks"
                    )
                self._corrections += 1
            return self._walk(wanted)
        if step != self._last_step and self._target is not None:  # a walk of ours (not find_valve's turn)
            self._last_step = step
            dist, dyaw = stance_error(wanted, self._target)
            if dist > p.retarget_distance or dyaw > p.retarget_angle:
                self.figures["retargets"] = int(self.figures.get("retargets", 0)) + 1
                return self._walk(wanted)
        return SkillStatus.RUNNING

    def _replan_lever_standing(self, wanted: Stance) -> bool:
        """A lever stance chosen from afar or mid-step is planned again, once, standing within
        LEVER_REPLAN_M of it (a correction walk then takes the robot to the new one).

        From 2.4 m the lever's height and length are a few centimetres off (sigma 13 mm), and a
        stance planned from them leaves push_lever, planning again with its close look, missing the
        arc by 10-20 mm. Standing, because the plan is made for the posture push_lever will start
        from: mid-step the pelvis sways over the support foot and the swing leg is folded, and a
        stance planned then puts the standing pelvis several centimetres from the one planned for.
        """
        if self.params.placement != "lever" or self._lever_replanned:
            return False
        if stance_error(self.ctx.odometry.stance, wanted)[0] > LEVER_REPLAN_M:
            return False
        self._lever_replanned = True
        if self._lever_search is not None and self._lever_search.planned_standing_within(LEVER_REPLAN_M):
            return False
        self._relative, self._lever_search, self._target = None, None, None
        self.figures["lever_replanned"] = True
        return True

    def _walk(self, stance: Stance) -> SkillStatus:
        try:
            self.ctx.walker.walk_to(stance)
        except ValueError as err:
            return self._give_up(f"cannot walk to {stance}: {err}")
        self._target = stance
        return SkillStatus.RUNNING

    def _give_up(self, reason: str) -> SkillStatus:
        """Fail once the robot stands: a walk given up mid-step finishes its step and closes the
        feet first, since until then one foot carries the robot and the supervisor judges every
        motion of the next skill (a head scan to find the valve again) on that foot alone."""
        self.on_halt()
        if self.ctx.walker.status is WalkStatus.STOPPED or self.ctx.walker.error:
            return self.fail(reason)
        self._failing = (reason, self.ctx.clock())
        return SkillStatus.RUNNING

    def _release_head(self) -> None:
        if self._head is not None:
            self._head.cancel("head")

    def on_halt(self) -> None:
        if self.ctx.walker.status is not WalkStatus.STOPPED:
            self.ctx.walker.stop()
        self._release_head()


class _NoStance(Exception):
    """The reachable map finds no stance for the estimate."""


class _LeverStanceSearch:
    """The first lever stance (of `offsets`: standoff, lateral beside the grip point) from which
    push_lever's planner reaches the whole push, also with the lever LEVER_PLAN_SHIFT_M off; one
    hand posture per `step`, so a tick stays short."""

    def __init__(
        self,
        ctx: SkillContext,
        est: ValveEstimate,
        valve_frame: Stance,
        offsets: tuple[tuple[float, float], ...],
        grip_fraction: float,
    ) -> None:
        state = ctx.state()
        self._posture = {j: float(state["joint"]["pos"][JOINT_SLOTS[j]]) for j in ctx.robot.joints}
        self._from = ctx.odometry.stance
        self._standing = ctx.walker.status is WalkStatus.STOPPED
        self._robot, self._est, self._frame = ctx.robot, est, valve_frame
        self._offsets, self._grip_fraction = list(offsets), grip_fraction
        self._index = -1
        self._planner: PushPlanner | None = None
        self._pelvis: Stance | None = None
        self.tried = 0
        self.robust = True
        self._fallback: tuple[int, Stance] | None = None
        self._misses: list[str] = []

    def planned_standing_within(self, distance_m: float) -> bool:
        """Whether the plan was made standing, within `distance_m` of the stance it chose."""
        return self._standing and self._pelvis is not None and stance_error(self._from, self._pelvis)[0] <= distance_m

    @property
    def offset(self) -> tuple[float, float]:
        return self._offsets[self._index]

    def step(self) -> Stance | None:
        """The pelvis stance once a plan is found, None while searching; _NoStance when none reaches.

        With no plan that holds with the lever off, the first stance whose plan reaches the
        estimated lever is taken (`robust` False): push_lever plans again from its closer look."""
        if self._planner is None or self._planner.exhausted:
            if self._next_stance():
                return self._pelvis
        self.tried += 1
        plan = self._planner.try_next()
        if plan is None:
            return None
        if self._planner.holds_when_shifted(plan, LEVER_PLAN_SHIFT_M):
            return self._pelvis
        if self._fallback is None:
            self._fallback = (self._index, self._pelvis)
        return None

    def _next_stance(self) -> bool:
        """On to the next offset; True when the offsets are spent and the fallback is taken."""
        if self._planner is not None:
            self._misses.append(
                f"{self.offset[0]:.2f} m out, {self.offset[1]:.2f} m beside: no hand posture "
                f"reaches it with the lever {100 * LEVER_PLAN_SHIFT_M:.0f} cm off"
            )
        self._index += 1
        if self._index >= len(self._offsets):
            if self._fallback is None:
                raise _NoStance(
                    "push_lever's planner reaches the lever's whole push from no lever stance ("
                    + "; ".join(self._misses)
                    + ")"
                )
            (self._index, self._pelvis), self.robust = self._fallback, False
            return True
        standoff, lateral = self.offset
        # The valve frame's +y is the handle's direction at 0 deg (z x normal): the grip point is
        # that far along it, and the pelvis stands on the pivot's side of it, facing the face.
        grip = self._grip_fraction * self._est.size_m
        self._pelvis = self._frame.compose(standoff, grip - lateral, math.pi)
        lever = LeverGeometry.from_estimate(self._est, stance_pose(self._pelvis).inverse())
        self._planner = PushPlanner(
            self._robot,
            self._posture,
            lever,
            angle_start=float(np.clip(self._est.angle_rad, 0.0, math.pi / 2)),
            angle_goal=math.radians(_PUSH.angle),
            grip_fraction=self._grip_fraction,
            clearance=_PUSH.clearance,
            pelvis_drop=_PUSH.pelvis_drop,
        )
        return False
