"""The push of a lever, planned: its geometry, the hand's postures on the handle, and dry runs of
the whole-body IK over the whole push.

`LeverGeometry` is a lever as the push sees it, in the robot frame. `PushPlanner` holds the push's
whole-body IK for one lever seen from one stance: the poses of the way in (raised, pulled back,
above the handle) and of the arc, and dry runs of them, one (hand posture, crouch) candidate at a
time, with the supervisor's self-collision guard between consecutive postures. push_lever plans
with it at the lever and then moves along its poses; approach plans with it to choose a stance
from which the whole push is reachable.

It only computes: it sends nothing, reads no channel and never the simulator.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace

import numpy as np
import pinocchio as pin

from perception.tracker import ValveEstimate
from motion.ik import IKResult, WholeBodyIK
from supervisor.robot_model import RobotModel
from supervisor.self_collision import SelfCollisionGuard

#: The groups the push moves: the legs lower the pelvis, the waist and the arm follow the arc, the
#: head keeps the lever in the camera's view (the only way to see it turn).
PUSH_GROUPS: tuple[str, ...] = ("legs", "waist", "right_arm", "head")
#: The gaze's weight against the hand's place (1): on the arc's fixed point for the way in, and
#: less on the handle once the hand is on it, where the neck turns the camera at no cost to the
#: hand and, where the neck runs out, the waist and the pelvis must not be pulled off the hand's
#: target for it (a gaze weighted as the arc's, on a high lever at the arm's reach, pulls the hand
#: 2 cm off the handle).
GAZE_COST_ARC = 0.1
GAZE_COST_HANDLE = 0.03
PALM_FRAME = "rightPalm"
PELVIS_FRAME = "Body_Hip"
#: The lever valve's stop: the handle pushed straight down. A goal at or past STOP_REACHED_RAD is
#: the stop itself: the push plans its arc STOP_OVERTRAVEL_RAD past it, so the hand's compliance
#: (the arm lags its command by up to about 5 deg of arc under a 30 N push) and the angle's
#: measuring error (about 2 deg) cannot leave the handle short of it (the stop holds the handle
#: and the push's admittance holds the force there), and the lever counts as at its stop from
#: STOP_REACHED_RAD, the stop less what perception's angle is good to.
STOP_RAD = math.pi / 2
STOP_REACHED_RAD = math.radians(88.0)
STOP_OVERTRAVEL_RAD = math.radians(6.0)


def arc_end(angle_goal: float) -> float:
    """Where the push's arc ends for a lever asked to `angle_goal` (rad): past the stop for the stop."""
    return STOP_RAD + STOP_OVERTRAVEL_RAD if angle_goal >= STOP_REACHED_RAD else angle_goal


#: The handle's bar is this far in front of the hinge's face (the scene's lever: grip axis 3 cm out)
#: and this thick (radius of the grip): the hand lands on its top, not on its axis.
HANDLE_OFFSET_M = 0.03
HANDLE_RADIUS_M = 0.02
#: The point of the hand that touches the handle, in the palm frame: the little finger's edge (palm
#: -z side), out along the fingers (+x). The push runs along the palm's z axis, the one force axis
#: Hubo's three-axis wrist FT measures (fz), so the force on the handle is the force it reads.
#: The sign: pushing along -palm z (the pinky side leads) keeps the forearm forward and the elbow
#: low over the whole arc for a hand reaching forward (the other sign needs a raised elbow).
CONTACT_IN_PALM = np.array([0.06, -0.011, -0.036])
PUSH_AXIS_SIGN = -1.0  # palm z = PUSH_AXIS_SIGN x (push direction, tilted)
#: The fingers lead the wrist onto the handle: tilted this much, the wrist's box (the widest part of
#: the hand, which the palm FT does not see) stays above the handle while the fingers touch it.
HAND_TILT_RAD = math.radians(20.0)
#: The hand's roll about the push line: the fingers point into the valve's face turned this much
#: towards the robot's right (along the handle, towards its end), the posture the IK reaches over
#: the whole arc from a frontal stance for a lever at 1 m.
HAND_ROLL_RAD = math.radians(30.0)


@dataclass(frozen=True)
class HandPosture:
    """The hand's orientation on the handle: its tilt (fingers leading) and roll about the push line."""

    tilt_rad: float
    roll_rad: float

    def __str__(self) -> str:
        return f"tilt {math.degrees(self.tilt_rad):.0f} deg, roll {math.degrees(self.roll_rad):.0f} deg"


