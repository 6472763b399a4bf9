"""push_lever's way back from the handle: lift off, the hand back towards the robot and out to the side,
then the start posture, standing upright; a step that is refused or out of reach is skipped.

`StandingBack` is a part of `skills.push_lever.PushLever` (a mixin: it runs on the skill's own
state, the lever's geometry, the push's command and the targets sent, and moves through its
`_solve`, `_send`, `_hold` and `_go`). It decides nothing about the push itself, but for its
outcome: once standing, a lever seen short of the push's goal fails the skill.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from motion.ik import IKError
from motion.lever_plan import RETREAT_M, STOP_RAD
from skills.push_lever_config import CLEAR_HAND_M
from skills.push_lever_phases import Phase
from skills.skill import SkillStatus


class StandingBack:
    """The lift, retreat, clear and stand phases, and the two ways into them."""

    def _tick_lift(self, now_s: float, dt: float, state: np.ndarray) -> SkillStatus:
        if self._hold(now_s, state):
            return SkillStatus.RUNNING
        # Away from the handle (back along the push line) and towards the robot, still crouched.
        at = self._handle_angle()
        pose = self._lever.hand_pose(at, self._radius, -self.params.clearance, self._hand)
        away = pin.SE3(
            pose.rotation, pose.translation + RETREAT_M * (self._lever.normal - 0.5 * self._lever.push_direction(at))
        )
        # Out of reach, the hand's place matters more than its orientation; and with neither, the
        # hand goes out to the side (clear) from here rather than straight to the start posture:
        # that line sweeps down through the handle, pushing a light lever on past where the push
        # left it and loading the robot onto one foot.
        for orient in (True, False):
            try:
                self._solve(away, self._drop(), orient=orient)
                return self._go(Phase.RETREAT, now_s)
            except IKError as err:
                miss = err
        self.ctx.log("WARN", f"push_lever: retreat step skipped, whole-body IK failed: {miss}")
        self._skipped_back_step()
        return self._tick_retreat(now_s, dt, state)

    def _tick_retreat(self, now_s: float, dt: float, state: np.ndarray) -> SkillStatus:
        if self._hold(now_s, state):
            return SkillStatus.RUNNING
        # The hand out to the side while the pelvis rises: from there the arm drops to the start
        # posture without sweeping the wrist across the torso.
        self._solve(pin.SE3(np.eye(3), CLEAR_HAND_M), 0.0, orient=False)
        return self._go(Phase.CLEAR, now_s)

    def _tick_clear(self, now_s: float, dt: float, state: np.ndarray) -> SkillStatus:
        if self._hold(now_s, state):
            return SkillStatus.RUNNING
        self._targets = dict(self._start_posture)
        self._send()
        return self._go(Phase.STAND, now_s)

    def _tick_stand(self, now_s: float, dt: float, state: np.ndarray) -> SkillStatus:
        if self._hold(now_s, state):
            return SkillStatus.RUNNING
        self.on_halt()  # release the groups: the supervisor holds the standing posture
        self._report(now_s)
        if self._failure is not None:
            return self.fail(self._failure)
        # Seen at rest, the hand off it, the lever's angle is good to about a degree: better than
        # the hand's arc or a look past the arm while pushing. Short of the goal, the push failed
        # (and can be tried again from where the lever is), whatever the push's own measure said.
        seen = self._senses.angle_seen
        if self._senses.seen_fresh and seen < self._done_rad:
            return self.fail(
                f"the lever is seen at {math.degrees(seen):.2f} deg once the hand is off it, short of "
                f"{math.degrees(self._done_rad):.1f} deg (asked {self.params.angle:g}; the push measured "
                f"{self.figures.get('angle_turned_deg', 0.0) + math.degrees(self._angle_start):.1f} deg): standing again"
            )
        return self.succeed(
            f"lever pushed to {self.figures['lever_angle_deg']:.1f} deg (asked {self.params.angle:g}), "
            f"mean push {self.figures.get('push_force_mean_n', 0.0):.0f} N, "
            f"pelvis down {self.figures.get('pelvis_drop_mm', 0.0):.0f} mm, standing again"
        )

    def _handle_angle(self) -> float:
        """Where the handle is, for the hand's way off it: where the push sent the hand, but never
        past the stop, which holds the handle there."""
        return min(self._angle_cmd, STOP_RAD)

    def _go_lift(self, now_s: float, failure: str | None) -> SkillStatus:
        self._push_end_s = min(self._push_end_s, now_s)
        if failure is not None and self._failure is None:
            self._failure = failure
        off = self._lever.hand_pose(self._handle_angle(), self._radius, -self.params.clearance, self._hand)
        try:
            self._solve(off, self._drop())
        except IKError:
            try:  # the hand's place matters more than its orientation to get it off the handle
                self._solve(off, self._drop(), orient=False)
            except IKError as err:
                self.ctx.log("WARN", f"push_lever: lift off skipped, whole-body IK failed: {err}")
                self._skipped_back_step()
                return self._stand_up(now_s, None)
        return self._go(Phase.LIFT, now_s)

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
        return self._go(Phase.STAND, now_s)

    def _finish_failed(self, reason: str) -> SkillStatus:
        self._report(self.ctx.clock())
        return self.fail(reason)
