"""What grasping, turning and releasing a handwheel share: the rim's geometry, the hand's pose on it,
the fingers, and the arm's IK in the odometry frame.

The grasp frame is the palm's `rightGrasp` site: the rim's tube runs along the palm's z axis there,
the palm faces into the wheel (palm y = the way the robot looks at the face) and the fingers and
thumb curl around the tube from either side. A rim point is named by its rim angle phi,
counter-clockwise as seen from the robot from the face's right (phi = 0 at 3 o'clock, 90 deg at
12 o'clock), the same sense as the valve's angle, so turning the wheel by d moves the grasp from
phi to phi + d. The IK is the arm and the waist (and the head, for the gaze) on a fixed pelvis:
targets come in the odometry frame and are moved into the IK's robot frame through the measured
pelvis. Nothing here sends a request or reads the simulator; the skills do the sending.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from lowlevel.joints import HUBO2PLUS_JOINTS, JOINT_SLOTS
from lowlevel.messages import FT_LEFT_HAND, FT_RIGHT_HAND
from motion.ik import IKError, IKModel, IKResult, WholeBodyIK
from motion.odometry import Odometry
from supervisor.requests import GROUPS
from supervisor.robot_model import RobotModel

GRASP_SITES = {"right": "rightGrasp", "left": "leftGrasp"}
HAND_GROUPS = {"right": "right_hand", "left": "left_hand"}
ARM_GROUPS = {"right": "right_arm", "left": "left_arm"}
FT_SLOTS = {"right": FT_RIGHT_HAND, "left": FT_LEFT_HAND}
#: Finger motor positions (rad on knuckle 1; knuckles 2 and 3 follow it): open, and the closing
#: target, just inside the 1.588 rad limit so an empty hand is seen as one (it gets there).
FINGERS_OPEN = 0.0
FINGERS_CLOSED = 1.55
PELVIS_FRAME = "Body_Hip"
LIMIT_MARGIN_RAD = 1e-4
#: The IK for reaching and turning: the waist and the arm on a fixed pelvis (the supervisor's
#: balance guard judges the COM), the head for the gaze.
IK_GROUPS = ("waist", "right_arm", "head")


def measured_joints(state: np.ndarray) -> dict[str, float]:
    """The measured position of every body joint by Hubo-Ach name."""
    pos = state["joint"]["pos"]
    return {n: float(pos[JOINT_SLOTS[n]]) for n in HUBO2PLUS_JOINTS}


def finger_positions(state: np.ndarray, hand: str = "right") -> np.ndarray:
    """The hand's five finger motors' measured positions (rad)."""
    return np.array([float(state["joint"]["pos"][JOINT_SLOTS[n]]) for n in GROUPS[HAND_GROUPS[hand]]])


def hand_ft(state: np.ndarray, hand: str = "right") -> tuple[float, float, float]:
    """The wrist FT reading (mx N m, my N m, fz N) in the palm frame; fz is along the palm's z,
    the rim's tangent when the rim is held, so it is the turning force the hand applies."""
    ft = state["ft"][FT_SLOTS[hand]]
    return float(ft["mx"]), float(ft["my"]), float(ft["fz"])


def fingers_posture(value: float, hand: str = "right") -> dict[str, float]:
    return {n: value for n in GROUPS[HAND_GROUPS[hand]]}


#: Where the closed fingers hold the rim's tube (28 mm across, the detector's figure) in the grasp
#: site's frame, measured: 10 mm nearer the palm and 10 mm along the site's x than the site. The
#: grasp poses put the tube there, so the closing fingers pull it hardly at all and the palm does
#: not press it: a tube held short of the seat is pulled to it and the stiff arm, holding the hand
#: where it was, pulls the robot towards the wheel with the fingers' whole grip (30-40 N at 9 mm
#: short: the centre of pressure onto the toes); a seat 2 mm deeper has the servo press the palm on
#: the tube about as hard (onto the heels).
TUBE_SEAT_IN_SITE = np.array([-0.010, -0.010, 0.0])


