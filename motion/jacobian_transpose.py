"""The thesis's Jacobian-transpose inverse kinematics (its 0.5.4, equations 10-17): the baseline.

q_{k+1} = q_k + k J^T e,  e = x_g - x  (position only, x in R^3), the chain's joints clipped to
their limits after each step. The gain k is either fixed (the thesis's equation 12 as written) or
chosen at each step as the one that minimises the linearised error, k = <e, J J^T e> / |J J^T e|^2
(Buss & Kim's choice; still a positive scalar, so still the transpose law), which is what makes
the method usable far from the goal. Self-collisions are ignored, as in the thesis.

What it is for: stepping the velocity line's points (0.5.3) and as the baseline the whole-body
QP IK is benchmarked against. What it must not do: command the robot; it returns postures.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pinocchio as pin

from motion.ik import IKResult, joints_of_groups
from supervisor.robot_model import RobotModel

#: With the adaptive gain a step along a badly conditioned direction can be huge (k ~ 1/sigma^2);
#: a cap keeps each step inside the region where the linearisation means something.
DEFAULT_MAX_STEP_RAD = 0.3


class JacobianTransposeIK:
    """Position IK of one frame by the Jacobian transpose, moving only `joints` (a group or names)."""

    def __init__(
        self,
        robot: RobotModel,
        joints: str | Sequence[str],
        frame: str,
        gain: float | None = None,
        max_step_rad: float = DEFAULT_MAX_STEP_RAD,
    ):
        names = joints_of_groups([joints]) if isinstance(joints, str) else tuple(joints)
        unknown = [j for j in names if j not in robot.joints]
        if unknown:
            raise ValueError(f"unknown joints {unknown}; known: {', '.join(robot.joints)}")
        if not robot.model.existFrame(frame):
            raise ValueError(f"no frame {frame!r} in the robot model")
        if gain is not None and not (gain > 0 and math.isfinite(gain)):
            raise ValueError(f"the gain k must be a positive number, got {gain!r}")
        if not (max_step_rad > 0 and math.isfinite(max_step_rad)):
            raise ValueError(f"max_step_rad must be a positive angle, got {max_step_rad!r}")
        self.robot = robot
        self.joint_names = names
        self.frame = frame
        self.gain = gain
        self.max_step_rad = max_step_rad
        self._fid = robot.model.getFrameId(frame)
        self._q_idx = np.array([robot.joints[j].q_indices[0] for j in names])
        self._v_idx = np.array([robot.joints[j].v_indices[0] for j in names])
        self._lower = np.array([robot.joints[j].lower for j in names])
        self._upper = np.array([robot.joints[j].upper for j in names])
        self._data = robot.model.createData()

    def position(self, q: np.ndarray) -> np.ndarray:
        pin.forwardKinematics(self.robot.model, self._data, q)
        return pin.updateFramePlacement(self.robot.model, self._data, self._fid).translation.copy()

    def _jacobian_and_error(self, q: np.ndarray, target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        J = pin.computeFrameJacobian(self.robot.model, self._data, q, self._fid, pin.LOCAL_WORLD_ALIGNED)
        return J[:3, self._v_idx], target - self._data.oMf[self._fid].translation

    def _apply(self, q: np.ndarray, J: np.ndarray, e: np.ndarray) -> np.ndarray:
        dq = J.T @ e
        if self.gain is None:
            jje = J @ dq
            denom = float(jje @ jje)
            k = float(e @ jje) / denom if denom > 1e-18 else 0.0
        else:
            k = self.gain
        dq *= k
        biggest = float(np.max(np.abs(dq)))
        if biggest > self.max_step_rad:
            dq *= self.max_step_rad / biggest
        out = q.copy()
        out[self._q_idx] = np.clip(q[self._q_idx] + dq, self._lower, self._upper)
        return out

    def step(self, q: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Equation 17: q1 = q0 + k J^T (x_g - x), one step from q (full model q) towards `target`."""
        return self._apply(q, *self._jacobian_and_error(q, np.asarray(target, dtype=float)))

    def reach(
        self, q0: np.ndarray, target: np.ndarray, tolerance_m: float = 1e-3, max_iterations: int = 200
    ) -> IKResult:
        """Step from q0 (full model q) until the frame is within tolerance_m of target, or give up."""
        x_g = np.asarray(target, dtype=float)
        if x_g.shape != (3,) or not np.all(np.isfinite(x_g)):
            raise ValueError(f"target must be a finite 3-vector, got {np.asarray(target).tolist()}")
        q = np.asarray(q0, dtype=float).copy()
        if q.shape != (self.robot.model.nq,) or not np.all(np.isfinite(q)):
            raise ValueError(f"q0 must be a finite configuration of {self.robot.model.nq} values")
        if max_iterations < 1:
            raise ValueError(f"max_iterations must be at least 1, got {max_iterations}")
        q[self._q_idx] = np.clip(q[self._q_idx], self._lower, self._upper)
        iterations = 0
        while True:
            J, e = self._jacobian_and_error(q, x_g)
            err = float(np.linalg.norm(e))
            if err <= tolerance_m or iterations >= max_iterations:
                break
            q = self._apply(q, J, e)
            iterations += 1
        joints = {n: float(q[i]) for n, i in zip(self.joint_names, self._q_idx)}
        return IKResult(joints, q, err <= tolerance_m, iterations, err, 0.0)
