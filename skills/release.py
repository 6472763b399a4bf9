"""The `release` skill: let go of the rim (or handle), free the hand from it, and bring the arm to
a safe posture without touching the valve, what stands beside it, or the body on the way.

The fingers open first (the hand must not drag the wheel). Then `motion.release_plan` chooses the
moves: a back-off that frees the open hand (along the palm's normal, else the wheel's, else out
and along the rim's tangent, else out and off the rim), then home by a via point pulled back out of
the face, or by a path `motion.arm_path` plans (searched a few edges a tick, so that no tick waits
for the whole search), from the backed-off posture or, when no back-off serves, from the rim
itself. Every move is judged before it is sent, against the perceived valve and what else the
head camera saw (perception's obstacle map, the valve left out), and by the supervisor's own
self-collision, balance and torque checks on every posture and every line between two: the
supervisor is not asked for a move it would refuse. Lines of IK postures go as one trajectory;
the way home as straight joint-space lines, each a rest-to-rest quintic within the joints' limits,
which the arm follows where a far target's profiles would curve. Then the arm, the waist and the
head are at the home posture and the groups are given back to the supervisor. It moves only
through supervisor requests and reads no simulator state.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from lowlevel.joints import HOME_POSTURE
from motion.arm_path import PathSearch, timed
from motion.body_checks import BodyChecks, stand_of
from motion.release_plan import LINE_STEP_M, WAY_HOME_CLEARANCE_M, Move, ReleasePlanner, ReleaseScene
from skills.blackboard import BlackboardContract
from skills.hand import FINGERS_OPEN, PELVIS_FRAME, Manipulator, finger_positions, measured_joints
from skills.params import param
from skills.phases import PhaseMachine
from skills.skill import Skill, SkillStatus
from skills.surroundings import surroundings
from supervisor.otg import JointLimits, limits_from_mjcf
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
    open_time: float = param(
        3.0, "longest wait for the fingers to open (the drive opens them in about 2 s)", unit="s", min=0.2, max=5.0
    )
    speed_scale: float = param(
        0.3, "fraction of the joints' speed, acceleration and jerk limits for the way home", min=0.05, max=1.0
    )
    phase_timeout: float = param(
        6.0, "longest the back-off may take, and the way home beyond its planned time", unit="s", min=1.0, max=30.0
    )


#: The back-off and the way to a via point go at these hand speeds (m/s).
BACKOFF_SPEED_M_S = 0.06
VIA_SPEED_M_S = 0.08
LINE_SETTLE_S = 0.4
#: The planner judges about this many edges a tick (about 7 ms of CPU each with the supervisor's
#: checks: some 40 ms of a 20 Hz tick), the arm held still meanwhile: a thousand edges take 8 s so.
PLAN_EDGES_PER_TICK = 6


class Phase(enum.StrEnum):
    """The release's phases, in order; the way home is a via point or a planned path."""

    OPEN = "open"  # the fingers open on the rim
    BACKOFF = "backoff"  # the open hand off the rim
    PLAN = "plan"  # a path home searched over the ticks, the arm held
    VIA = "via"  # to the via point pulled back towards the body
    SAFE = "safe"  # the arm to the home posture


TRANSITIONS: dict[Phase, tuple[Phase, ...]] = {
    Phase.OPEN: (Phase.BACKOFF,),
    Phase.BACKOFF: (Phase.PLAN, Phase.VIA),
    Phase.PLAN: (Phase.SAFE,),
    Phase.VIA: (Phase.SAFE,),
    Phase.SAFE: (),
}