@dataclass(frozen=True)
class Rim:
    """A handwheel's rim in the odometry frame: centre, face normal (out of the face, towards the
    robot), radius. `right` and `up` span the face as the robot sees it."""

    centre: np.ndarray
    normal: np.ndarray
    radius_m: float

    @classmethod
    def of(cls, centre: Sequence[float], normal: Sequence[float], radius_m: float) -> Rim:
        c, n = np.asarray(centre, float), np.asarray(normal, float)
        if c.shape != (3,) or n.shape != (3,) or not (np.all(np.isfinite(c)) and np.all(np.isfinite(n))):
            raise ValueError(f"rim: centre and normal must be finite 3-vectors, got {c!r}, {n!r}")
        if not (math.isfinite(radius_m) and 0.02 < radius_m < 1.0):
            raise ValueError(f"rim: radius {radius_m!r} m is not a handwheel's")
        n = n / np.linalg.norm(n)
        if abs(n[2]) > 0.9:
            raise ValueError("rim: the face looks up or down; this grasp is for a wheel on a wall or stand")
        return cls(c, n, float(radius_m))

    @property
    def look(self) -> np.ndarray:
        """The direction the robot looks at the face in (into the face)."""
        return -self.normal

    @property
    def up(self) -> np.ndarray:
        z = np.array([0.0, 0.0, 1.0])
        u = z - (z @ self.normal) * self.normal
        return u / np.linalg.norm(u)

    @property
    def right(self) -> np.ndarray:
        return np.cross(self.look, self.up)

    def radial(self, phi: float) -> np.ndarray:
        return math.cos(phi) * self.right + math.sin(phi) * self.up

    def tangent(self, phi: float) -> np.ndarray:
        """The counter-clockwise (as the robot sees it) direction along the rim at phi."""
        return -math.sin(phi) * self.right + math.cos(phi) * self.up

    def point(self, phi: float, radial_offset_m: float = 0.0) -> np.ndarray:
        return self.centre + (self.radius_m + radial_offset_m) * self.radial(phi)

    def grasp_pose(self, phi: float, radial_offset_m: float = 0.0, standoff_m: float = 0.0) -> pin.SE3:
        """The grasp site's pose holding the rim at phi (palm z along the tangent, palm y into the
        face, the tube at TUBE_SEAT_IN_SITE), moved `standoff_m` out of the face towards the robot."""
        y, z = self.look, self.tangent(phi)
        R = np.column_stack([np.cross(y, z), y, z])
        return pin.SE3(R, self.point(phi, radial_offset_m) + standoff_m * self.normal - R @ TUBE_SEAT_IN_SITE)

    def angle_of(self, point: np.ndarray) -> float:
        """The rim angle of a point's projection on the face."""
        d = np.asarray(point, float) - self.centre
        return math.atan2(float(d @ self.up), float(d @ self.right))

    def as_dict(self) -> dict[str, object]:
        return {"centre": self.centre.tolist(), "normal": self.normal.tolist(), "radius_m": self.radius_m}


#: A grasp this far (rim angle) from a spoke's centre line: the hand (8 cm across the rim) and the
#: spoke (2 cm) clear each other, so the thumb does not close on the spoke nor catch it opening.
SPOKE_CLEARANCE_RAD = math.radians(25.0)
#: How far a grasp may move from the wanted rim angle to clear the spokes.
SPOKE_WINDOW_RAD = math.radians(35.0)


