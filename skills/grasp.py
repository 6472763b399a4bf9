"""The `grasp` skill: the right hand onto the handwheel's rim by position-based visual servoing, held
by the fingers' friction, and checked.

Sequence, per attempt: the hand to a pre-grasp pose standing off the rim at the grasp point (an IK
posture, reached by a way judged against the perceived valve and obstacles and by the supervisor's
checks: `skills.arm_route`); then PBVS to the grasp pose: s is the grasp site's pose, measured from
the joints in the odometry frame, s* the grasp pose on the rim, e = s - s* as (t, theta u), and the
commanded pose moves by v = -lambda e (L = I for a pose error in the same frame, so L+ e = e), its
speed capped. The head keeps the valve in view through the IK's gaze task. Then the fingers close,
and a gentle pull along the rim's tangent must load the wrist's FT sensor (fz, along the rim
there): that is the check. The fingers' positions cannot tell a held rim from air: the 28 mm tube
slips past the fingertips into the curl of the medial phalanges, and a hand closed on it ends at
the same knuckle angles as an empty one. A miss goes back to pre-grasp, opens the hand there and
tries again.

The rim s* is taken from perception while the arm is still out of the camera's view (the first
confident estimate, before the first pre-grasp motion) and then held for every attempt: once the
arm rises in front of the face it hides part of the rim, and the estimate fitted to what is left
creeps by a centimetre or two, enough to put the fingers beside the tube. The robot does not walk
while it grasps, so a frozen estimate loses nothing to odometry drift. A caller that saw the wheel
before the arm rose (turn_valve's regrasps) hands its rim over with `aim_at`.

The pre-grasp stands 0.1 m off the rim, not the 0.3 m a textbook approach would use: from one
stance, with the palm facing the wheel, the Hubo's arm cannot reach both a 0.3 m stand-off and the
rim (the IK runs out of shoulder and elbow range); 0.1-0.15 m it reaches.

What it must not do: read the simulator (only perception says where the wheel is), attach or weld
anything (the rim is held by contact friction only), or write hubo-ref (targets go to the
supervisor, which may refuse them: a refusal fails the attempt and is reported).
"""

from __future__ import annotations

import enum
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from perception.tracker import ValveEstimate
from motion.body_checks import BodyChecks
from skills.arm_route import RouteTo, arm_limits
from skills.blackboard import BlackboardContract
from skills.hand import (
    FINGERS_CLOSED,
    FINGERS_OPEN,
    Manipulator,
    Rim,
    finger_positions,
    hand_ft,
    pose_error,
    rim_angle_clear_of_spokes,
)
from skills.params import param
from skills.phases import PhaseMachine
from skills.skill import Skill, SkillStatus
from skills.surroundings import surroundings
from supervisor.otg import JointLimits

#: The servo's command leads the measured grasp site by at most this: the arm's sag under its own
#: weight is 2-4 mm at the hand (what the servo converges with), and a lead beyond it is the
#: integration winding up against something the hand touches (the tube, a spoke), which the stiff
#: arm (about 3 N per mm at the hand) turns into a push on the wheel: unbounded, 40-55 N, the
#: robot's CoP onto its heels or one sole unloaded.
MAX_LEAD_M = 0.008
MAX_LEAD_RAD = math.radians(4.0)
#: The way to the pre-grasp goes at this share of the joints' speed, acceleration and jerk limits.
ROUTE_SPEED_SCALE = 0.6
#: The fingers close on the rim at this share of their speed: at full speed they strike the tube,
#: and the blow, passed on by the stiff arm to the wheel and back into the robot, swings the centre
#: of pressure by several centimetres within a few hundredths of a second. At half speed they are
#: closed within close_time all the same.
CLOSE_SPEED_SCALE = 0.5
#: Goal keys the skill takes (all optional): the blackboard's valve (used when perception has no
#: estimate of its own at the start) and where on the rim to grasp.
GOAL_KEYS = ("valve", "rim_angle_deg")


class Phase(enum.StrEnum):
    """An attempt's phases; a miss in any of them starts the next attempt at look."""

    LOOK = "look"  # the rim fixed, the pre-grasp posture solved
    ROUTE = "route"  # the way to it judged (searched, where the straight one is not clear) and sent
    PREGRASP = "pregrasp"  # the hand off the rim; the fingers open there
    SERVO = "servo"  # PBVS onto the rim
    CLOSE = "close"  # the fingers close on it
    PULL = "pull"  # the check pull along the rim's tangent


