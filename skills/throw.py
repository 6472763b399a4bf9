"""The `throw` skill: the first pitch (thesis 0.7), a ball held in the right hand thrown at a
release speed, elevation and direction, through the thesis's six stages.

- setup: the throw is planned from the measured stance (`motion.throw_plan`, by `keyframe` or
  `srm`) and judged whole as the supervisor will judge it; a throw the motors or the balance
  cannot make fails here, with the reason (which joint, how much torque against what limit),
  before anything moves. Then the fingers close on the ball by their drive.
- wind-up: both arms to the plan's first posture (the left counter-swings), by supervisor targets;
- pitch, release, follow-through: the planned arm and finger postures streamed at 200 Hz
  (`motion.stream_player`); the fingers are told to open at the planned instant, the hand brakes,
  and the ball leaves by physics;
- reset: arms home, fingers open.
The stages run on a `skills.phases.PhaseMachine` (one way through, in `TRANSITIONS`); the groups
are owned through `skills.streamed_groups`. It moves the robot only through supervisor requests
and reads only hubo-state: where the ball went is the referee's to say.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from lowlevel.joints import HOME_POSTURE
from motion.body_checks import BodyChecks, stand_of
from motion.keyframes import load_keyframes
from motion.srm import build_srm
from motion.stream_player import Score
from motion.throw_plan import (
    ARM,
    COUNTER_ARM,
    SPEED_SHARE,
    ThrowPlan,
    ThrowPlanner,
    ThrowRefused,
    ThrowRequest,
)
from skills.hand import FINGERS_CLOSED, FINGERS_OPEN, finger_positions, measured_joints
from skills.params import param
from skills.phases import PhaseMachine
from skills.skill import Skill, SkillStatus
from skills.streamed_groups import StreamedGroups
from supervisor.requests import GROUPS

KEYFRAME_DIR = Path(__file__).resolve().parents[1] / "missions" / "keyframes"
HAND = "right_hand"
ARMS = (ARM, COUNTER_ARM)
#: The pitch's stream starts this long after the tick that sends it (the player's first sample
#: must not be due before the supervisor has the arms at rest on the wind-up pose).
STREAM_LEAD_S = 0.05
#: The wind-up is reached when every arm joint is this close to its pose (servo sag is ~0.2 deg)
#: and the supervisor's reference is on it: the stream's first posture must not jump from it.
WINDUP_TOLERANCE_RAD = math.radians(1.5)
#: The fingers open along the fastest profile the supervisor streams unshaped: the stream's
#: acceleration bound and the fingers' speed, each with the planner's headroom.
FINGER_OPEN_SPEED_SHARE = SPEED_SHARE
#: The grip: every finger driven this far past where it touches the ball. The finger drive gives
#: a duty of 3/rad of that, so this is full duty from the first cycle, where a target far past the
#: ball (closed, 1.55 rad) reaches it only along the supervisor's finger ramp.
GRIP_LEAD_RAD = 0.34
#: Fingers closed on the ball: every finger slower than this (rad/s) by the measured positions.
GRIP_STILL_RAD_S = 0.05


class Stage(enum.StrEnum):
    SETUP = "setup"
    WIND_UP = "wind-up"
    PITCH = "pitch"
    RELEASE = "release"
    FOLLOW_THROUGH = "follow-through"
    RESET = "reset"


#: The one way through: each stage and the one after it (RESET ends the skill).
TRANSITIONS: dict[Stage, tuple[Stage, ...]] = {
    Stage.SETUP: (Stage.WIND_UP,),
    Stage.WIND_UP: (Stage.PITCH,),
    Stage.PITCH: (Stage.RELEASE,),
    Stage.RELEASE: (Stage.FOLLOW_THROUGH,),
    Stage.FOLLOW_THROUGH: (Stage.RESET,),
    Stage.RESET: (),
}


@dataclass(frozen=True)
class ThrowParams:
    method: Literal["keyframe", "srm"] = param(
        "keyframe", "keyframe: key poses and the velocity line; srm: the line found in the sparse reachable map"
    )
    speed: float = param(4.8, "release speed of the hand", unit="m/s", min=0.5, max=8.0)
    elevation: float = param(40.0, "release direction above the horizontal", unit="deg", min=-10.0, max=80.0)
    direction: float = param(0.0, "release direction from straight ahead, left positive", unit="deg", min=-45, max=45)
    keyframes: str = param("pitch", "the key poses (keyframe method): a file of missions/keyframes/, without .yaml")
    open_lead: float = param(
        0.0,
        "the fingers are told to open this long before the planned release (negative: after it)",
        unit="s",
        min=-0.2,
        max=0.2,
    )
    counter_swing: float = param(1.0, "share of the right shoulder's swing the left one mirrors", min=0.0, max=1.0)
    grip_time: float = param(1.0, "longest wait for the fingers to close on the ball", unit="s", min=0.2, max=5.0)
    windup_speed: float = param(0.4, "fraction of the joint limits for the wind-up and the reset", min=0.05, max=1.0)
    stage_timeout: float = param(8.0, "longest the wind-up or the reset may take", unit="s", min=1.0, max=60.0)
    seed: int = param(0, "the srm method's draw of the line's start in the map")


class Throw(Skill):
    name = "throw"
    doc = "Throw the ball held in the right hand at a release speed, elevation and direction (the first pitch)."
    Params = ThrowParams

    def __init__(self, ctx, params: Any = None):
        super().__init__(ctx, params)
        self.phases = PhaseMachine(TRANSITIONS, Stage.SETUP)
        self.plan: ThrowPlan | None = None
        self.score: Score | None = None
        self.groups: StreamedGroups | None = None
        self._fingers_before: np.ndarray | None = None
        self._last_tick_s: float | None = None
        self._grip: dict[str, float] = {}
        self._planner_accel = 0.0
        self._stages = {
            Stage.SETUP: self._setup,
            Stage.WIND_UP: self._wind_up,
            Stage.PITCH: self._pitch,
            Stage.RELEASE: self._release,
            Stage.FOLLOW_THROUGH: self._follow_through,
            Stage.RESET: self._reset,
        }

    # --- life cycle ----------------------------------------------------------------------------

    def on_start(self, goal: dict[str, Any]) -> None:
        if goal:
            raise ValueError(f"{self.name}: takes no goal, got {sorted(goal)}")
        if self.params.method == "keyframe" and not (KEYFRAME_DIR / f"{self.params.keyframes}.yaml").is_file():
            known = ", ".join(sorted(p.stem for p in KEYFRAME_DIR.glob("*.yaml")))
            raise ValueError(f"{self.name}: no keyframe file {self.params.keyframes!r}; known: {known}")
        self.groups = StreamedGroups(self.ctx, self.name)
        self.phases.restart(Stage.SETUP, self.ctx.clock())
        self.plan, self.score, self._fingers_before, self._last_tick_s = None, None, None, None

    @property
    def stage(self) -> Stage:
        return self.phases.phase

    @property
    def shaped(self) -> list[str]:
        """The supervisor's SHAPED answers to this run's requests."""
        return self.groups.shaped if self.groups is not None else []

    def on_tick(self, now_s: float) -> SkillStatus:
        groups = self.groups
        assert groups is not None
        refused = groups.poll()
        if groups.shaped:
            self.figures["shaped"] = len(groups.shaped)
        if refused is not None:
            self._stop()
            return self.fail(f"{self.stage.value}: the supervisor refused: {refused}")
        state = self.ctx.state()
        if state is None:
            return SkillStatus.RUNNING
        groups.keepalive()
        return self._stages[self.stage](now_s, state)

    def on_halt(self) -> None:
        self._stop()

    # --- stages --------------------------------------------------------------------------------

    def _advance(self, to: Stage, now_s: float, why: str) -> None:
        self.phases.advance(to, now_s, why)
        self.ctx.log("INFO", f"{self.name}: {to.value}")

    def _setup(self, now_s: float, state: np.ndarray) -> SkillStatus:
        if self.plan is None:
            try:
                self.plan = self._plan(state)
            except ThrowRefused as err:
                return self.fail(f"refused before moving: {err}")
            touching = finger_positions(state)
            self._grip = {j: float(v) + GRIP_LEAD_RAD for j, v in zip(GROUPS[HAND], touching, strict=True)}
            self._send(HAND, self._grip)
            return SkillStatus.RUNNING
        fingers = finger_positions(state)
        dt = now_s - (self._last_tick_s if self._last_tick_s is not None else now_s)
        still = self._fingers_before is not None and bool(
            np.all(np.abs(fingers - self._fingers_before) <= GRIP_STILL_RAD_S * dt)
        )
        self._fingers_before, self._last_tick_s = fingers, now_s
        waited = self.phases.elapsed(now_s)
        if (still and waited > 0.3) or waited > self.params.grip_time:
            self.figures["grip_rad"] = round(float(np.mean(fingers)), 3)
            for group in ARMS:
                self._send(group, self._plan_posture(0, group), self.params.windup_speed)
            self._advance(Stage.WIND_UP, now_s, "the fingers closed on the ball")
        return SkillStatus.RUNNING

    def _wind_up(self, now_s: float, state: np.ndarray) -> SkillStatus:
        plan = self.plan
        assert plan is not None
        measured = measured_joints(state)
        pose = {j: v for g in ARMS for j, v in self._plan_posture(0, g).items()}
        worst = max(abs(measured[j] - v) for j, v in pose.items())
        assert self.groups is not None
        if self.groups.on_pose(state, pose, WINDUP_TOLERANCE_RAD):
            self.score = self._score(plan, now_s + STREAM_LEAD_S)
            self.groups.play(self.score)
            self.figures["planned_release_s"] = round(self.score.start_s + plan.release_index * plan.period_s, 3)
            self._advance(Stage.PITCH, now_s, "at rest on the wind-up pose: the pitch streamed")
            return SkillStatus.RUNNING
        if self.phases.elapsed(now_s) > self.params.stage_timeout:
            self._stop()
            return self.fail(f"wind-up: the arms are {math.degrees(worst):.1f} deg from the wind-up pose")
        return SkillStatus.RUNNING

    def _pitch(self, now_s: float, state: np.ndarray) -> SkillStatus:
        return self._streamed_stage(now_s, Stage.RELEASE)

    def _release(self, now_s: float, state: np.ndarray) -> SkillStatus:
        return self._streamed_stage(now_s, Stage.FOLLOW_THROUGH)

    def _follow_through(self, now_s: float, state: np.ndarray) -> SkillStatus:
        groups = self.groups
        assert groups is not None
        if groups.playing:
            return SkillStatus.RUNNING
        groups.hand_back(self.score.groups if self.score else ())
        for group in ARMS:
            self._send(group, {j: HOME_POSTURE.get(j, 0.0) for j in GROUPS[group]}, self.params.windup_speed)
        self._send(HAND, {j: FINGERS_OPEN for j in GROUPS[HAND]})
        self._advance(Stage.RESET, now_s, "the stream ended")
        return SkillStatus.RUNNING

    def _reset(self, now_s: float, state: np.ndarray) -> SkillStatus:
        measured = measured_joints(state)
        worst = max(abs(measured[j] - HOME_POSTURE.get(j, 0.0)) for g in ARMS for j in GROUPS[g])
        if worst <= WINDUP_TOLERANCE_RAD:
            self._stop()
            plan = self.plan
            assert plan is not None
            v = plan.hand_velocity
            return self.succeed(
                f"thrown by {self.params.method} at a planned {np.linalg.norm(v):.2f} m/s, "
                f"{math.degrees(math.atan2(v[2], np.linalg.norm(v[:2]))):.1f} deg up "
                f"(peak torque {plan.peak_torque_ratio:.0%} of {plan.peak_torque_joint}'s allowed); arms home"
            )
        if self.phases.elapsed(now_s) > self.params.stage_timeout:
            self._stop()
            return self.fail(f"reset: the arms are {math.degrees(worst):.1f} deg from home")
        return SkillStatus.RUNNING

    def _streamed_stage(self, now_s: float, until: Stage) -> SkillStatus:
        plan, score = self.plan, self.score
        assert plan is not None and score is not None
        if now_s >= score.start_s + plan.stages_s[until.value][0] or not self.ctx.player.playing:
            self._advance(until, now_s, "on the plan's clock")
        return SkillStatus.RUNNING

    # --- helpers -------------------------------------------------------------------------------

    def _plan(self, state: np.ndarray) -> ThrowPlan:
        robot = self.ctx.robot
        checks = BodyChecks(robot)
        measured = measured_joints(state)
        posture = {**measured, **{j: FINGERS_CLOSED for j in GROUPS[HAND]}}
        posture.update({j: v for j, v in zip(GROUPS[HAND], finger_positions(state), strict=True)})
        stand = stand_of(state, posture, checks.balance)
        p = self.params
        request = ThrowRequest(
            p.method, p.speed, p.elevation, p.direction, counter_swing=p.counter_swing, open_lead_s=p.open_lead
        )
        planner = ThrowPlanner(robot, checks)
        self._planner_accel = planner.stream_accel
        if p.method == "keyframe":
            keyframes = load_keyframes(KEYFRAME_DIR / f"{p.keyframes}.yaml", robot)
            plan = planner.plan(request, stand, keyframes=keyframes)
        else:
            plan = planner.plan(request, stand, srm=build_srm(robot, ARM), seed=p.seed)
        self.figures.update(
            {
                "planned_speed_m_s": round(float(np.linalg.norm(plan.hand_velocity)), 3),
                "planned_peak_torque_ratio": round(plan.peak_torque_ratio, 3),
                "planned_peak_torque_joint": plan.peak_torque_joint,
                "planned_min_balance_margin_m": round(plan.min_balance_margin_m, 4),
                "slowdown": round(plan.slowdown, 3),
            }
        )
        return plan

    def _plan_posture(self, index: int, group: str) -> dict[str, float]:
        plan = self.plan
        assert plan is not None
        return {j: plan.posture(index)[j] for j in GROUPS[group]}

    def _score(self, plan: ThrowPlan, start_s: float) -> Score:
        groups = {
            g: np.array([[row[plan.joint_names.index(j)] for j in GROUPS[g]] for row in plan.positions]) for g in ARMS
        }
        grip = np.array([self._grip[j] for j in GROUPS[HAND]])
        n = len(plan.positions)
        first = min(max(plan.open_index, 0), n - 1)
        fingers = np.tile(grip, (n, 1))
        fingers[first:] = np.maximum(grip[None, :] - self._opening(plan.period_s, n - first)[:, None], FINGERS_OPEN)
        groups[HAND] = fingers
        return Score(start_s, plan.period_s, groups)

    def _opening(self, period_s: float, samples: int) -> np.ndarray:
        """How far (rad) the fingers have opened at each sample from the command to open: at the
        stream's acceleration bound up to the fingers' speed limit (the supervisor's own)."""
        accel = self._planner_accel
        speed = FINGER_OPEN_SPEED_SHARE * min(self.ctx.robot.joints[j].vmax for j in GROUPS[HAND])
        v = np.minimum(accel * period_s * np.arange(1, samples + 1), speed)
        return np.cumsum(v) * period_s

    def _send(self, group: str, joints: dict[str, float], speed_scale: float = 1.0) -> None:
        assert self.groups is not None
        self.groups.send(group, joints, speed_scale)

    def _stop(self) -> None:
        if self.groups is None:
            self.ctx.player.stop()
            return
        self.groups.release_all()
