"""The whole-body IK's model and frame: the robot's model with the joints the IK does not move locked,
in the robot frame (x forward, z up, the origin on the floor under the pelvis, the pelvis upright at
the height that puts the feet on the floor), and the result of a solve as joint targets by group.

It holds the model and converts configurations; it solves nothing and commands nothing.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from pink.limits import ConfigurationLimit, Limit, VelocityLimit

from lowlevel.joints import HOME_POSTURE
from supervisor.balance import BalanceConfig
from supervisor.requests import GROUPS
from supervisor.robot_model import FEET, RobotModel

#: Joint groups the whole-body IK moves by default (the hands' fingers are never IK joints).
WHOLE_BODY_GROUPS: tuple[str, ...] = ("legs", "waist", "left_arm", "right_arm", "head")
HAND_FRAMES: dict[str, str] = {"right": "rightPalm", "left": "leftPalm"}
CAMERA_FRAME = "Body_NK2"
CAMERA_AXIS = np.array([1.0, 0.0, 0.0])  # the head camera looks along the head's +x
DEFAULT_SOLVER = "daqp"
#: One IK step moves each joint at most v_max x dt. For `reach` (a posture to send as a target; the
#: supervisor times the motion) 50 ms, 0.2-0.9 rad a step, lets an arm swing out of the shallow
#: minima at its joint limits that 10 ms steps settle into (of random reachable targets, 86 % at
#: 10 ms, 91 % at 20 ms, 100 % at 50 ms); to follow a target tick by tick, pass the control period.
DEFAULT_DT_S = 0.05
#: Weight of staying near the start posture: enough to settle the redundant joints, small enough
#: not to hold the hand back from a far target (1e-2 loses 15 % of random reachable targets).
DEFAULT_POSTURE_COST = 1e-3
#: The supervisor refuses a posture whose COM is closer than its static margin to the sole's edge;
#: the IK keeps 1 cm more so its answer is not refused for the linearisation's last millimetres.
DEFAULT_COM_MARGIN_M = BalanceConfig().static_margin_m + 0.01
#: The floating base only moves as the legs carry it (the feet are held), so its bound is not a
#: motor's: it only keeps one linearised step small.
_BASE_SPEED = np.array([1.0, 1.0, 1.0, 2.0, 2.0, 2.0])  # m/s, rad/s


class IKError(RuntimeError):
    """The QP of one step has no solution (contradictory constraints), or produced no finite step."""


def finite_vector(value: object, size: int, what: str) -> np.ndarray:
    """`value` as a finite vector of `size` floats; a ValueError naming `what` otherwise."""
    v = np.asarray(value, dtype=float)
    if v.shape != (size,):
        raise ValueError(f"{what} must have {size} components, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{what} is not finite: {v.tolist()}")
    return v


def checked_rotation(value: object, what: str) -> np.ndarray:
    """`value` as a finite 3x3 rotation matrix; a ValueError naming `what` otherwise."""
    r = np.asarray(value, dtype=float)
    if r.shape != (3, 3) or not np.all(np.isfinite(r)):
        raise ValueError(f"{what} must be a finite 3x3 rotation matrix")
    if not np.allclose(r.T @ r, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
        raise ValueError(f"{what} is not a rotation matrix (R^T R != I or det < 0)")
    return r


def joints_of_groups(groups: Iterable[str]) -> tuple[str, ...]:
    """The joints of the supervisor's groups, in group order; an unknown group is a ValueError."""
    out: list[str] = []
    for g in groups:
        if g not in GROUPS:
            raise ValueError(f"unknown joint group {g!r}; groups: {', '.join(GROUPS)}")
        out.extend(GROUPS[g])
    return tuple(out)


def standing_base_height(robot: RobotModel, posture: Mapping[str, float]) -> float:
    """Pelvis height that puts the feet (their mean height) on the floor for this posture, pelvis upright."""
    q = robot.configuration({k: v for k, v in posture.items() if k in robot.joints})
    robot.forward(q)
    return -float(np.mean([robot.frame_placement(f).translation[2] for f in FEET]))


def robot_frame_configuration(robot: RobotModel, posture: Mapping[str, float]) -> np.ndarray:
    """Full model q for a posture in the robot frame (pelvis upright over the origin, feet on the floor)."""
    unknown = [k for k in posture if k not in robot.joints]
    if unknown:
        raise ValueError(f"unknown joints {unknown}; known: {', '.join(robot.joints)}")
    return robot.configuration(posture, base_position=(0.0, 0.0, standing_base_height(robot, posture)))