TRANSITIONS: dict[Phase, tuple[Phase, ...]] = {
    Phase.LOOK: (Phase.ROUTE,),
    Phase.ROUTE: (Phase.PREGRASP, Phase.LOOK),
    Phase.PREGRASP: (Phase.SERVO, Phase.LOOK),
    Phase.SERVO: (Phase.CLOSE, Phase.LOOK),
    Phase.CLOSE: (Phase.PULL, Phase.LOOK),
    Phase.PULL: (Phase.LOOK,),
}


def rim_of(estimate: ValveEstimate) -> Rim:
    return Rim.of(estimate.centre, estimate.normal, estimate.size_m)


def seat_on(rim: Rim, measured: pin.SE3, phi: float) -> dict[str, Any]:
    """Where the closed hand sits on the rim against the grasp pose at its rim angle `phi`: out of
    the face, out along the radius, and the rotation in the site's frame. The fingers' pull puts the
    tube a few millimetres from any fixed seat, by the hand's posture and the rim's curve; an arc
    commanded through the grasp pose instead presses the arm against the rim all along it."""
    pose = rim.grasp_pose(phi)
    d = measured.translation - pose.translation
    return {
        "seat_standoff_m": float(d @ rim.normal),
        "seat_radial_m": float(d @ rim.radial(phi)),
        "seat_rotation": pin.log3(pose.rotation.T @ measured.rotation).tolist(),
    }


def seated_pose(rim: Rim, phi: float, held: Mapping[str, Any]) -> pin.SE3:
    """The grasp site holding the rim at `phi` as grasp's output `held` was seated on it (the seat
    turns with the hand along the rim; no seat given, the grasp pose)."""
    pose = rim.grasp_pose(phi, held.get("seat_radial_m", 0.0), held.get("seat_standoff_m", 0.0))
    return pin.SE3(
        pose.rotation @ pin.exp3(np.asarray(held.get("seat_rotation", (0.0, 0.0, 0.0)), float)), pose.translation
    )


@dataclass(frozen=True)
class GraspParams:
    rim_angle: float = param(
        -45.0,
        "where on the rim to grasp: counter-clockwise from the face's right as the "
        "robot sees it (-45 deg leaves the arm room for a counter-clockwise turn); moved by up to "
        "35 deg to clear the spokes perception sees",
        unit="deg",
        min=-120.0,
        max=120.0,
    )
    attempts: int = param(3, "grasp attempts before giving up", min=1, max=10)
    pregrasp: float = param(
        0.1,
        "pre-grasp stand-off from the rim, out of the face (with the palm facing the "
        "wheel, the arm reaches 0.1-0.15 m off a rim it can also grasp)",
        unit="m",
        min=0.03,
        max=0.4,
    )
    first_offset: float = param(
        0.0,
        "the first attempt's grasp point this far short of the rim, out of the face "
        "(a depth error: a deliberate miss, for testing the retry; 0 in missions)",
        unit="m",
        min=0.0,
        max=0.15,
    )
    servo_gain: float = param(2.0, "PBVS gain lambda (v = -lambda e), in 1/s", unit="Hz", min=0.1, max=10.0)
    max_speed: float = param(0.12, "the servoed hand's top speed", unit="m/s", min=0.01, max=0.5)
    position_tolerance: float = param(0.006, "servo converged within this distance", unit="m", min=0.001, max=0.05)
    angle_tolerance: float = param(4.0, "servo converged within this angle", unit="deg", min=0.5, max=20.0)
    close_time: float = param(1.2, "time the fingers get to close on the rim", unit="s", min=0.3, max=5.0)
    pull: float = param(0.02, "the gentle pull along the rim that checks the grip", unit="m", min=0.005, max=0.05)
    min_pull_force: float = param(
        6.0,
        "FT force the pull must show for a held rim (a held rim shows 15-30 N, "
        "an empty hand 1-2.5 N from its own acceleration)",
        unit="N",
        min=0.5,
        max=50.0,
    )
    phase_timeout: float = param(10.0, "longest any one phase may take", unit="s", min=1.0, max=60.0)


