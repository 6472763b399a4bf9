"""The supervisor's own posture checks, for planners to apply before they send anything: its
self-collision guard on every posture and on every straight joint-space move between two, and its
static balance and holding-torque checks (the centre of mass inside the support polygon of the feet
in contact shrunk by the supervisor's static margin; each joint's torque to hold the posture under
its allowed share of the motor's rating) along each move.

A posture is judged as the supervisor will judge the reference it becomes: the whole body (the
joints a plan does not move as they stand, fingers included), the base tilted as the IMU says,
on the feet that carry the robot. The guards are the supervisor's classes with the supervisor's
default configuration, used read-only: this module keeps no copy of a rule, it only asks them.
It judges only: it sends nothing and reads no simulator state.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from lowlevel.messages import FT_LEFT_FOOT, FT_RIGHT_FOOT, IMU_BODY
from supervisor.balance import BalanceConfig, BalanceGuard
from supervisor.robot_model import RobotModel
from supervisor.self_collision import SelfCollisionGuard
from supervisor.torque_guard import TorqueGuard

#: Balance and torque are judged along a move at least this often (largest joint change, rad): the
#: COM moves a few mm per 0.1 rad of an arm joint, well inside the static margin between samples.
BALANCE_STEP_RAD = 0.1


@dataclass(frozen=True)
class Stand:
    """How the robot stands while the plan moves some of its joints: the rest of the posture (every
    joint by name), the feet that carry it, and the base's (roll, pitch) as the IMU reads it."""

    posture: Mapping[str, float]
    feet: tuple[str, ...] = ("rightFoot", "leftFoot")
    tilt: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        bad = [k for k, v in self.posture.items() if not math.isfinite(v)]
        if bad or not all(math.isfinite(t) for t in self.tilt):
            raise ValueError(f"stand: non-finite joint values {bad} or tilt {self.tilt!r}")


class BodyChecks:
    """The supervisor's self-collision, static balance and holding-torque verdicts on postures."""

    def __init__(self, robot: RobotModel, guard: SelfCollisionGuard | None = None):
        self.robot = robot
        self.guard = guard if guard is not None else SelfCollisionGuard(robot)
        self.balance = BalanceGuard(robot, BalanceConfig())
        self.torque = TorqueGuard(robot)
        self._zero = np.zeros(robot.model.nv)

    def configuration(self, stand: Stand, posture: Mapping[str, float]) -> np.ndarray:
        """Pinocchio q for `posture` over `stand`, the base tilted as the supervisor tilts it."""
        roll, pitch = stand.tilt
        quat = pin.Quaternion(pin.rpy.rpyToMatrix(roll, pitch, 0.0)).coeffs()
        joints = {k: v for k, v in {**stand.posture, **posture}.items() if k in self.robot.joints}
        return self.robot.configuration(joints, base_quat_xyzw=quat)

    def posture_problem(self, stand: Stand, posture: Mapping[str, float]) -> str | None:
        """Why the supervisor would refuse to hold `posture` (self-collision, balance or torque), or None."""
        return self._q_problem(self.configuration(stand, posture), stand.feet)

    def motion_problem(self, stand: Stand, start: Mapping[str, float], end: Mapping[str, float]) -> str | None:
        """Why the supervisor would refuse the straight joint-space move start -> end, or None: the
        guard's motion check over the whole line, balance and torque every BALANCE_STEP_RAD and at the end."""
        qa, qb = self.configuration(stand, start), self.configuration(stand, end)
        hit = self.guard.check_motion(qa, qb)
        if hit is not None:
            return f"{hit[1][0]} and {hit[1][1]} would collide at {hit[0]:.2f} of the move"
        n = max(1, math.ceil(float(np.max(np.abs(qb[7:] - qa[7:]))) / BALANCE_STEP_RAD))
        for k in range(1, n + 1):
            problem = self._q_problem(pin.interpolate(self.robot.model, qa, qb, k / n), stand.feet, collision=False)
            if problem is not None:
                return f"{problem} at {k / n:.2f} of the move"
        return None

    def _q_problem(self, q: np.ndarray, feet: tuple[str, ...], collision: bool = True) -> str | None:
        if collision:
            pair = self.guard.first_collision(q)
            if pair is not None:
                return f"{pair[0]} and {pair[1]} would collide"
        refusal = self.balance.refusal(self.balance.check(q, self._zero, self._zero, feet))
        if refusal is not None:
            return f"balance: {refusal}"
        torque = self.torque.torques(q, self._zero, self._zero, feet)
        if not torque.within_limits:
            return f"holding it needs {torque.max_ratio:.2f}x {torque.joint}'s allowed torque"
        return None


def stand_of(state: np.ndarray, posture: Mapping[str, float], balance: BalanceGuard) -> Stand:
    """How the robot stands by a hubo-state frame, as the supervisor reads it: the feet whose FT
    sensors carry it, the IMU's roll and pitch, and `posture` (the measured joints)."""
    fz = state["ft"]["fz"]
    imu = state["imu"][IMU_BODY]
    return Stand(
        dict(posture),
        balance.feet_in_contact(float(fz[FT_RIGHT_FOOT]), float(fz[FT_LEFT_FOOT])),
        (float(imu["ax"]), float(imu["ay"])),
    )