class Release(Skill):
    name = "release"
    doc = "Open the right hand, back it off along the palm's normal, and bring the arm to the home posture."
    Params = ReleaseParams
    blackboard = BlackboardContract(optional_reads=("grasp",))

    def __init__(self, ctx, params: Any = None):
        super().__init__(ctx, params)
        self.phases = PhaseMachine(TRANSITIONS, Phase.OPEN)
        self.m: Manipulator | None = None
        self._planner: ReleasePlanner | None = None
        self._limits: JointLimits | None = None
        self.start_site = np.zeros(3)  # the grasp site where the back-off began
        self.line_s = 0.0  # how long the line sent takes, settling included
        self.route_s = 0.0  # how long the way home takes
        self._route: list[dict[str, float]] = []  # the way home's postures after the back-off
        self._search_from: ReleaseScene | None = None
        self._path_search: PathSearch | None = None

    @property
    def phase(self) -> Phase:
        return self.phases.phase

    def on_start(self, goal: dict[str, Any]) -> None:
        unknown = sorted(set(goal) - {"grasp"})
        if unknown:
            raise ValueError(f"release: unknown goal keys {unknown}; it takes grasp (optional)")
        self.m = Manipulator(self.ctx)
        # The arm is this skill's from its start (every tick's poll renews the leases): the skill
        # that handed it over stopped renewing them, and a search over ticks outlasts a lease.
        self.m.held.update(SAFE_GROUPS)
        self._planner = None
        self._limits = None
        self.m.fingers(FINGERS_OPEN)
        self.phases.restart(Phase.OPEN, self.ctx.clock())

    def on_tick(self, now_s: float) -> SkillStatus:
        refused = self.m.poll()
        if refused:
            self.m.release_all()
            # while the way home is planned, the last move sent is the back-off
            move = Phase.BACKOFF if self.phase is Phase.PLAN else self.phase
            return self.fail(f"the supervisor refused the {move} motion: {refused[0]}")
        state = self.ctx.state()
        if state is None:
            return SkillStatus.RUNNING
        waited = self.phases.elapsed(now_s)
        if self.phase is Phase.OPEN:
            widest = float(np.max(finger_positions(state)))
            if widest >= CLEAR_RAD and waited > self.params.open_time:
                self.m.release_all()
                return self.fail(
                    f"the fingers did not open ({widest:.2f} rad after {waited:.1f} s): "
                    "the hand stays where it is rather than drag the valve"
                )
            if widest < OPEN_RAD or waited > self.params.open_time:
                self.figures["fingers_open_rad"] = round(widest, 3)
                self.figures["open_s"] = round(waited, 2)
                return self._back_off(now_s, state)
            return SkillStatus.RUNNING
        if self.phase is Phase.BACKOFF:
            if waited >= self.line_s or waited > self.params.phase_timeout:
                site = self.m.site_pose(state).translation
                self.figures["backoff_m"] = round(float(np.linalg.norm(site - self.start_site)), 3)
                return self._way_home(now_s, state)
            return SkillStatus.RUNNING
        if self.phase is Phase.PLAN:
            return self._plan_step(now_s)
        if self.phase is Phase.VIA:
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
            return self.succeed(
                f"hand open, backed off {self.figures.get('backoff_m', 0.0):.2f} m, home {self.figures['way_home']}"
            )
        return SkillStatus.RUNNING

    def _plan(self) -> ReleasePlanner:
        """The planner, with the supervisor's checks, built the first time a move is judged."""
        if self._planner is None:
            self._planner = ReleasePlanner(
                self.ctx.robot, self.m.ik.model, self._solve, self.m.hand, BodyChecks(self.ctx.robot)
            )
        return self._planner

    def _solve(self, seed: dict[str, float], target: pin.SE3, orientation: bool) -> dict[str, float] | None:
        """The IK's joints for a grasp-site target in the IK's robot frame, or None."""
        res = self.m.ik.solve(seed, target, pin.SE3.Identity(), max_iterations=100, orientation=orientation)
        return None if res is None else res.joints

    def _scene(self, now_s: float, state: np.ndarray) -> ReleaseScene:
        """Where the arm is and what is around it (the IK's robot frame), and how the robot stands."""
        around = surroundings(self.ctx, self.m, state, now_s)
        self.figures["obstacle_voxels"] = around.voxels
        here = measured_joints(state)
        site = self.m.ik.robot_from_odom(state) * self.m.site_pose(state)
        return ReleaseScene(here, site, around.valve, around.solids, stand_of(state, here, self._plan().body.balance))

    def _send_line(self, line: list[dict[str, float]], speed_m_s: float) -> None:
        """Send the line's postures as one trajectory; the phase ends LINE_SETTLE_S after its last."""
        dt = LINE_STEP_M / speed_m_s
        self.m.send_trajectory([dt * (k + 1) for k in range(len(line))], line)
        self.line_s = dt * len(line) + LINE_SETTLE_S

    def _back_off(self, now_s: float, state: np.ndarray) -> SkillStatus:
        """The open hand freed from the rim by the first back-off `motion.release_plan` finds; none
        needed when perception places the arm clear of the valve already; with none, the way home
        is planned from the rim itself."""
        self.start_site = self.m.site_pose(state).translation.copy()
        scene = self._scene(now_s, state)
        move = self._plan().back_off(scene, self.params.backoff)
        self.line_s = 0.0
        self.phases.advance(Phase.BACKOFF, now_s, "the fingers open")
        if move is not None:
            self.figures["backoff_way"] = move.name
            self._send_line(move.postures, BACKOFF_SPEED_M_S)
            return SkillStatus.RUNNING
        here = scene.posture
        if scene.valve is not None and self._plan().clearance(scene.solids, [here, here]) >= WAY_HOME_CLEARANCE_M:
            self.figures["backoff_way"] = "none needed"  # turn_valve already backed the open hand off
            return SkillStatus.RUNNING
        self.figures["backoff_way"] = "none: a path planned from the rim"
        return self._search(now_s, scene)

    def _way_home(self, now_s: float, state: np.ndarray) -> SkillStatus:
        """Home by the first way whose moves keep the arm clear of the valve and of what the camera
        saw around it, and that the supervisor's checks accept: by a via point pulled back towards
        the body (the space the robot walked through); else by a path `motion.arm_path` plans over
        the next ticks (the straight way if that is clear, which a hand already
        `motion.release_plan.DIRECT_FROM_M` off the valve takes first thing); with none, fail with the arm held where it is."""
        scene = self._scene(now_s, state)
        home = self._home(scene.posture)
        plan = self._plan()
        self.figures["direct_clearance_m"] = round(plan.clearance(scene.solids, [dict(scene.posture), home]), 3)
        v = scene.valve
        away = None if v is None else v.axis if v.kind == "wheel" else -self._towards_valve(state, scene)
        way = plan.search_home(scene, home) if away is None else plan.way_home(scene, home, away)
        if isinstance(way, Move):
            self._route = [way.postures[-1]]
            self._taken(way)
            self._send_line(way.postures[:-1], VIA_SPEED_M_S)
            self.phases.advance(Phase.VIA, now_s, f"home by {way.name}")
            return SkillStatus.RUNNING
        return self._search(now_s, scene, way)

    def _search(self, now_s: float, scene: ReleaseScene, search: PathSearch | None = None) -> SkillStatus:
        """Plan the way home from where the arm is, over the next ticks."""
        self._search_from = scene
        self._path_search = search if search is not None else self._plan().search_home(scene, self._home(scene.posture))
        self.phases.advance(Phase.PLAN, now_s, "no straight way home: a path searched")
        return self._plan_step(now_s)

    def _plan_step(self, now_s: float) -> SkillStatus:
        """A few more edges of the way home's search; its path taken once found (the arm held
        where the search started meanwhile), else the failure."""
        planned = self._path_search.step(PLAN_EDGES_PER_TICK)
        if planned is None:
            return SkillStatus.RUNNING
        self.figures["path_edges_judged"] = planned.edges_checked
        self.figures["plan_s"] = round(self.phases.elapsed(now_s), 2)
        if planned.why:
            self.figures["path_why"] = planned.why
        if planned.postures is None:
            self.m.release_all()
            direct = self.figures.get("direct_clearance_m")
            straight = "" if direct is None else f"straight home it comes within {direct:.3f} m; "
            return self.fail(
                f"no way home keeps the arm {WAY_HOME_CLEARANCE_M:g} m clear of the valve and of what "
                f"the camera saw beside it and passes the supervisor's checks ({straight}"
                f"back-off: {self.figures['backoff_way']}; planner: {planned.why}): the hand is open, "
                "the arm holds where it is"
            )
        n = len(planned.postures)
        name = "direct" if n == 1 else f"a planned path ({n} joint-space lines)"
        start = dict(self._search_from.posture)
        self._taken(
            Move(name, planned.postures, self._plan().clearance(self._search_from.solids, [start, *planned.postures]))
        )
        self._route = planned.postures
        self._go_home(now_s)
        return SkillStatus.RUNNING

    def _taken(self, move: Move) -> None:
        self.figures.update(way_home=move.name, way_home_clearance_m=round(move.clearance_m, 3))

    @staticmethod
    def _home(posture: dict[str, float]) -> dict[str, float]:
        """The posture with the safe groups' joints at home, the rest (legs, the other arm, the
        fingers) as they are."""
        safe = {j for g in SAFE_GROUPS for j in GROUPS[g]}
        return {j: (HOME_POSTURE.get(j, 0.0) if j in safe else v) for j, v in posture.items()}

    def _towards_valve(self, state: np.ndarray, scene: ReleaseScene) -> np.ndarray:
        """A lever has no face normal: the horizontal way from the pelvis to the hand (robot frame)."""
        pelvis = self.m.ik.robot_from_odom(state).act(self.ctx.odometry.frame_pose(state, PELVIS_FRAME).translation)
        d = scene.site.translation - pelvis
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
        self.phases.advance(Phase.SAFE, now_s, "the way home sent")

    def on_halt(self) -> None:
        if self.m is not None:
            self.m.release_all()
