"""The `play_mocap` skill: a BVH motion-capture clip played on the robot's arms, balanced and free
of self-collision (thesis 0.7.2), through the supervisor.

Stages (a `skills.phases.PhaseMachine`, transitions in `TRANSITIONS`; the groups owned through
`skills.streamed_groups`): map (the clip read, mapped onto the arms and filtered
by the supervisor's own checks in `motion.mocap_retarget`, before anything moves), lead-in (both
arms to the clip's first played posture by supervisor targets), play (the clip streamed at 200 Hz
by `motion.stream_player`), home (the arms back to the home posture). The feet stay planted: the
clip's legs are not played. Figures: per joint the RMS error of the played motion against the
mapped one, the frames shaped or refused and why, the mapped angles clipped to a joint's range.
It moves the robot only through supervisor requests and reads only hubo-state.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lowlevel.joints import HOME_POSTURE
from motion.body_checks import BodyChecks, stand_of
from motion.mocap_retarget import MappedMotion, MocapError, MocapRetargeter, load_bvh, resample
from motion.stream_player import Score
from skills.hand import measured_joints
from skills.params import param
from skills.phases import PhaseMachine
from skills.skill import Skill, SkillStatus
from skills.streamed_groups import StreamedGroups
from supervisor.requests import GROUPS

REPO = Path(__file__).resolve().parents[1]
ARMS = ("right_arm", "left_arm")
PERIOD_S = 0.005
STREAM_LEAD_S = 0.05
TOLERANCE_RAD = math.radians(1.5)


class Stage(enum.StrEnum):
    MAP = "map"
    LEAD_IN = "lead-in"
    PLAY = "play"
    HOME = "home"


TRANSITIONS: dict[Stage, tuple[Stage, ...]] = {
    Stage.MAP: (Stage.LEAD_IN,),
    Stage.LEAD_IN: (Stage.PLAY,),
    Stage.PLAY: (Stage.HOME,),
    Stage.HOME: (),
}


@dataclass(frozen=True)
class PlayMocapParams:
    clip: str = param("mocap/wave.bvh", "the BVH file (a path, relative to the repository if not absolute)")
    unit: float = param(0.01, "the clip's length unit in metres (0.01: centimetres)", min=0.001, max=1.0)
    speed_scale: float = param(0.4, "fraction of the joint limits for the lead-in and the way home", min=0.05, max=1.0)
    stage_timeout: float = param(10.0, "longest the lead-in or the way home may take", unit="s", min=1.0, max=60.0)


class PlayMocap(Skill):
    name = "play_mocap"
    doc = "Play a BVH motion-capture clip on the arms, filtered to stay balanced and free of self-collision."
    Params = PlayMocapParams

    def __init__(self, ctx, params: Any = None):
        super().__init__(ctx, params)
        self.phases = PhaseMachine(TRANSITIONS, Stage.MAP)
        self.motion: MappedMotion | None = None
        self.score: Score | None = None
        self.groups: StreamedGroups | None = None
        self._stages = {
            Stage.MAP: self._map,
            Stage.LEAD_IN: self._lead_in,
            Stage.PLAY: self._play,
            Stage.HOME: self._home,
        }

    @property
    def clip_path(self) -> Path:
        p = Path(self.params.clip)
        return p if p.is_absolute() else REPO / p

    def on_start(self, goal: dict[str, Any]) -> None:
        if goal:
            raise ValueError(f"{self.name}: takes no goal, got {sorted(goal)}")
        if not self.clip_path.is_file():
            raise ValueError(f"{self.name}: no clip {self.params.clip!r} (looked at {self.clip_path})")
        self.groups = StreamedGroups(self.ctx, self.name)
        self.phases.restart(Stage.MAP, self.ctx.clock())
        self.motion, self.score = None, None

    @property
    def stage(self) -> Stage:
        return self.phases.phase

    def on_tick(self, now_s: float) -> SkillStatus:
        groups = self.groups
        assert groups is not None
        refused = groups.poll()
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

    def _first(self) -> dict[str, dict[str, float]]:
        assert self.motion is not None
        first = dict(zip(self.motion.joint_names, map(float, self.motion.played[0]), strict=True))
        return {g: {j: first.get(j, HOME_POSTURE.get(j, 0.0)) for j in GROUPS[g]} for g in ARMS}

    def _map(self, now_s: float, state: np.ndarray) -> SkillStatus:
        checks = BodyChecks(self.ctx.robot)
        stand = stand_of(state, measured_joints(state), checks.balance)
        try:
            clip = load_bvh(self.clip_path, self.params.unit)
        except MocapError as err:
            return self.fail(str(err))
        self.motion = MocapRetargeter(self.ctx.robot, checks).retarget(clip, stand)
        report = self.motion.report
        self.figures.update({k: v for k, v in report.as_dict().items() if not isinstance(v, dict)})
        self.figures.update({f"rms_error_deg_{j}": round(e, 2) for j, e in report.rms_error_deg.items()})
        for what, counts in (("shaped", report.shaped), ("refused", report.refused), ("clipped", report.clipped)):
            self.figures[f"{what}_why"] = "; ".join(f"{n} x {why}" for why, n in counts.most_common()) or "none"
        self.outputs["mocap"] = self.motion.report.as_dict()
        for group, joints in self._first().items():
            self._send(group, joints)
        self.phases.advance(Stage.LEAD_IN, now_s, "the clip mapped and filtered")
        return SkillStatus.RUNNING

    def _lead_in(self, now_s: float, state: np.ndarray) -> SkillStatus:
        pose = {j: v for joints in self._first().values() for j, v in joints.items()}
        assert self.groups is not None
        if self.groups.on_pose(state, pose, TOLERANCE_RAD):
            assert self.motion is not None
            samples = resample(self.motion, PERIOD_S)
            cols = {j: k for k, j in enumerate(self.motion.joint_names)}
            groups = {
                g: np.column_stack(
                    [samples[:, cols[j]] if j in cols else np.full(len(samples), pose[j]) for j in GROUPS[g]]
                )
                for g in ARMS
            }
            self.score = Score(now_s + STREAM_LEAD_S, PERIOD_S, groups)
            self.groups.play(self.score)
            self.phases.advance(Stage.PLAY, now_s, "at rest on the clip's first posture")
        elif self.phases.elapsed(now_s) > self.params.stage_timeout:
            self._stop()
            measured = measured_joints(state)
            worst = max(abs(measured[j] - v) for j, v in pose.items())
            return self.fail(
                f"lead-in: the arms are {math.degrees(worst):.1f} deg from the clip's first posture "
                "(or the boards do not follow the supervisor)"
            )
        return SkillStatus.RUNNING

    def _play(self, now_s: float, state: np.ndarray) -> SkillStatus:
        assert self.groups is not None
        if self.groups.playing:
            return SkillStatus.RUNNING
        self.groups.hand_back(ARMS)
        for group in ARMS:
            self._send(group, {j: HOME_POSTURE.get(j, 0.0) for j in GROUPS[group]})
        self.phases.advance(Stage.HOME, now_s, "the clip played")
        return SkillStatus.RUNNING

    def _home(self, now_s: float, state: np.ndarray) -> SkillStatus:
        measured = measured_joints(state)
        worst = max(abs(measured[j] - HOME_POSTURE.get(j, 0.0)) for g in ARMS for j in GROUPS[g])
        if worst <= TOLERANCE_RAD:
            self._stop()
            r = self.motion.report if self.motion else None
            worst_rms = max(r.rms_error_deg.items(), key=lambda kv: kv[1]) if r and r.rms_error_deg else ("-", 0.0)
            return self.succeed(
                f"played {r.frames if r else 0} frames: {sum(r.shaped.values()) if r else 0} shaped, "
                f"{sum(r.refused.values()) if r else 0} refused; largest RMS error {worst_rms[1]:.1f} deg ({worst_rms[0]})"
            )
        if self.phases.elapsed(now_s) > self.params.stage_timeout:
            self._stop()
            return self.fail(f"home: the arms are {math.degrees(worst):.1f} deg from home")
        return SkillStatus.RUNNING

    def _send(self, group: str, joints: dict[str, float]) -> None:
        assert self.groups is not None
        self.groups.send(group, joints, self.params.speed_scale)

    def _stop(self) -> None:
        if self.groups is None:
            self.ctx.player.stop()
            return
        self.groups.release_all()
