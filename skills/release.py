"""The `release` skill: let go of the rim (or handle), back the hand off out of the face, and bring
the arm to a safe posture.

The fingers open first (the hand must not drag the wheel), then the grasp site backs off along the
palm's normal, which faces into the valve while it is held, so the fingers clear it; then the arm,
the waist and the head go to the home posture and the groups are given back to the supervisor.
It moves only through supervisor requests and reads no simulator state.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from lowlevel.joints import HOME_POSTURE
from skills.hand import FINGERS_OPEN, Manipulator, finger_positions, measured_joints
from skills.params import param
from skills.skill import Skill, SkillStatus
from supervisor.requests import GROUPS

SAFE_GROUPS = ("waist", "right_arm", "head")
#: Fingers open: the hand backs off as soon as every finger is below this...
OPEN_RAD = 0.2
#: ...or, when one rubs on the rim and opens slowly, once they are all below this after open_time:
#: nearly straight, they clear a 28 mm tube, and they go on opening while the hand backs off.
CLEAR_RAD = 0.45


@dataclass(frozen=True)
class ReleaseParams:
    backoff: float = param(0.12, "how far the hand backs off out of the face", unit="m", min=0.02, max=0.3)
    open_time: float = param(3.0, "longest wait for the fingers to open (the drive opens them in about 2 s)",
                             unit="s", min=0.2, max=5.0)
    phase_timeout: float = param(6.0, "longest the back-off or the move to the safe posture may take", unit="s",
                                 min=1.0, max=30.0)


#: A hand this far from the rim can go to the safe posture without touching the wheel.
CLEAR_OF_RIM_M = 0.05


class Release(Skill):
    name = "release"
    doc = "Open the right hand, back it off along the palm's normal, and bring the arm to the home posture."
    Params = ReleaseParams
    reads = ("grasp",)

    def on_start(self, goal: dict[str, Any]) -> None:
        unknown = sorted(set(goal) - {"grasp"})
        if unknown:
            raise ValueError(f"release: unknown goal keys {unknown}; it takes grasp (optional)")
        self.m = Manipulator(self.ctx)
        self.m.fingers(FINGERS_OPEN)
        self.phase, self.phase_s = "open", self.ctx.clock()

    def _clear_of_rim(self, now_s: float, hand: np.ndarray) -> bool:
        """The hand is at least CLEAR_OF_RIM_M from the rim as perception last saw it (False when unknown).

        The tracker's estimate, however old: the valve does not move, and an arm close to it hides it.
        """
        est = self.ctx.perception.tracker.estimate(now_s)
        if est is None or est.kind != "wheel":
            return False
        off = np.asarray(hand, float) - np.asarray(est.centre, float)
        n = np.asarray(est.normal, float) / np.linalg.norm(est.normal)
        along = float(off @ n)
        radial = float(np.linalg.norm(off - along * n))
        return math.hypot(along, radial - est.size_m) >= CLEAR_OF_RIM_M

    def on_tick(self, now_s: float) -> SkillStatus:
        refused = self.m.poll()
        if refused:
            self.m.release_all()
            return self.fail(f"the supervisor refused the {self.phase} motion: {refused[0]}")
        state = self.ctx.state()
        if state is None:
            return SkillStatus.RUNNING
        waited = now_s - self.phase_s
        if self.phase == "open":
            widest = float(np.max(finger_positions(state)))
            if widest >= CLEAR_RAD and waited > self.params.open_time:
                self.m.release_all()
                return self.fail(f"the fingers did not open ({widest:.2f} rad after {waited:.1f} s): "
                                 "the hand stays where it is rather than drag the valve")
            if widest < OPEN_RAD or waited > self.params.open_time:
                self.figures["fingers_open_rad"] = round(widest, 3)
                self.figures["open_s"] = round(waited, 2)
                site = self.m.site_pose(state)
                self.start_site = site.translation.copy()
                # the palm's y is the way it faces (into the valve while holding it): back off against it
                res = None
                for share in (1.0, 0.5, 0.25):  # as far back as the arm reaches from where it is
                    self.backoff_target = pin.SE3(site.rotation,
                                                  site.translation - share * self.params.backoff * site.rotation[:, 1])
                    res = self.m.ik.solve(self.m.start_seed(state), self.backoff_target,
                                          self.m.ik.robot_from_odom(state), max_iterations=300)
                    if res is not None:
                        break
                if res is None and not self._clear_of_rim(now_s, site.translation):
                    self.m.release_all()
                    return self.fail("backing off the hand is out of the arm's reach: the hand is open, "
                                     "the arm holds where it is")
                if res is None:  # turn_valve already backed the open hand off: straight to the safe posture
                    self.backoff_target = site
                else:
                    self.m.send_posture(res, speed_scale=0.5)
                self.phase, self.phase_s = "backoff", now_s
            return SkillStatus.RUNNING
        if self.phase == "backoff":
            site = self.m.site_pose(state).translation
            if np.linalg.norm(site - self.backoff_target.translation) < 0.02 or waited > self.params.phase_timeout:
                self.figures["backoff_m"] = round(float(np.linalg.norm(site - self.start_site)), 3)
                for g in SAFE_GROUPS:
                    self.m.send_joints(g, {j: HOME_POSTURE.get(j, 0.0) for j in GROUPS[g]}, speed_scale=0.5)
                self.phase, self.phase_s = "safe", now_s
            return SkillStatus.RUNNING
        joints = measured_joints(state)
        worst = max(abs(joints[j] - HOME_POSTURE.get(j, 0.0)) for g in SAFE_GROUPS for j in GROUPS[g])
        if worst < math.radians(3.0) or waited > self.params.phase_timeout:
            self.figures["release_s"] = round(self.elapsed(now_s), 2)
            self.figures["safe_posture_error_deg"] = round(math.degrees(worst), 2)
            self.m.release_all()
            if worst >= math.radians(3.0):
                return self.fail(f"the arm did not reach the safe posture ({math.degrees(worst):.1f} deg off)")
            return self.succeed(f"hand open, backed off {self.figures['backoff_m']:.2f} m, arm at home")
        return SkillStatus.RUNNING

    def on_halt(self) -> None:
        if hasattr(self, "m"):
            self.m.release_all()