#: The hand postures tried, in order: the tuned one first, then more roll (the fingers further along
#: the handle, which a low or a high lever needs: the forearm then runs along the handle instead of
#: reaching across it), some without the tilt. Found by an offline IK search over the random worlds'
#: levers (0.81-1.22 m high, 0.25-0.40 m handles) from the lever stance of `approach`.
HAND_POSTURES: tuple[HandPosture, ...] = (HandPosture(HAND_TILT_RAD, HAND_ROLL_RAD),) + tuple(
    HandPosture(math.radians(t), math.radians(r))
    for t, r in ((20, 45), (20, 60), (20, 75), (0, 45), (0, 60), (0, 75), (0, 30))
)
#: The pelvis drop tried after `pelvis_drop` (with every hand posture again): a low lever's arc ends
#: below the hand's reach from the shallower crouch.
DEEP_DROP_M = 0.15
PLAN_STEP_RAD = math.radians(6.0)  # the dry run's step along the arc
PLAN_ITERATIONS = 60  # IK iterations per dry-run step, warm-started from the last
PLAN_TOLERANCE_M = 0.01  # a hand posture whose dry run misses the arc by more than this is not used
DESCENT_GAZE_STEPS = (1.0 / 3.0, 2.0 / 3.0)  # the dry run's descent poses, by how far the gaze is on the handle
#: The way in's poses (raised, pulled back, above the handle) are waypoints in free space: 2 cm off
#: one still leaves the hand clear of the handle (it passes `clearance`, 6 cm, above it). A high
#: lever's way in is at the arm's reach, and the arc's tolerance there turned down hand postures
#: whose arc the IK follows to the millimetre, as their way in misses by 1-2 cm. push_lever refuses
#: to send any pose further off than this.
WAYPOINT_TOLERANCE_M = 0.02
#: How far the hand backs off towards the robot before standing up: the fingers, pointing into the
#: valve's face, must be clear of the handle before the hand drops past it.
RETREAT_M = 0.20
#: A pulled-back pose this far above the shoulder is reached from below: the hand first goes to it
#: at the shoulder's height, then rises straight up (an arm swung straight up to a high lever sweeps
#: the fingers through the handle from below; for a lower one the waypoint would bring the wrist
#: against the torso).
RAISE_ABOVE_SHOULDER_M = 0.12
SHOULDER_FRAME = "Body_RSP"


@dataclass(frozen=True)
class LeverGeometry:
    """The lever as the skill plans on it, in the IK's robot frame (m, unit vectors)."""

    pivot: np.ndarray  # on the hinge axis
    normal: np.ndarray  # out of the face, towards the robot (horizontal)
    zero: np.ndarray  # the handle's direction at angle 0 (horizontal, to the robot's right)
    down: np.ndarray  # the handle's direction at 90 deg (the hinge turns zero into down)
    length_m: float

    @classmethod
    def from_estimate(cls, est: ValveEstimate, T_robot_odom: pin.SE3) -> LeverGeometry:
        R, t = T_robot_odom.rotation, T_robot_odom.translation
        n = R @ np.asarray(est.normal, float)
        n[2] = 0.0  # a lever's face is vertical; a tilted normal is the estimate's noise
        n /= np.linalg.norm(n)
        axis = -n  # the hinge turns the handle from the robot's right towards the floor about -normal
        d = R @ np.asarray(est.direction, float)
        d -= (d @ n) * n
        d /= np.linalg.norm(d)
        side = np.cross(axis, d)
        a = est.angle_rad
        zero = math.cos(a) * d - math.sin(a) * side  # undo the estimated turn
        return cls(R @ np.asarray(est.centre, float) + t, n, zero, np.cross(axis, zero), float(est.size_m))

    def shifted(self, delta: np.ndarray) -> LeverGeometry:
        """The same lever moved by `delta` (m, robot frame)."""
        return replace(self, pivot=self.pivot + np.asarray(delta, float))

    def handle(self, angle: float) -> np.ndarray:
        return math.cos(angle) * self.zero + math.sin(angle) * self.down

    def push_direction(self, angle: float) -> np.ndarray:
        """Where the handle's tip moves as the angle grows (the arc's tangent)."""
        return -math.sin(angle) * self.zero + math.cos(angle) * self.down

    def contact_point(self, angle: float, radius_m: float, depth_m: float) -> np.ndarray:
        """The top of the handle's bar at `radius_m` from the pivot, `depth_m` into it (negative: above)."""
        p = self.push_direction(angle)
        return (
            self.pivot + HANDLE_OFFSET_M * self.normal + radius_m * self.handle(angle) + (depth_m - HANDLE_RADIUS_M) * p
        )

    def angle_of(self, point: np.ndarray, radius_m: float, depth_m: float) -> float:
        """The lever angle at which `point` would be the hand's contact point (its arc, inverted)."""
        v = np.asarray(point, float) - self.pivot
        raw = math.atan2(float(v @ self.down), float(v @ self.zero))
        return raw + math.atan2(HANDLE_RADIUS_M - depth_m, radius_m)

    def hand_pose(self, angle: float, radius_m: float, depth_m: float, hand: HandPosture = HAND_POSTURES[0]) -> pin.SE3:
        """The palm frame whose contact point sits on the handle, pushing along the arc."""
        p = self.push_direction(angle)
        e1 = -self.normal
        e2 = np.cross(p, e1)
        x = math.cos(hand.roll_rad) * e1 + math.sin(hand.roll_rad) * e2
        xt = math.cos(hand.tilt_rad) * x + math.sin(hand.tilt_rad) * p
        zt = PUSH_AXIS_SIGN * (-math.sin(hand.tilt_rad) * x + math.cos(hand.tilt_rad) * p)
        R = np.column_stack([xt, np.cross(zt, xt), zt])
        return pin.SE3(R, self.contact_point(angle, radius_m, depth_m) - R @ CONTACT_IN_PALM)


