"""The whole-body IK's tasks that pink lacks, in pink's mould: a frame's position, the head camera's
gaze at a point, a posture over the moving joints only, each with one scalar cost.

Each task gives its error and Jacobian (and its QP terms); it knows no solver and no goal.
"""

from __future__ import annotations

import numpy as np
import pink
import pinocchio as pin
from pink.tasks import PostureTask, Task

from motion.ik_model import CAMERA_AXIS, CAMERA_FRAME, finite_vector


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _skew(a: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


class _ScalarCostTask(Task):
    """A task with one scalar cost: its QP terms without pink's per-call weight matrices (the
    step's budget is 1 ms and pink's generic version costs tens of µs per task)."""

    def error_and_jacobian(self, configuration: pink.Configuration) -> tuple[np.ndarray, np.ndarray]:
        return self.compute_error(configuration), self.compute_jacobian(configuration)

    def compute_qp_objective(self, configuration: pink.Configuration) -> tuple[np.ndarray, np.ndarray]:
        e, J = self.error_and_jacobian(configuration)
        w2 = float(self.cost) ** 2
        mu = self.lm_damping * w2 * float(e @ e) * self.gain**2
        H = w2 * (J.T @ J)
        if mu > 0:
            H += mu * configuration.tangent.eye
        return H, (w2 * self.gain) * (e @ J)


class PositionTask(_ScalarCostTask):
    """A frame's origin to a point in the world: e = p - p*, J = the frame's linear Jacobian (world axes).

    pink's FrameTask with a zero orientation cost still measures position through the SE(3) log,
    which couples it to the rotation error; a position goal needs the plain difference.
    """

    def __init__(self, frame: str, cost: float = 1.0, lm_damping: float = 0.0):
        super().__init__(cost=cost, lm_damping=lm_damping)
        self.frame = frame
        self.target: np.ndarray | None = None

    def set_target(self, position: np.ndarray) -> None:
        self.target = finite_vector(position, 3, f"{self.frame} position target")

    def compute_error(self, configuration: pink.Configuration) -> np.ndarray:
        return configuration.get_transform_frame_to_world(self.frame).translation - self.target

    def compute_jacobian(self, configuration: pink.Configuration) -> np.ndarray:
        fid = configuration.model.getFrameId(self.frame)
        return pin.getFrameJacobian(configuration.model, configuration.data, fid, pin.LOCAL_WORLD_ALIGNED)[:3]

    def __repr__(self) -> str:
        return f"PositionTask({self.frame!r}, target={self.target})"


class GazeTask(_ScalarCostTask):
    """Point a frame's axis (the head camera's +x) at a point: e = a x d, a the axis, d the unit
    direction from the frame to the point, both in world axes; e = 0 when the camera looks at it.

    de/dq = [d]x [a]x J_w - [a]x (I - d d^T) / |r| J_v: the axis turns with the frame's angular
    velocity and the direction turns as the frame translates.
    """

    def __init__(self, frame: str = CAMERA_FRAME, axis: np.ndarray = CAMERA_AXIS, cost: float = 0.1):
        super().__init__(cost=cost)
        self.frame = frame
        self.axis = finite_vector(axis, 3, "gaze axis") / np.linalg.norm(axis)
        self.target: np.ndarray | None = None

    def set_target(self, point: np.ndarray) -> None:
        self.target = finite_vector(point, 3, "gaze target")

    def _geometry(self, configuration: pink.Configuration) -> tuple[np.ndarray, np.ndarray, float]:
        oMf = configuration.get_transform_frame_to_world(self.frame)
        a = oMf.rotation @ self.axis
        r = self.target - oMf.translation
        dist = float(np.linalg.norm(r))
        if dist < 1e-6:
            raise ValueError(f"gaze target {self.target.tolist()} is at the camera itself")
        return a, r / dist, dist

    def angle(self, configuration: pink.Configuration) -> float:
        a, d, _ = self._geometry(configuration)
        return float(np.arccos(np.clip(a @ d, -1.0, 1.0)))

    def error_and_jacobian(self, configuration: pink.Configuration) -> tuple[np.ndarray, np.ndarray]:
        a, d, dist = self._geometry(configuration)
        fid = configuration.model.getFrameId(self.frame)
        J = pin.getFrameJacobian(configuration.model, configuration.data, fid, pin.LOCAL_WORLD_ALIGNED)
        A = _skew(a)
        de_dw = _skew(d) @ A
        de_dv = A @ (np.eye(3) - np.outer(d, d)) / (-dist)
        return _cross(a, d), de_dw @ J[3:] + de_dv @ J[:3]

    def compute_error(self, configuration: pink.Configuration) -> np.ndarray:
        return self.error_and_jacobian(configuration)[0]

    def compute_jacobian(self, configuration: pink.Configuration) -> np.ndarray:
        return self.error_and_jacobian(configuration)[1]

    def __repr__(self) -> str:
        return f"GazeTask({self.frame!r}, target={self.target})"


class JointPostureTask(PostureTask):
    """pink's PostureTask (stay near a posture; the floating base is free) with its QP terms
    written directly: its Jacobian is a selection, so H is diagonal and needs no product."""

    def compute_qp_objective(self, configuration: pink.Configuration) -> tuple[np.ndarray, np.ndarray]:
        nv = configuration.model.nv
        e = self.compute_error(configuration)
        root = nv - len(e)
        w2 = float(self.cost) ** 2
        diag = np.full(nv, w2)
        diag[:root] = 0.0
        c = np.zeros(nv)
        c[root:] = (w2 * self.gain) * e
        return np.diag(diag), c
