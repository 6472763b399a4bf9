"""The `release` skill: let go of the rim (or handle), back the hand off out of the face, and bring
the arm to a safe posture without touching the valve or what stands beside it on the way.

The fingers open first (the hand must not drag the wheel), then the grasp site backs off along the
palm's normal, which faces into the valve while it is held, so the fingers clear it. One far
posture sent to the supervisor as a target is a curve of its profiles in joint space, and such a
move can swing the open hand across the face. So every move here is sent as the path it was
judged by: the back-off, and a move to a via point pulled back out of the face towards the chest
(and down if need be), as straight lines of IK postures 2 cm apart; the way home as straight
joint-space lines, directly or by a path `motion.arm_path` plans (searched a few edges a tick, so
that no tick waits for the whole search), each a rest-to-rest quintic within the joints' limits,
which the arm follows where a far target's profiles would curve. Each move is judged by
`motion.clearance` against the perceived valve and against what else the head camera saw
(perception's obstacle map, the valve left out), and the ways home also by the self-collision
guard, before it is sent. Then the arm, the waist and the head are at the home posture and the
groups are given back to the supervisor. It moves only through supervisor requests and reads no
simulator state.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from lowlevel.joints import HOME_POSTURE
from motion.arm_path import ArmPathPlanner, PathRequest, timed
from motion.clearance import Solid, Solids, ValveShape, sweep
from skills.hand import FINGERS_OPEN, PELVIS_FRAME, Manipulator, finger_positions, measured_joints
from motion.ik import IKResult
from skills.params import param
from skills.skill import Skill, SkillStatus
from supervisor.otg import JointLimits, limits_from_mjcf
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
    speed_scale: float = param(0.3, "fraction of the joints' speed, acceleration and jerk limits for the way home",
                               min=0.05, max=1.0)
    phase_timeout: float = param(6.0, "longest the back-off may take, and the way home beyond its planned time", unit="s",
                                 min=1.0, max=30.0)


#: The way home must keep every point judged of the arm this far from the valve's solid and from
#: the obstacle map's voxels (m): the estimate's centre error (sigma about 1 cm) and the arm's lag
#: behind its reference under load (1-2 cm at the hand).
WAY_HOME_CLEARANCE_M = 0.03
#: A hand this far (m) off the valve goes home directly, or by a planned path if that is not clear.
DIRECT_FROM_M = 0.25
#: A back-off or a move to a via point may bring the hand no nearer the valve than it starts, less
#: this (m): the IK's answers for a straight pull-back move it a few mm sideways.
VIA_SLACK_M = 0.005
#: The back-off and the way to a via point go as straight lines of IK postures this far apart (m)...
LINE_STEP_M = 0.02
#: ...at these hand speeds (m/s); the back-off must reach this share of `backoff` to count.
BACKOFF_SPEED_M_S = 0.06
VIA_SPEED_M_S = 0.08
MIN_BACKOFF_SHARE = 0.25
LINE_SETTLE_S = 0.4
#: Via points tried in order as (out of the face along its normal, down) from the backed-off grasp
#: site (m), the hand free to turn: nearest the chest first, level, then up or down (from a low
#: wheel the way back at its height runs into the thighs).
VIA_POINTS = tuple((out, down) for out in (0.3, 0.2, 0.1) for down in (0.0, -0.1, 0.1, -0.2, 0.2, 0.3))
#: Obstacle-map voxels this near the valve's solid are the valve itself and the estimate's error
#: (m). Those about a wheel's axis within MOUNT_BEYOND_RIM_M of its rim, from behind it to
#: WORKED_IN_FRONT_M in front, are its wall, panel or stand, and the space the hand has just turned
#: it in, known free: the fingers wrap behind the rim, 2-3 cm from a wall (worlds 3 and 8, both on
#: walls, failed every back-off with the voxels there judged as obstacles). The valve is judged by
#: its estimate; what stands further out (world 2's box, 0.49 m from the axis) stays an obstacle.
VALVE_VOXELS_M = 0.06
MOUNT_BEYOND_RIM_M = 0.15
WORKED_IN_FRONT_M = 0.25
#: Voxels farther than this from the pelvis are out of the arm's reach (m).
REACH_M = 1.2
#: The planner judges about this many edges a tick (5-6 ms each: some 45 ms of a 20 Hz tick), the
#: arm held still at the end of its back-off meanwhile: a thousand edges take about 6 s so.
PLAN_EDGES_PER_TICK = 8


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
        # The arm is this skill's from its start (every tick's poll renews the leases): the skill
        # that handed it over stopped renewing them, and a search over ticks outlasts a lease
        # (world 3: waist, arm and head went quiet 1 s into the search and were held by the supervisor).
        self.m.held.update(SAFE_GROUPS)
        self._guard: SelfCollisionGuard | None = None
        self._limits: JointLimits | None = None
        self.m.fingers(FINGERS_OPEN)
        self.phase, self.phase_s = "open", self.ctx.clock()

    def on_tick(self, now_s: float) -> SkillStatus:
        refused = self.m.poll()
        if refused:
            self.m.release_all()
            # while the way home is planned, the last move sent is the back-off
            move = "backoff" if self.phase == "plan" else self.phase
            return self.fail(f"the supervisor refused the {move} motion: {refused[0]}")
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
                return self._back_off(now_s, state)
            return SkillStatus.RUNNING
        if self.phase == "backoff":
            if waited >= self.line_s or waited > self.params.phase_timeout:
                site = self.m.site_pose(state).translation
                self.figures["backoff_m"] = round(float(np.linalg.norm(site - self.start_site)), 3)
                return self._way_home(now_s, state)
            return SkillStatus.RUNNING
        if self.phase == "plan":
            return self._plan_step(now_s, state)
        if self.phase == "via":
            if waited >= self.line_s or waited > self.params.phase_timeout:
                self._go_home(now_s)
            return SkillStatus.RUNNING
        joints = measured_joints(state)
        worst = max(abs(joints[j] - HOME_POSTURE.get(j, 0.0)) for g in SAFE_GROUPS for j in GROUPS[g])
        if worst < math.radians(3.0) or waited > self.route_s + self.params.phase_timeout:
            self.figures["release_s"] = round(self.elapsed(now_s), 2)
            self.figures["safe_posture_error_deg"] = round(math.degrees(worst), 2)
            self.m.release_all()
            if worst >= math.radians(3.0):
                return self.fail(f"the arm did not reach the safe posture ({math.degrees(worst):.1f} deg off)")
            return self.succeed(f"hand open, backed off {self.figures['backoff_m']:.2f} m, arm at home")
        return SkillStatus.RUNNING

    def _line(self, state: np.ndarray, here: dict[str, float], start: pin.SE3, end: np.ndarray,
              orientation: bool) -> list[IKResult]:
        """IK postures every LINE_STEP_M along the straight line from the site's pose `start` to the
        point `end` (the rotation kept, or free), each seeded by the last: as far as the arm reaches.

        Sent as one trajectory, the hand follows the line: one far posture would leave the path to
        the supervisor's profiles, which can swing the open hand across the face on the way."""
        T = self.m.ik.robot_from_odom(state)
        steps = max(1, math.ceil(float(np.linalg.norm(end - start.translation)) / LINE_STEP_M))
        seed, out = here, []
        for k in range(1, steps + 1):
            target = pin.SE3(start.rotation, start.translation + (end - start.translation) * k / steps)
            res = self.m.ik.solve(seed, target, T, max_iterations=100, orientation=orientation)
            if res is None:
                break
            seed = {**seed, **res.joints}
            out.append(res)
        return out

    def _path_clearance(self, solid: Solid, postures: list[dict[str, float]]) -> float:
        """The nearest the arm comes to `solid` on the joint-space moves through `postures` (m)."""
        return min(self._arm_clearance(solid, a, b) for a, b in zip(postures, postures[1:]))

    def _send_line(self, line: list[dict[str, float]], speed_m_s: float) -> None:
        """Send the line's postures as one trajectory; the phase ends LINE_SETTLE_S after its last."""
        dt = LINE_STEP_M / speed_m_s
        self.m.send_trajectory([dt * (k + 1) for k in range(len(line))], line)
        self.line_s = dt * len(line) + LINE_SETTLE_S

    def _back_off(self, now_s: float, state: np.ndarray) -> SkillStatus:
        """The open hand straight back along the palm's normal, as far as the arm reaches (at least
        MIN_BACKOFF_SHARE of the way) without bringing it nearer the valve; skipped when
        perception places the hand clear of the valve already."""
        site = self.m.site_pose(state)
        self.start_site = site.translation.copy()
        here = measured_joints(state)
        _, shape_robot, solids = self._surroundings(now_s, state)
        start_clear = self._arm_clearance(solids, here, here)
        # the palm's y is the way it faces (into the valve while holding it): back off against it
        end = site.translation - self.params.backoff * site.rotation[:, 1]
        line = self._line(state, here, site, end, orientation=True)
        along = [here, *(r.joints for r in line)]
        if len(line) * LINE_STEP_M < MIN_BACKOFF_SHARE * self.params.backoff \
                or self._path_clearance(solids, along) < min(start_clear, WAY_HOME_CLEARANCE_M) - VIA_SLACK_M:
            line = []
        # only a hand perception places clear of the valve may skip the back-off
        if not line and not (shape_robot is not None and start_clear >= WAY_HOME_CLEARANCE_M):
            self.m.release_all()
            return self.fail("no back-off the arm reaches keeps the open hand off the valve: the hand is open, "
                             "the arm holds where it is")
        if line:
            self._send_line([r.joints for r in line], BACKOFF_SPEED_M_S)
        else:  # turn_valve already backed the open hand off: straight to the safe posture
            self.line_s = 0.0
        self.phase, self.phase_s = "backoff", now_s
        return SkillStatus.RUNNING

    def _way_home(self, now_s: float, state: np.ndarray) -> SkillStatus:
        """Home by the first way whose moves keep the arm clear of the valve and of what the camera
        saw around it, and clear of the body: by a via point pulled back towards the body (the space
        the robot walked through); else by a path `motion.arm_path` plans over the next ticks (the
        straight way if that is clear, which a hand already DIRECT_FROM_M off the valve takes first
        thing); with none, fail with the arm held where it is."""
        here = measured_joints(state)
        home = {j: HOME_POSTURE.get(j, 0.0) for j in here}
        shape, _, solids = self._surroundings(now_s, state)
        site = self.m.site_pose(state)
        self._direct = self._arm_clearance(solids, here, home)
        self.figures["direct_clearance_m"] = round(self._direct, 3)
        off = math.inf if shape is None else float(shape.distance(site.translation)[0])
        self._ways_judged = 0
        if off < DIRECT_FROM_M:
            away = shape.axis if shape.kind == "wheel" else -self._towards_valve(state, site)
            for out, down in VIA_POINTS:
                target = site.translation + out * away - np.array([0.0, 0.0, down])
                line = self._line(state, here, site, target, orientation=False)
                if len(line) * LINE_STEP_M >= 0.9 * float(np.linalg.norm(target - site.translation)) and \
                        self._take(f"via {out:.1f} m out, {down:.1f} m down", solids, here,
                                   [r.joints for r in line], [home], now_s):
                    return SkillStatus.RUNNING
        self._solids = solids
        self._search = ArmPathPlanner(self.ctx.robot, self.m.ik.model, self.m.hand, self._self_collision()).search(
            PathRequest(here, home, self.m.ik.model.joint_names, solids, WAY_HOME_CLEARANCE_M))
        self.phase, self.phase_s = "plan", now_s
        return self._plan_step(now_s, state)

    def _plan_step(self, now_s: float, state: np.ndarray) -> SkillStatus:
        """A few more edges of the way home's search; its path taken once found (judged from where
        the arm is now, the search having taken ticks), else the failure."""
        planned = self._search.step(PLAN_EDGES_PER_TICK)
        if planned is None:
            return SkillStatus.RUNNING
        self.figures["path_edges_judged"] = planned.edges_checked
        self.figures["plan_s"] = round(now_s - self.phase_s, 2)
        if planned.why:
            self.figures["path_why"] = planned.why
        if planned.postures is not None:
            n = len(planned.postures)
            name = "direct" if n == 1 else f"a planned path ({n} joint-space lines)"
            if self._take(name, self._solids, measured_joints(state), [], planned.postures, now_s):
                return SkillStatus.RUNNING
        self.m.release_all()
        return self.fail(f"no way home keeps the arm {WAY_HOME_CLEARANCE_M:g} m clear of the valve and of what "
                         f"the camera saw beside it (straight home it comes within {self._direct:.3f} m; "
                         f"{self._ways_judged} ways reached and judged, none clear; planner: "
                         f"{self.figures.get('path_why') or 'no path'}): the hand is open, the arm holds where it is")

    def _take(self, name: str, solids: Solid, here: dict[str, float], line: list[dict[str, float]],
              route: list[dict[str, float]], now_s: float) -> bool:
        """Send this way home (an IK line to a via point first, then joint-space postures) if all of
        its moves keep WAY_HOME_CLEARANCE_M and none collides with the body."""
        self._ways_judged += 1
        postures = [here, *line, *route]
        worst = self._path_clearance(solids, postures)
        if worst < WAY_HOME_CLEARANCE_M or self._collides(*postures):
            return False
        self.figures.update(way_home=name, way_home_clearance_m=round(worst, 3))
        self._route = route
        if line:
            self._send_line(line, VIA_SPEED_M_S)
            self.phase, self.phase_s = "via", now_s
        else:
            self._go_home(now_s)
        return True

    def _surroundings(self, now_s: float, state: np.ndarray) -> tuple[ValveShape | None, ValveShape | None, Solid]:
        """The valve's solid as perception saw it (odometry frame; None without an estimate), the
        same in the IK's robot frame, and there the valve with what else the head camera saw within
        reach: what the arm must keep clear of. One estimate and one pelvis FK per planning step."""
        shape = self._valve_shape(now_s)
        T = self.m.ik.robot_from_odom(state)
        pelvis = self.ctx.odometry.frame_pose(state, PELVIS_FRAME).translation
        exclude = None if shape is None else (
            lambda pts: (shape.distance(pts) < VALVE_VOXELS_M) | shape.around(pts, MOUNT_BEYOND_RIM_M, WORKED_IN_FRONT_M))
        seen = self.ctx.perception.obstacles.snapshot(pelvis, REACH_M, exclude)
        self.figures["obstacle_voxels"] = len(seen)
        cloud = seen.moved(T)
        shape_robot = None if shape is None else shape.moved(T)
        return shape, shape_robot, Solids((cloud,) if shape_robot is None else (shape_robot, cloud))

    def _valve_shape(self, now_s: float) -> ValveShape | None:
        """The valve's solid as perception last saw it (odometry frame), None without an estimate.

        The tracker's estimate, however old: the valve does not move, and an arm close to it hides it."""
        est = self.ctx.perception.tracker.estimate(now_s)
        if est is None or (est.kind == "lever" and est.direction is None):
            return None
        return ValveShape.of_estimate(est)

    def _self_collision(self) -> SelfCollisionGuard:
        """The supervisor's self-collision guard, built the first time a move is judged."""
        if self._guard is None:
            self._guard = SelfCollisionGuard(self.ctx.robot)
        return self._guard

    def _arm_clearance(self, solid: Solid, start: dict[str, float], end: dict[str, float]) -> float:
        """The nearest the arm (`motion.clearance.ARM_FRAMES` and the forearm) comes to `solid` (robot
        frame) on the joint-space move start -> end (m)."""
        return sweep(self.ctx.robot, self.m.ik.model, start, end, solid, self.m.hand).clearance_m

    def _collides(self, *postures: dict[str, float]) -> bool:
        """Would the arm hit the body on the joint-space moves through `postures` (the supervisor
        would refuse them)?"""
        model = self.m.ik.model
        qs = [model.full_configuration(model.configuration(p)) for p in postures]
        return any(self._self_collision().check_motion(a, b) is not None for a, b in zip(qs, qs[1:]))

    def _towards_valve(self, state: np.ndarray, site: pin.SE3) -> np.ndarray:
        """A lever has no face normal: the horizontal way from the pelvis to the hand."""
        pelvis = self.ctx.odometry.frame_pose(state, PELVIS_FRAME).translation
        d = site.translation - pelvis
        d[2] = 0.0
        return d / max(float(np.linalg.norm(d)), 1e-9)

    def _go_home(self, now_s: float) -> None:
        """The chosen route's joint-space lines as one trajectory (`motion.arm_path.timed`)."""
        if self._limits is None:
            self._limits = limits_from_mjcf(self.ctx.robot.mjcf_path, [j for g in SAFE_GROUPS for j in GROUPS[g]])
        state = self.ctx.state()
        start = measured_joints(state) if state is not None else dict(self._route[0])
        times, postures = timed(start, self._route, self._limits, self.params.speed_scale)
        self.m.send_trajectory(times, postures)
        self.route_s = times[-1]
        self.phase, self.phase_s = "safe", now_s

    def on_halt(self) -> None:
        if hasattr(self, "m"):
            self.m.release_all()
