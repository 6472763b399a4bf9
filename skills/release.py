"""The `release` skill: let go of the rim (or handle), back the hand off out of the face, and bring
the arm to a safe posture without touching the valve on the way.

The fingers open first (the hand must not drag the wheel), then the grasp site backs off along the
palm's normal, which faces into the valve while it is held, so the fingers clear it. The arm's
straight joint-space move home can still swing the open hand back through the wheel (a bent elbow
straightening carries the hand forward and down across the rim); when `skills.clearance` finds it
would, the hand first goes to a via point pulled back out of the face and down: of VIA_POINTS, the
one whose two moves keep the hand furthest from the valve. Then the arm, the waist and the head go to the home
posture and the groups are given back to the supervisor. It moves only through supervisor requests
and reads no simulator state.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from lowlevel.joints import HOME_POSTURE
from skills.clearance import ValveShape, sweep
from skills.hand import FINGERS_OPEN, Manipulator, finger_positions, measured_joints
from skills.params import param
from skills.skill import Skill, SkillStatus
from supervisor.requests import GROUPS
from supervisor.self_collision import SelfCollisionGuard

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
    speed_scale: float = param(0.3, "fraction of the joint speed limits for the back-off and the way home: at "
                               "0.5 the waist swinging back from a long turn rocked the robot onto one sole "
                               "(world 2) and the supervisor stopped it", min=0.05, max=1.0)
    phase_timeout: float = param(6.0, "longest the back-off or the move to the safe posture may take", unit="s",
                                 min=1.0, max=30.0)


#: A hand this far from the rim can go to the safe posture without touching the wheel.
CLEAR_OF_RIM_M = 0.05
#: The way home must keep every point of the hand this far from the valve's solid (m): the
#: estimate's centre error (sigma about 1 cm) and the arm's lag behind its profile under load
#: (1-2 cm at the hand).
WAY_HOME_CLEARANCE_M = 0.03
#: Via points tried as (out of the face along its normal, down) from the backed-off grasp site
#: (m), the hand free to turn; the one whose moves keep the hand furthest from the valve is taken.
VIA_POINTS = tuple((out, down) for out in (0.1, 0.2, 0.3) for down in (0.0, 0.1, 0.2, 0.3))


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
        self._guard: SelfCollisionGuard | None = None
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
                    self.m.send_posture(res, speed_scale=self.params.speed_scale)
                self.phase, self.phase_s = "backoff", now_s
            return SkillStatus.RUNNING
        if self.phase == "backoff":
            site = self.m.site_pose(state).translation
            if np.linalg.norm(site - self.backoff_target.translation) < 0.02 or waited > self.params.phase_timeout:
                self.figures["backoff_m"] = round(float(np.linalg.norm(site - self.start_site)), 3)
                return self._way_home(now_s, state)
            return SkillStatus.RUNNING
        if self.phase == "via":
            site = self.m.site_pose(state).translation
            if np.linalg.norm(site - self.via_target) < 0.02 or waited > self.params.phase_timeout:
                self._go_home(now_s)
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

    def _way_home(self, now_s: float, state: np.ndarray) -> SkillStatus:
        """Home directly if the hand keeps clear of the valve on the way, else by the via point that
        keeps it furthest; fail with the arm held where it is if none keeps it clear."""
        est = self.ctx.perception.tracker.estimate(now_s)
        if est is None or (est.kind == "lever" and est.direction is None):
            self.figures["way_home"] = "direct (no valve estimate to judge it by)"
            self._go_home(now_s)
            return SkillStatus.RUNNING
        T = self.m.ik.robot_from_odom(state)
        shape = ValveShape.of_estimate(est)
        here = measured_joints(state)
        home = {j: HOME_POSTURE.get(j, 0.0) for j in here}

        def clearance(start: dict[str, float], end: dict[str, float]) -> float:
            return sweep(self.ctx.robot, self.m.ik.model, start, end, shape.moved(T), self.m.hand).clearance_m

        direct = clearance(here, home)
        self.figures["direct_clearance_m"] = round(direct, 3)
        if direct >= WAY_HOME_CLEARANCE_M:
            self.figures["way_home"] = "direct"
            self._go_home(now_s)
            return SkillStatus.RUNNING
        site = self.m.site_pose(state)
        away = shape.axis if shape.kind == "wheel" else -self._towards_valve(state, site)
        best = None
        for out, down in VIA_POINTS:
            target = site.translation + out * away - np.array([0.0, 0.0, down])
            res = self.m.ik.solve(here, pin.SE3(site.rotation, target), T, max_iterations=300, orientation=False)
            if res is None:
                continue
            worst = min(clearance(here, res.joints), clearance(res.joints, home))
            if worst >= WAY_HOME_CLEARANCE_M and (best is None or worst > best[0]) \
                    and not self._collides(here, res.joints, home):
                best = (worst, out, down, target, res)
        if best is not None:
            worst, out, down, self.via_target, res = best
            self.figures.update(way_home=f"via {out:.1f} m out, {down:.1f} m down", way_home_clearance_m=round(worst, 3))
            self.m.send_posture(res, speed_scale=self.params.speed_scale)
            self.phase, self.phase_s = "via", now_s
            return SkillStatus.RUNNING
        self.m.release_all()
        return self.fail(f"no way home keeps the hand {WAY_HOME_CLEARANCE_M:g} m clear of the valve (straight "
                         f"home it comes within {direct:.3f} m; none of {len(VIA_POINTS)} via points is clear "
                         "and reachable): the hand is open, the arm holds where it is")

    def _collides(self, *postures: dict[str, float]) -> bool:
        """Would the arm hit the body on the joint-space moves through `postures` (the supervisor
        would refuse them)?"""
        if self._guard is None:
            self._guard = SelfCollisionGuard(self.ctx.robot)
        model = self.m.ik.model
        qs = [model.full_configuration(model.configuration(p)) for p in postures]
        return any(self._guard.check_motion(a, b) is not None for a, b in zip(qs, qs[1:]))

    def _towards_valve(self, state: np.ndarray, site: pin.SE3) -> np.ndarray:
        """A lever has no face normal: the horizontal way from the pelvis to the hand."""
        pelvis = self.ctx.odometry.frame_pose(state, "Body_Hip").translation
        d = site.translation - pelvis
        d[2] = 0.0
        return d / max(float(np.linalg.norm(d)), 1e-9)

    def _go_home(self, now_s: float) -> None:
        for g in SAFE_GROUPS:
            self.m.send_joints(g, {j: HOME_POSTURE.get(j, 0.0) for j in GROUPS[g]}, speed_scale=self.params.speed_scale)
        self.phase, self.phase_s = "safe", now_s

    def on_halt(self) -> None:
        if hasattr(self, "m"):
            self.m.release_all()