@dataclass(frozen=True)
class PushPlan:
    """A hand posture and a crouch whose dry run reaches the whole push without a self-collision."""

    hand: HandPosture
    pelvis_drop_m: float
    miss_m: float


class PushPlanner:
    """The push's whole-body IK for one lever seen from one stance, and its dry runs.

    The IK starts from `posture` (the robot's joints at that stance, by name) with the feet held;
    `reach` solves one hand pose with the pelvis lowered, warm-started from the last solution.
    `try_next` dry-runs the next (hand posture, crouch) candidate, the tuned one first and the deep
    crouch after every posture at `pelvis_drop`; `misses` says why each failed one failed.
    """

    def __init__(
        self,
        robot: RobotModel,
        posture: Mapping[str, float],
        lever: LeverGeometry,
        *,
        angle_start: float,
        angle_goal: float,
        grip_fraction: float,
        clearance: float,
        pelvis_drop: float,
    ) -> None:
        self.lever = lever
        self.radius = grip_fraction * lever.length_m
        self.angle_start, self.clearance = angle_start, clearance
        self.angle_goal = arc_end(angle_goal)  # the arc's end: past the stop for a goal at it
        self._posture = dict(posture)
        self.ik = WholeBodyIK(robot, groups=PUSH_GROUPS)
        self._guard = SelfCollisionGuard(robot)
        self.ik.reset(self._posture)
        self._pelvis0 = self.ik.configuration.get_transform_frame_to_world(PELVIS_FRAME)
        self._shoulder_z = float(self.ik.configuration.get_transform_frame_to_world(SHOULDER_FRAME).translation[2])
        drops = (pelvis_drop,) + ((DEEP_DROP_M,) if pelvis_drop < DEEP_DROP_M else ())
        self.candidates: list[tuple[HandPosture, float]] = [(h, d) for d in drops for h in HAND_POSTURES]
        self._next = 0
        self.misses: list[str] = []

    def reset(self) -> None:
        """Back to the stance's posture (the IK's warm start)."""
        self.ik.reset(self._posture)

    @property
    def exhausted(self) -> bool:
        return self._next >= len(self.candidates)

    def try_next(self) -> PushPlan | None:
        """Dry-run the next candidate: its plan if it reaches the whole push, else None (see `misses`)."""
        hand, drop = self.candidates[self._next]
        self._next += 1
        miss, why = self.dry_run(hand, drop)
        if why:
            self.misses.append(f"{hand}, pelvis {1000 * drop:.0f} mm down: {why}")
            return None
        return PushPlan(hand, drop, miss)

    def holds_when_shifted(self, plan: PushPlan, shift_m: float) -> bool:
        """Whether `plan` still reaches the whole push with the lever `shift_m` nearer, further, to
        the left and to the right: a stance walked to within its tolerance, and a lever estimated
        within its noise, leave the hand that far off the plan's lever."""
        nominal = self.lever
        try:
            for d in ((shift_m, 0.0, 0.0), (-shift_m, 0.0, 0.0), (0.0, shift_m, 0.0), (0.0, -shift_m, 0.0)):
                self.lever = nominal.shifted(np.array(d))
                if self.dry_run(plan.hand, plan.pelvis_drop_m)[1]:
                    return False
            return True
        finally:
            self.lever = nominal

    def plan(self) -> PushPlan | None:
        """The first candidate that reaches the whole push, or None when none does."""
        while not self.exhausted:
            found = self.try_next()
            if found is not None:
                return found
        return None

    def raised_pose(self, hand: HandPosture) -> pin.SE3 | None:
        """The waypoint below a high pulled-back pose (None: the lever is low enough to go straight)."""
        back = self.back_pose(hand)
        if back.translation[2] - self._shoulder_z <= RAISE_ABOVE_SHOULDER_M:
            return None
        return pin.SE3(back.rotation, np.array([*back.translation[:2], self._shoulder_z]))

    def back_pose(self, hand: HandPosture) -> pin.SE3:
        """Above the handle, pulled back towards the robot."""
        # Over the handle from the robot's side first: a hand swinging up from the hip straight to
        # the contact point would sweep through the handle from below.
        above = self.lever.hand_pose(self.angle_start, self.radius, -self.clearance, hand)
        return pin.SE3(above.rotation, above.translation + RETREAT_M * self.lever.normal)

    def reach(
        self,
        hand: pin.SE3,
        drop: float,
        iterations: int,
        orient: bool = True,
        angle: float = 0.0,
        on_handle: float = 0.0,
    ) -> IKResult:
        """Whole-body IK for the hand pose (its position only, unless `orient`) with the pelvis `drop`
        lower (feet held), warm-started from where the IK last was, the head looking at
        `gaze_point(angle, on_handle)`."""
        ik = self.ik
        ik.set_hand_target("right", hand.translation, hand.rotation if orient else None)
        ik.set_frame_target(
            PELVIS_FRAME,
            self._pelvis0.translation - np.array([0.0, 0.0, drop]),
            self._pelvis0.rotation,
            position_cost=0.3,
            orientation_cost=0.3,
        )
        ik.set_gaze_target(*self.gaze_point(angle, on_handle))
        return ik.reach(max_iterations=iterations)

    def gaze_point(self, angle: float, on_handle: float) -> tuple[np.ndarray, float]:
        """Where the head looks and at what weight: a fixed point of the arc's middle while the hand
        is off the handle (`on_handle` 0), the middle of the handle at `angle` (rad) while it is on
        it (1), and in between on the line from one to the other, so the head never jumps.

        The handle's middle where it is: from 0.3 m a 0.39 m handle fills most of the image, and a
        gaze off its middle runs the grip out of the frame, and a lever whose grip is out of the frame
        is not taken by the detector: it would go unseen for the whole push."""
        w = float(np.clip(on_handle, 0.0, 1.0))
        arc = self.lever.pivot + 0.5 * self.radius * self.lever.handle(math.pi / 4)
        handle = self.lever.pivot + 0.5 * self.lever.length_m * self.lever.handle(angle)
        return (1.0 - w) * arc + w * handle, (1.0 - w) * GAZE_COST_ARC + w * GAZE_COST_HANDLE

    def dry_run(self, hand: HandPosture, pelvis_drop: float) -> tuple[float, str]:
        """The worst hand position error (m) of the IK down the arc with this hand posture (the
        pelvis lowering), and why the push cannot be done so ("" if it can): a pose of the way in
        (raised, back, above, the descent) missed by over WAYPOINT_TOLERANCE_M, the arc by over
        PLAN_TOLERANCE_M, or a self-collision on the way between poses as the supervisor's guard
        would see it. Nothing is sent."""
        self.reset()
        g, r, a0 = self.lever, self.radius, self.angle_start
        way_in = [
            ("raised", self.raised_pose(hand)),
            ("pulled back", self.back_pose(hand)),
            ("above the handle", g.hand_pose(a0, r, -self.clearance, hand)),
        ]
        poses = [(name, p, 0.0, 300, WAYPOINT_TOLERANCE_M, a0, 0.0) for name, p in way_in if p is not None]
        # the descent, the head sliding onto the handle as the skill streams it
        poses += [
            (
                "the descent",
                g.hand_pose(a0, r, -self.clearance * (1.0 - w), hand),
                0.0,
                PLAN_ITERATIONS,
                WAYPOINT_TOLERANCE_M,
                a0,
                w,
            )
            for w in DESCENT_GAZE_STEPS
        ]
        span = self.angle_goal - a0
        steps = max(1, math.ceil(span / PLAN_STEP_RAD))
        poses += [
            (
                "the arc",
                g.hand_pose(a0 + span * k / steps, r, 0.0, hand),
                pelvis_drop * k / steps,
                PLAN_ITERATIONS,
                PLAN_TOLERANCE_M,
                a0 + span * k / steps,
                1.0,
            )
            for k in range(steps + 1)
        ]
        worst = 0.0
        q_prev = self.ik.model.full_configuration(self.ik.q)
        for name, pose, drop, iterations, tolerance, angle, on_handle in poses:
            error = self.reach(pose, drop, iterations, angle=angle, on_handle=on_handle).position_error_m
            if error > tolerance:
                return max(worst, error), f"{name} {1000 * error:.0f} mm off"
            if name == "the arc":
                worst = max(worst, error)
            q = self.ik.model.full_configuration(self.ik.q)
            hit = self._guard.check_motion(q_prev, q)
            if hit is not None:
                return worst, f"{hit[1][0]}-{hit[1][1]} would collide"
            q_prev = q
        return worst, ""