class Grasp(Skill):
    name = "grasp"
    doc = (
        "Grasp the handwheel's rim with the right hand: pre-grasp, PBVS onto the rim, close the fingers, "
        "verify by finger positions and a gentle pull (wrist FT); retry a miss from pre-grasp."
    )
    Params = GraspParams
    blackboard = BlackboardContract(reads=("valve",), writes=("grasp",))

    def __init__(self, ctx, params: Any = None):
        super().__init__(ctx, params)
        self.phases = PhaseMachine(TRANSITIONS, Phase.LOOK)
        self._handlers = {
            Phase.LOOK: self._tick_look,
            Phase.ROUTE: self._tick_route,
            Phase.PREGRASP: self._tick_pregrasp,
            Phase.SERVO: self._tick_servo,
            Phase.CLOSE: self._tick_close,
            Phase.PULL: self._tick_pull,
        }
        self.phi = math.radians(self.params.rim_angle)
        self.rim: Rim | None = None
        self.fallback_rim: Rim | None = None  # the blackboard's sighting, when perception has none
        self.aimed = False  # True once the rim is fixed for every attempt
        self.seed_hint: dict[str, float] | None = None
        self.pull_sense = 1.0  # the check pull's sense along the rim: +1 counter-clockwise, the turn's
        self.spokes_before: tuple[float, int] | None = None  # (spoke angle, count) before the hand touched
        self.pregrasp_joints: dict[str, float] | None = None  # the last pre-grasp posture sent
        self.m: Manipulator | None = None
        self._body: BodyChecks | None = None  # the supervisor's checks, built for the first route
        self._limits: JointLimits | None = None
        self.route: RouteTo | None = None  # the way to the pre-grasp being judged
        self.first_posture: dict[str, float] | None = None
        self.attempt = 0
        self.miss_reasons: list[str] = []
        self.offset = 0.0  # the attempt's grasp point short of the rim
        self.standoff = self.params.pregrasp  # the attempt's pre-grasp stand-off
        self.cmd: pin.SE3 | None = None  # the servo's commanded pose
        self.offset_m = np.zeros(3)  # what the servo added to the measured pose: its translation
        self.offset_rotation = np.eye(3)  # and its rotation
        self.fz0 = 0.0  # the wrist's fz with the fingers closed, before the pull
        self.fz_peak = 0.0
        self.closed_at = 0.0  # the rim angle the fingers closed at

    @property
    def phase(self) -> Phase:
        return self.phases.phase

    def on_start(self, goal: dict[str, Any]) -> None:
        unknown = sorted(set(goal) - set(GOAL_KEYS))
        if unknown:
            raise ValueError(f"grasp: unknown goal keys {unknown}; it takes {', '.join(GOAL_KEYS)}")
        phi = goal.get("rim_angle_deg", self.params.rim_angle)
        if isinstance(phi, bool) or not isinstance(phi, (int, float)) or not math.isfinite(phi) or abs(phi) > 120:
            raise ValueError(f"grasp: goal rim_angle_deg must be a number of degrees in [-120, 120], got {phi!r}")
        self.phi = math.radians(float(phi))
        valve = goal.get("valve")
        if valve is not None and not isinstance(valve, ValveEstimate):
            raise ValueError(f"grasp: goal valve must be a perception ValveEstimate, got {type(valve).__name__}")
        self.rim = None
        self.fallback_rim = rim_of(valve) if valve is not None and valve.kind == "wheel" else None
        self.aimed = False
        self.seed_hint = None
        self.pull_sense = 1.0
        self.spokes_before = None
        self.pregrasp_joints = None
        self.m = Manipulator(self.ctx)
        state = self.ctx.state()
        self.first_posture = None if state is None else dict(self.m.start_seed(state))
        self.attempt = 0
        self.miss_reasons = []
        self._begin_attempt(self.ctx.clock())

    def aim_at(
        self, rim: Rim, rim_angle_rad: float, seed: dict[str, float] | None = None, pull_sense: float = 1.0
    ) -> None:
        """Grasp this rim (seen by the caller before the arm hid it) at this rim angle instead of
        perception's estimate; `seed`, a posture near the pre-grasp (an earlier grasp's
        `pregrasp_joints`), helps the IK out of wherever the arm is now. `pull_sense` -1 makes the
        check pull clockwise: it turns a held wheel back, for a caller with less left to turn than
        a pull would turn it."""
        self.rim, self.phi, self.aimed = rim, rim_angle_rad, True
        self.seed_hint = seed
        self.pull_sense = pull_sense

    # --- phases --------------------------------------------------------------------------------------

    def _begin_attempt(self, now_s: float) -> None:
        self.attempt += 1
        self.offset = self.params.first_offset if self.attempt == 1 else 0.0
        self.cmd = None
        if self.attempt == 1:
            self.phases.restart(Phase.LOOK, now_s)
        else:
            self.phases.advance(Phase.LOOK, now_s, f"attempt {self.attempt}")

    def on_tick(self, now_s: float) -> SkillStatus:
        refused = self.m.poll()
        if refused:
            return self._give_up(f"the supervisor refused the {self.phase} motion: {refused[0]}")
        state = self.ctx.state()
        if state is None:
            return SkillStatus.RUNNING
        if self.phases.elapsed(now_s) > self.params.phase_timeout:
            return self._miss(f"{self.phase} took longer than {self.params.phase_timeout:g} s", now_s)
        if not self.aimed:
            est = self.ctx.perception.estimate(now_s)
            if est is not None and est.kind != "wheel":
                return self._give_up(f"the valve is a {est.kind}, not a handwheel")
            if est is not None:
                self.rim = rim_of(est)
                if est.spoke_count:
                    self.phi = rim_angle_clear_of_spokes(self.phi, est.angle_rad, est.spoke_count)
                    # the wheel's angle before the hand touches it: the check pull turns a held
                    # wheel, and whoever counts the turn from the grasp on must count that too
                    self.spokes_before = (est.angle_rad, est.spoke_count)
            elif self.fallback_rim is not None and self.phases.elapsed(now_s) > 1.0:
                self.rim = self.fallback_rim  # perception has nothing now: the blackboard's sighting
            else:
                return SkillStatus.RUNNING  # nothing seen yet: wait for the wheel (phase timeout)
            self.aimed = True  # from here the arm rises into the camera's view
            self.figures["rim_centre_m"] = str(np.round(self.rim.centre, 3).tolist())
        return self._handlers[self.phase](now_s, state)

    def _grasp_target(self) -> pin.SE3:
        return self.rim.grasp_pose(self.phi, standoff_m=self.offset)

    def _tick_look(self, now_s: float, state: np.ndarray) -> SkillStatus:
        T = self.m.ik.robot_from_odom(state)
        seeds = [self.m.start_seed(state), self.first_posture, self.seed_hint]
        res = None
        # the IK is local: where a miss or a turn left the arm it may be stuck against a limit, and
        # the pre-grasp is near the edge of the reach; start over from the grasp's first posture or
        # the caller's hint, and at last half as far off the rim
        for seed, share, iterations in (
            (seeds[0], 1.0, 150),
            (seeds[1], 1.0, 300),
            (seeds[2], 1.0, 300),
            (seeds[1], 0.5, 300),
            (seeds[2], 0.5, 300),
        ):
            if seed is None:
                continue
            self.standoff = max(self.offset, self.params.pregrasp * share)
            pre = self.rim.grasp_pose(self.phi, standoff_m=self.standoff)
            res = self.m.ik.solve(seed, pre, T, self.rim.centre, max_iterations=iterations)
            if res is not None:
                break
        if res is None:
            return self._give_up(
                f"the pre-grasp pose at rim angle {math.degrees(self.phi):.0f} deg, "
                f"{self.params.pregrasp:g} m off the rim, is out of the arm's reach"
            )
        self.pregrasp_joints = dict(res.joints)
        if self._body is None:
            self._body, self._limits = BodyChecks(self.ctx.robot), arm_limits(self.m)
        around = surroundings(self.ctx, self.m, state, now_s)
        self.route = RouteTo(self.m, self._body, around, state, res.joints, ROUTE_SPEED_SCALE, self._limits)
        self.phases.advance(Phase.ROUTE, now_s, "the pre-grasp posture solved")
        return self._tick_route(now_s, state)

    def _tick_route(self, now_s: float, state: np.ndarray) -> SkillStatus:
        route = self.route.step()
        if route is None:
            return SkillStatus.RUNNING
        if isinstance(route, str):
            return self._miss(f"no way to the pre-grasp: {route}", now_s)
        self.figures.update(pregrasp_way=route.name, pregrasp_clearance_m=round(route.clearance_m, 3))
        self.phases.advance(Phase.PREGRASP, now_s, f"the way to the pre-grasp sent ({route.name})")
        return SkillStatus.RUNNING

    def _tick_pregrasp(self, now_s: float, state: np.ndarray) -> SkillStatus:
        pre = self.rim.grasp_pose(self.phi, standoff_m=self.standoff)
        e = pose_error(self.m.site_pose(state), pre)
        if np.linalg.norm(e[:3]) < 0.03 and np.linalg.norm(e[3:]) < math.radians(8.0):
            # the fingers open only here, clear of the rim: a hand that closed on air behind the
            # rim would sweep it on opening there
            if float(np.max(finger_positions(state))) < 0.3:
                self.cmd = self.m.site_pose(state)
                self.phases.advance(Phase.SERVO, now_s, "at the pre-grasp, the fingers open")
            else:
                self.m.fingers(FINGERS_OPEN)
        return SkillStatus.RUNNING

    def _tick_servo(self, now_s: float, state: np.ndarray) -> SkillStatus:
        measured = self.m.site_pose(state)
        e = pose_error(measured, self._grasp_target())
        p = self.params
        if np.linalg.norm(e[:3]) < p.position_tolerance and np.linalg.norm(e[3:]) < math.radians(p.angle_tolerance):
            # what the servo's integration added to the pose it measures (the arm's sag under
            # gravity): the pull, and turn_valve's arcs, command their poses with it
            self.offset_m = self.cmd.translation - measured.translation
            self.offset_rotation = self.cmd.rotation @ measured.rotation.T
            self.figures["servo_error_mm"] = round(float(np.linalg.norm(e[:3])) * 1e3, 2)
            self.figures["servo_error_deg"] = round(math.degrees(float(np.linalg.norm(e[3:]))), 2)
            self.figures.setdefault("servo_s", round(self.phases.elapsed(now_s), 2))
            self.m.fingers(FINGERS_CLOSED, speed_scale=CLOSE_SPEED_SCALE)
            self.phases.advance(Phase.CLOSE, now_s, "the servo converged")
            return SkillStatus.RUNNING
        self._servo_step(e, measured, state)
        return SkillStatus.RUNNING

    def _servo_step(self, e: np.ndarray, measured: pin.SE3, state: np.ndarray) -> None:
        """v = -lambda e, integrated into the commanded pose (the integration takes up the arm's
        sag under gravity, which a command from the measured pose would never close), the command
        kept within MAX_LEAD_M and MAX_LEAD_RAD of the measured pose."""
        dt = 1.0 / 20.0
        v = -self.params.servo_gain * e
        speed = float(np.linalg.norm(v[:3]))
        if speed > self.params.max_speed:
            v = v * (self.params.max_speed / speed)
        t = self.cmd.translation + v[:3] * dt
        lead = t - measured.translation
        lead *= min(1.0, MAX_LEAD_M / max(float(np.linalg.norm(lead)), 1e-12))
        turn = pin.log3(pin.exp3(v[3:] * dt) @ self.cmd.rotation @ measured.rotation.T)
        turn *= min(1.0, MAX_LEAD_RAD / max(float(np.linalg.norm(turn)), 1e-12))
        self.cmd = pin.SE3(pin.exp3(turn) @ measured.rotation, measured.translation + lead)
        self._send_cmd(state)

    def _send_cmd(self, state: np.ndarray) -> bool:
        res = self.m.ik.solve(
            self.m.start_seed(state), self.cmd, self.m.ik.robot_from_odom(state), self.rim.centre, max_iterations=60
        )
        if res is not None:
            self.m.send_posture(res)
        return res is not None

    def _tick_close(self, now_s: float, state: np.ndarray) -> SkillStatus:
        if self.phases.elapsed(now_s) < self.params.close_time:
            return SkillStatus.RUNNING
        self.figures["finger_positions_rad"] = str(np.round(finger_positions(state), 2).tolist())
        self.fz0 = hand_ft(state)[2]
        self.fz_peak = 0.0
        measured = self.m.site_pose(state)
        self.closed_at = self.rim.angle_of(measured.translation)
        # the closing fingers pull the hand onto the tube wherever it sat: the pull starts from
        # where they put it (the servo's sag added), so that the arm does not pull it back
        relaxed = self._relaxed(measured)
        pull = self.pull_sense * self.params.pull * self.rim.tangent(self.phi)
        self.cmd = pin.SE3(relaxed.rotation, relaxed.translation + pull)
        self._send_cmd(state)
        self.phases.advance(Phase.PULL, now_s, "the fingers closed")
        return SkillStatus.RUNNING

    def _relaxed(self, measured: pin.SE3) -> pin.SE3:
        """The command that holds the hand at `measured` without pushing: the measured pose with the
        sag the servo took up added (a command short of the hand's seat on the rim loads the stiff
        arm against the wheel, and the wheel's reaction moves the robot's centre of pressure)."""
        return pin.SE3(self.offset_rotation @ measured.rotation, measured.translation + self.offset_m)

    def _tick_pull(self, now_s: float, state: np.ndarray) -> SkillStatus:
        self.fz_peak = max(self.fz_peak, abs(hand_ft(state)[2] - self.fz0))
        if self.phases.elapsed(now_s) < 0.8:
            return SkillStatus.RUNNING
        self.figures["pull_force_n"] = round(self.fz_peak, 2)
        if self.fz_peak < self.params.min_pull_force:
            return self._miss(
                f"the fingers closed on nothing: the pull did not load the wrist "
                f"({self.fz_peak:.1f} N < {self.params.min_pull_force:g} N)",
                now_s,
            )
        fingers = finger_positions(state)
        self.figures["attempts"] = self.attempt
        self.figures["grasp_s"] = round(self.elapsed(now_s), 2)
        site = self.m.site_pose(state)
        held_at = self.rim.angle_of(site.translation)
        # the pull turns a held wheel with it (2 cm on a 0.14 m rim: 8 deg); whoever counts the turn
        # must count this too
        travel = math.remainder(held_at - self.closed_at, 2.0 * math.pi)
        self.figures["pull_travel_deg"] = round(math.degrees(travel), 1)
        # the rim held still by its resistance: the arm lets go of the pull's load, the wheel stays
        self.cmd = self._relaxed(site)
        self._send_cmd(state)
        seat = seat_on(self.rim, site, held_at)
        self.figures.update(
            seat_standoff_mm=round(1e3 * float(seat["seat_standoff_m"]), 1),
            seat_radial_mm=round(1e3 * float(seat["seat_radial_m"]), 1),
        )
        self.outputs["grasp"] = {
            "hand": self.m.hand,
            "rim_angle_deg": math.degrees(self.phi),
            "measured_rim_angle_deg": math.degrees(held_at),
            "pull_travel_deg": math.degrees(travel),
            **(
                {}
                if self.spokes_before is None
                else {"spoke_angle_before_deg": math.degrees(self.spokes_before[0]), "spokes": self.spokes_before[1]}
            ),
            **self.rim.as_dict(),
            "finger_positions_rad": fingers.tolist(),
            "pull_force_n": self.fz_peak,
            "attempts": self.attempt,
            "command_offset_m": self.offset_m.tolist(),
            "command_rotation": pin.log3(self.offset_rotation).tolist(),
            **seat,
        }
        return self.succeed(
            f"rim held at {math.degrees(self.phi):.0f} deg after {self.attempt} attempt(s), pull {self.fz_peak:.1f} N"
        )

    # --- endings -------------------------------------------------------------------------------------

    def _miss(self, why: str, now_s: float) -> SkillStatus:
        self.miss_reasons.append(f"attempt {self.attempt}: {why}")
        self.ctx.log("WARN", f"grasp: attempt {self.attempt} missed: {why}")
        self.figures["misses"] = len(self.miss_reasons)
        if self.attempt >= self.params.attempts:
            return self._give_up(f"no grasp in {self.attempt} attempts ({'; '.join(self.miss_reasons)})")
        self._begin_attempt(now_s)  # back to pre-grasp with the hand still closed, then open it there
        return SkillStatus.RUNNING

    def _give_up(self, why: str) -> SkillStatus:
        self.m.release_all()
        return self.fail(why)

    def on_halt(self) -> None:
        if self.m is not None:
            self.m.release_all()
