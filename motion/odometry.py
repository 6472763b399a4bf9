"""Where the robot is, by its own reckoning: the stance in the odometry frame, and any body frame in it.

The odometry frame is where the robot started (its stance then is the origin, unless told
otherwise); walking moves the stance by dead reckoning (the feet stay where they were put), and
nothing else does. A body frame's pose in that frame comes from the measured joints and the IMU
tilt, hung from the feet on the floor: both measured feet put at the stance while both stand, the
planted foot put where it was placed while the other swings (the swing foot's measured place
runs a whole step ahead of where it lifted off, and the body with it: placed by the midpoint of
the feet, the head camera would be reckoned up to a step length behind where it is, and what it
sees that far nearer than it stands). So the head camera, the hands and the valve seen through
the camera are all in one frame that drifts with the feet, not with the simulator's truth.
It reckons poses; it does not walk, detect or command anything.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from lowlevel.joints import HUBO2PLUS_JOINTS, JOINT_SLOTS
from lowlevel.messages import IMU_BODY
from perception.obstacle_map import BodyCapsules
from motion.footsteps import Footstep, Stance, stance_of
from motion.leg_ik import FOOT_FRAMES
from supervisor.robot_model import RobotModel

#: The head camera's mount on the neck's last body (the MJCF's `head_camera`: pos, and its axes
#: x = -y_head, y = z_head, looking along -z = +x_head), as an OpenCV camera (x right, y down, z forward).
_HEAD_CAMERA_FRAME = "Body_NK2"
_CAMERA_OFFSET = np.array([0.09, 0.0, 0.03])
_CAMERA_ROTATION = np.array(
    [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]
)  # columns: OpenCV x, y, z in the head


#: The body as capsules between frames (m radii), for telling the robot's own depth returns from
#: the world's: wide enough for the links' widest part (the torso box, the palm with open fingers).
BODY_SKELETON: tuple[tuple[str, str, float], ...] = (
    ("Body_Hip", "Body_Torso", 0.17),
    ("Body_Torso", "Body_NK2", 0.11),
    *((f"Body_{s}SP", f"Body_{s}EP", 0.07) for s in "RL"),
    *((f"Body_{s}EP", f"Body_{s}WP", 0.06) for s in "RL"),
    *((f"Body_{s}WP", f"{side}Palm", 0.06) for s, side in (("R", "right"), ("L", "left"))),
    *((f"{side}Palm", f"{side}{tip}Tip", 0.04) for side in ("right", "left") for tip in ("Thumb", "Middle", "Pinky")),
    *((f"Body_{s}HP", f"Body_{s}KP", 0.08) for s in "RL"),
    *((f"Body_{s}KP", f"Body_{s}AP", 0.07) for s in "RL"),
    *((f"Body_{s}AP", foot, 0.12) for s, foot in (("R", "rightFoot"), ("L", "leftFoot"))),
    ("Body_RHP", "Body_LHP", 0.1),
)


def _yaw_of(rotation: np.ndarray) -> float:
    return math.atan2(rotation[1, 0], rotation[0, 0])


def stance_pose(stance: Stance) -> pin.SE3:
    """The stance as a 3D frame on the floor (z up)."""
    return pin.SE3(pin.utils.rpyToMatrix(0.0, 0.0, stance.yaw), np.array([stance.x, stance.y, 0.0]))


class Odometry:
    """The robot's stance in the odometry frame and the poses of its body frames there."""

    def __init__(self, robot: RobotModel, stance: Stance = Stance(0.0, 0.0, 0.0)):
        self.robot = robot
        self._data = robot.model.createData()
        self._stance = stance
        self._planted: Footstep | None = None  # the one foot on the floor mid-step, as placed

    @property
    def stance(self) -> Stance:
        return self._stance

    def set_stance(self, stance: Stance, planted: Footstep | None = None) -> None:
        """Walking's dead reckoning: the feet now stand at `stance`; `planted`, mid-step, is the one
        foot on the floor (where it was placed) while the other swings, None while both stand."""
        if not isinstance(stance, Stance):
            raise ValueError(f"odometry: expected a Stance, got {stance!r}")
        if planted is not None and not isinstance(planted, Footstep):
            raise ValueError(f"odometry: expected the planted foot as a Footstep, got {planted!r}")
        self._stance, self._planted = stance, planted

    def _measured(self, state: np.ndarray) -> pin.SE3:
        """Forward kinematics of the measured posture; returns T_odom_model (the model's origin in odom)."""
        joints = {n: float(state["joint"]["pos"][JOINT_SLOTS[n]]) for n in HUBO2PLUS_JOINTS}
        imu = state["imu"][IMU_BODY]
        roll, pitch = float(imu["ax"]), float(imu["ay"])
        q = self.robot.configuration(joints)
        q[3:7] = pin.Quaternion(pin.rpy.rpyToMatrix(roll, pitch, 0.0)).coeffs()
        pin.framesForwardKinematics(self.robot.model, self._data, q)
        soles = {side: self._data.oMf[self.robot.frame_id(frame)] for side, frame in FOOT_FRAMES.items()}
        planted = self._planted
        if planted is not None:
            m = soles[planted.side]
            T_model_foot = pin.SE3(pin.utils.rpyToMatrix(0.0, 0.0, _yaw_of(m.rotation)), m.translation.copy())
            T_odom_foot = pin.SE3(pin.utils.rpyToMatrix(0.0, 0.0, planted.yaw), np.array([planted.x, planted.y, 0.0]))
            return T_odom_foot * T_model_foot.inverse()
        feet = {
            side: Footstep(side, float(m.translation[0]), float(m.translation[1]), _yaw_of(m.rotation))
            for side, m in soles.items()
        }
        local = stance_of(feet["right"], feet["left"])
        sole_z = float(np.mean([m.translation[2] for m in soles.values()]))
        T_model_stance = pin.SE3(pin.utils.rpyToMatrix(0.0, 0.0, local.yaw), np.array([local.x, local.y, sole_z]))
        return stance_pose(self._stance) * T_model_stance.inverse()

    def frame_pose(self, state: np.ndarray, frame: str) -> pin.SE3:
        """A body frame of the robot model (e.g. "rightPalm", "Body_Torso") in the odometry frame, as measured."""
        T = self._measured(state)
        return T * self._data.oMf[self.robot.frame_id(frame)]

    def body_capsules(self, state: np.ndarray) -> BodyCapsules:
        """The robot's body (BODY_SKELETON) in the odometry frame, as measured."""
        T = self._measured(state)
        ends = {
            f: T.act(self._data.oMf[self.robot.frame_id(f)].translation) for a, b, _ in BODY_SKELETON for f in (a, b)
        }
        return BodyCapsules(
            np.array([ends[a] for a, _, _ in BODY_SKELETON]),
            np.array([ends[b] for _, b, _ in BODY_SKELETON]),
            np.array([r for _, _, r in BODY_SKELETON]),
        )

    def camera_pose(self, state: np.ndarray) -> np.ndarray:
        """T_odom_camera (4x4, OpenCV camera axes) of the head camera, as measured."""
        head = self.frame_pose(state, _HEAD_CAMERA_FRAME)
        return (head * pin.SE3(_CAMERA_ROTATION, _CAMERA_OFFSET)).homogeneous