def rim_angle_clear_of_spokes(wanted: float, spoke_angle: float, spokes: int) -> float:
    """The rim angle nearest `wanted` (rad) that clears every spoke by SPOKE_CLEARANCE_RAD, within
    SPOKE_WINDOW_RAD of it (else the clearest there). `spoke_angle` is perception's: the spoke
    nearest 'up', counter-clockwise from up, so the spokes sit at pi/2 + spoke_angle + k 2pi/n."""
    pitch = 2.0 * math.pi / spokes

    def clearance(phi: float) -> float:
        d = (phi - math.pi / 2.0 - spoke_angle) % pitch
        return min(d, pitch - d)

    candidates = sorted(
        np.linspace(wanted - SPOKE_WINDOW_RAD, wanted + SPOKE_WINDOW_RAD, 71), key=lambda phi: abs(phi - wanted)
    )
    clear = [phi for phi in candidates if clearance(phi) >= SPOKE_CLEARANCE_RAD]
    return float(clear[0]) if clear else float(max(candidates, key=clearance))


def pose_error(measured: pin.SE3, desired: pin.SE3) -> np.ndarray:
    """PBVS error s - s*: (t, theta u) of the measured pose against the desired one, both in the
    same (odometry) frame: translation difference and the rotation vector of R R*^T."""
    return np.concatenate(
        [measured.translation - desired.translation, pin.log3(measured.rotation @ desired.rotation.T)]
    )


class ArmIK:
    """Grasp-site targets in the odometry frame -> joint targets for the waist, arm and head groups."""

    def __init__(self, robot: RobotModel, odometry: Odometry, hand: str = "right"):
        self.robot = robot
        self.odometry = odometry
        self.hand = hand
        if hand not in GRASP_SITES:
            raise ValueError(f"unknown hand {hand!r}; hands: {', '.join(GRASP_SITES)}")
        self.groups = tuple(ARM_GROUPS[hand] if g == "right_arm" else g for g in IK_GROUPS)
        self._ik = WholeBodyIK(robot, self.groups, floating_base=False)
        self._data = robot.model.createData()

    @property
    def model(self) -> IKModel:
        """The IK's model (the pelvis fixed in the robot frame), to judge its postures by."""
        return self._ik.model

    def robot_from_odom(self, state: np.ndarray) -> pin.SE3:
        """T_robot_odom: the measured pelvis put where the IK's robot frame has it."""
        joints = measured_joints(state)
        q = self._ik.model.full_configuration(self._ik.model.configuration(joints))
        pin.framesForwardKinematics(self.robot.model, self._data, q)
        T_robot_pelvis = self._data.oMf[self.robot.frame_id(PELVIS_FRAME)]
        return T_robot_pelvis * self.odometry.frame_pose(state, PELVIS_FRAME).inverse()

    def solve(
        self,
        seed: Mapping[str, float],
        target_odom: pin.SE3,
        T_robot_odom: pin.SE3,
        gaze_odom: np.ndarray | None = None,
        max_iterations: int = 150,
        orientation: bool = True,
    ) -> IKResult | None:
        """The posture putting the grasp site at `target_odom` from `seed` (the joints by name),
        or None if the IK cannot reach it within 5 mm and 3 deg (with `orientation` False, only the
        site's position is a target and the hand turns as it likes)."""
        T = T_robot_odom * target_odom
        try:
            self._ik.reset(seed)
            self._ik.set_hand_target(
                self.hand, T.translation, T.rotation if orientation else None, frame=GRASP_SITES[self.hand]
            )
            self._ik.set_gaze_target(None if gaze_odom is None else T_robot_odom.act(np.asarray(gaze_odom, float)))
            res = self._ik.reach(tolerance_m=1e-3, tolerance_rad=math.radians(1.0), max_iterations=max_iterations)
        except IKError:
            return None
        if res.position_error_m > 5e-3 or res.orientation_error_rad > math.radians(3.0):
            return None
        return res

    def group_targets(self, res: IKResult) -> dict[str, dict[str, float]]:
        return {g: {j: self.within_limits(j, res.joints[j]) for j in GROUPS[g]} for g in self.groups}

    def within_limits(self, joint: str, value: float) -> float:
        """The IK's answer a hair inside the joint's range: it stops on a limit to the last bit, and
        the supervisor rightly refuses a target past it by 1e-16 rad."""
        i = self.robot.joints[joint].q_indices[0]
        lo, hi = self.robot.model.lowerPositionLimit[i], self.robot.model.upperPositionLimit[i]
        return float(min(max(value, lo + LIMIT_MARGIN_RAD), hi - LIMIT_MARGIN_RAD))