@dataclass(frozen=True)
class IKResult:
    """Where an IK solve ended: the joints by Hubo-Ach name and the figures to judge it by."""

    joints: dict[str, float]  # rad, every joint the IK moved
    q: np.ndarray  # the robot model's full configuration (Pinocchio's), for the guards
    converged: bool
    iterations: int  # steps taken (by `reach`: in that call)
    position_error_m: float  # worst over the frame targets (0 with none)
    orientation_error_rad: float  # worst over the targets with an orientation (0 with none)
    gaze_error_rad: float = math.nan  # angle between the camera axis and the gaze point
    com_margin_m: float = math.nan  # COM to the edge of the (unshrunk) support polygon, + inside
    feet_error_m: float = math.nan  # how far the feet in contact moved (they must not)

    def group_targets(self) -> dict[str, dict[str, float]]:
        """Targets for every supervisor group whose joints the IK moved, ready for `client.target`."""
        return {
            g: {j: self.joints[j] for j in names} for g, names in GROUPS.items() if all(j in self.joints for j in names)
        }


class IKModel:
    """The robot's Pinocchio model with every joint outside `joints` locked at `locked` values.

    With `floating_base` the pelvis is a free joint of the IK (the feet then hold the robot up);
    without, it is fixed in the robot frame at the standing height of the locked posture.
    """

    def __init__(
        self,
        robot: RobotModel,
        joints: Sequence[str],
        locked: Mapping[str, float] = HOME_POSTURE,
        floating_base: bool = True,
    ):
        unknown = [j for j in joints if j not in robot.joints]
        if unknown:
            raise ValueError(f"unknown joints {unknown}; known: {', '.join(robot.joints)}")
        fingers = [j for j in joints if len(robot.joints[j].q_indices) > 1]
        if fingers:
            raise ValueError(f"fingers are not IK joints (three coupled knuckles on one motor): {fingers}")
        bad = [k for k, v in locked.items() if k not in robot.joints or not math.isfinite(v)]
        if bad:
            raise ValueError(f"locked posture: unknown or non-finite joints {bad}")
        self.robot = robot
        self.joint_names: tuple[str, ...] = tuple(joints)
        self.floating_base = floating_base
        self.locked: dict[str, float] = dict(locked)
        self.reference_q = robot_frame_configuration(robot, self.locked)
        full = robot.model
        keep = set(self.joint_names)
        lock_ids = [
            i
            for i in range(1, full.njoints)
            if full.names[i] not in keep and not (floating_base and full.joints[i].nq == 7)
        ]
        self.model: pin.Model = pin.buildReducedModel(full, lock_ids, self.reference_q)
        self.data: pin.Data = self.model.createData()
        self._q_index = {n: self.model.joints[self.model.getJointId(n)].idx_q for n in self.joint_names}
        self._full_index = {n: robot.joints[n].q_indices[0] for n in self.joint_names}
        vmax = np.empty(self.model.nv)
        if floating_base:
            vmax[:6] = _BASE_SPEED
        for n in self.joint_names:
            vmax[self.model.joints[self.model.getJointId(n)].idx_v] = robot.joints[n].vmax
        self.velocity_limit = vmax
        self.box_limits: tuple[Limit, ...] = (ConfigurationLimit(self.model), VelocityLimit(self.model, vmax))
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()

    def configuration(self, posture: Mapping[str, float]) -> np.ndarray:
        """The IK model's q for a posture (joints the IK moves; unnamed ones at the locked values).

        Values outside a joint's limits are clipped to them: the IK must start within limits.
        """
        bad = [k for k, v in posture.items() if k not in self.robot.joints or not math.isfinite(v)]
        if bad:
            raise ValueError(f"posture: unknown or non-finite joints {bad}")
        merged = {**self.locked, **{k: v for k, v in posture.items() if k in self._q_index}}
        full = robot_frame_configuration(self.robot, merged) if self.floating_base else self.reference_q.copy()
        q = pin.neutral(self.model)
        if self.floating_base:
            q[:7] = full[:7]
        for n, i in self._q_index.items():
            q[i] = min(max(merged.get(n, 0.0), self.lower[i]), self.upper[i])
        return q

    def joint_values(self, q: np.ndarray) -> dict[str, float]:
        return {n: float(q[i]) for n, i in self._q_index.items()}

    def full_configuration(self, q: np.ndarray) -> np.ndarray:
        """The robot model's q (locked joints at their values) for an IK model q."""
        out = self.reference_q.copy()
        if self.floating_base:
            out[:7] = q[:7]
        for n, i in self._q_index.items():
            out[self._full_index[n]] = q[i]
        return out

    def frame_id(self, frame: str) -> int:
        if not self.model.existFrame(frame):
            raise ValueError(f"no frame {frame!r} in the robot model")
        return self.model.getFrameId(frame)