#: One requester for grasping, turning and releasing, so the arm passes from one skill to the next
#: without a gap in its ownership (a skill that let go would leave the held wheel to the lease).
REQUESTER = "manipulation"


class Manipulator:
    """A skill's hands on the arm: IK targets sent to the supervisor, leases kept, refusals collected."""

    def __init__(self, ctx, hand: str = "right", lease_s: float = 1.0):
        self.ctx = ctx
        self.hand = hand
        self.ik = ArmIK(ctx.robot, ctx.odometry, hand)
        self.client = ctx.client(REQUESTER)
        self.lease_s = lease_s
        self.held: set[str] = set()
        self.refusals: list[str] = []
        self.shaped: list[str] = []
        self.seed: dict[str, float] | None = None  # the posture last sent (the IK's next start)

    @property
    def arm_groups(self) -> tuple[str, ...]:
        return self.ik.groups

    @property
    def hand_group(self) -> str:
        return HAND_GROUPS[self.hand]

    def poll(self) -> list[str]:
        """New refusals since the last poll (and keep every lease alive)."""
        new = []
        for a in self.client.answers():
            text = str(a)
            if a.verdict.name == "REFUSED" and "went quiet" not in a.detail:
                new.append(text)
            elif a.verdict.name == "SHAPED":
                self.shaped.append(text)
        self.refusals += new
        self.keepalive()
        return new

    def keepalive(self) -> None:
        """Renew the lease of every group this skill holds."""
        for g in self.held:
            self.client.keepalive(g, self.lease_s)

    def send_posture(self, res: IKResult, speed_scale: float = 1.0) -> None:
        for g, joints in self.ik.group_targets(res).items():
            self.client.target(g, joints, speed_scale=speed_scale, lease_s=self.lease_s)
            self.held.add(g)
        self.seed = {**(self.seed or {}), **res.joints}

    def send_joints(self, group: str, joints: Mapping[str, float], speed_scale: float = 1.0) -> None:
        self.client.target(group, joints, speed_scale=speed_scale, lease_s=self.lease_s)
        self.held.add(group)

    def send_trajectory(self, times: Sequence[float], postures: Sequence[Mapping[str, float]]) -> None:
        """The arm groups through `postures` (joints by name, every arm group's) at `times` (s from
        now), as one request: the supervisor judges and moves them together along the straight
        joint-space lines between the postures, the path the planner judged."""
        groups = self.arm_groups
        joints = [j for g in groups for j in GROUPS[g]]
        self.client.trajectory(
            groups[0],
            times,
            [{j: self.ik.within_limits(j, p[j]) for j in joints} for p in postures],
            lease_s=self.lease_s,
            with_groups=groups[1:],
        )
        self.held.update(groups)
        self.seed = {**(self.seed or {}), **{j: postures[-1][j] for g in self.arm_groups for j in GROUPS[g]}}

    def fingers(self, value: float, speed_scale: float = 1.0) -> None:
        self.send_joints(self.hand_group, fingers_posture(value, self.hand), speed_scale)

    def site_pose(self, state: np.ndarray) -> pin.SE3:
        """The grasp site's measured pose in the odometry frame."""
        return self.ctx.odometry.frame_pose(state, GRASP_SITES[self.hand])

    def start_seed(self, state: np.ndarray) -> dict[str, float]:
        if self.seed is None:
            self.seed = measured_joints(state)
        return self.seed

    def release_all(self) -> None:
        """Stop every group this skill moves and give it back (the supervisor holds it in place)."""
        for g in sorted(self.held):
            self.client.cancel(g)
        self.held.clear()
