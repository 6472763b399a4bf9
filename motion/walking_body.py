"""The robot model's side of the walk: leg IK with the whole-body COM placed, the swing leg's ZMP gain, servo sag.

`WalkingBody` answers the walking controller's questions about the robot (Pinocchio model): where
the pelvis must be for the whole-body COM to land on the pendulum's, how much the swing leg's
acceleration moves the ZMP (the linearised centroidal momentum), and how far each leg servo gives
under the planned load. It keeps its own Pinocchio data, so the per-cycle work leaves the shared
model's alone. It computes only: no plan, no timing, no hubo-ref (those are `motion.walking`'s).
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from motion.footsteps import SIDES, Footstep, Side, Stance, feet_of
from motion.leg_ik import FOOT_FRAMES, LegIK
from motion.swing import placed_pose
from motion.walking_types import WalkingConfig
from motion.zmp_preview import GRAVITY_M_S2
from supervisor.robot_model import RobotModel

_GAIN_ITERATIONS = 8
_GAIN_STEP_M = 1e-3


def rot2(yaw: float) -> np.ndarray:
    """The planar rotation by `yaw`."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s], [s, c]])


class WalkingBody:
    """The model-based parts of the walk, for one robot model and walking configuration.

    `zmp_point` is where the ZMP goes under each supporting foot (foot frame); `upper_body` the
    joints the walk leaves as measured, set once the controller has read the robot.
    """

    def __init__(self, robot: RobotModel, config: WalkingConfig, zmp_point: dict[Side, np.ndarray]):
        self.robot, self.config = robot, config
        self.ik = LegIK(robot)
        self.data = robot.model.createData()
        self.mass = robot.mass()
        self.zmp_point = zmp_point
        self.upper_body: dict[str, float] = {}

    def foot_point(self, foot: Footstep) -> np.ndarray:
        """Where the ZMP goes under `foot` when it supports (world x-y)."""
        return np.array([foot.x, foot.y]) + rot2(foot.yaw) @ self.zmp_point[foot.side]

    def configuration(self, legs: dict[str, float], pelvis: pin.SE3) -> np.ndarray:
        return self.robot.configuration(
            {**self.upper_body, **legs}, pelvis.translation, pin.Quaternion(pelvis.rotation).coeffs()
        )

    def com(self, q: np.ndarray) -> np.ndarray:
        return pin.centerOfMass(self.robot.model, self.data, q).copy()

    def com_ik(
        self,
        com_xy: np.ndarray,
        pelvis_rot: np.ndarray,
        height: float,
        feet: dict[Side, pin.SE3],
        offset: np.ndarray,
        iterations: int,
    ) -> tuple[dict[str, float], pin.SE3, np.ndarray, np.ndarray]:
        """Leg joints with the pelvis placed so the whole-body COM lands on `com_xy`.

        `offset` is the pelvis's guess relative to the COM; returns (legs, pelvis, com, new offset).
        """
        pelvis_xy = com_xy + offset
        for _ in range(iterations):
            pelvis = pin.SE3(pelvis_rot, np.array([pelvis_xy[0], pelvis_xy[1], height]))
            legs = self.ik.solve(pelvis, feet["right"], feet["left"])
            com = self.com(self.configuration(legs, pelvis))
            # The pelvis carries most of the mass with it: moving it by the COM error converges fast.
            pelvis_xy = pelvis_xy + (com_xy - com[:2])
        return legs, pelvis, com, pelvis.translation[:2] - com[:2]

    def swing_gain(self, side: Side) -> np.ndarray:
        """(2, 3): ZMP shift per unit swing-foot acceleration (stance-foot frame), the COM held still.

        The linearised centroidal angular momentum of the legs and upper body exchanging motion,
        at mid-swing of a step in place: dp = (-dL_y, dL_x) / (M g), dL = A_G(q) dq/dx_foot. (It
        varies by a third between a trailing and a leading swing foot; sampling it along the swing
        changed neither the walk's ZMP margins nor its stride in simulation, so one posture serves.)
        """
        cfg = self.config
        stance, swing = feet_of(Stance(0.0, 0.0, 0.0), cfg.limits)
        if side == "right":
            stance, swing = swing, stance
        feet = {stance.side: placed_pose(stance), side: placed_pose(swing)}
        feet[side].translation = feet[side].translation + np.array([0.0, 0.0, cfg.swing.height_m])
        com_xy = self.foot_point(stance)
        rot = np.eye(3)
        legs, pelvis, _, offset = self.com_ik(com_xy, rot, cfg.pelvis_height_m, feet, np.zeros(2), _GAIN_ITERATIONS)
        q0 = self.configuration(legs, pelvis)
        centroidal = pin.computeCentroidalMap(self.robot.model, self.data, q0)
        gain = np.zeros((2, 3))
        for axis in range(3):
            moved = dict(feet)
            moved[side] = pin.SE3(feet[side].rotation, feet[side].translation + _GAIN_STEP_M * np.eye(3)[axis])
            legs1, pelvis1, _, _ = self.com_ik(com_xy, rot, cfg.pelvis_height_m, moved, offset, _GAIN_ITERATIONS)
            dq = pin.difference(self.robot.model, q0, self.configuration(legs1, pelvis1)) / _GAIN_STEP_M
            momentum = centroidal @ dq
            gain[:, axis] = np.array([-momentum[4], momentum[3]]) / (self.mass * GRAVITY_M_S2)
        return gain

    def sag(
        self,
        legs: dict[str, float],
        pelvis: pin.SE3,
        support: tuple[Side, ...],
        feet: dict[Side, pin.SE3],
        zmp: np.ndarray,
        com_acc: np.ndarray,
    ) -> dict[str, float]:
        """How far each leg servo will give under the planned load (rad): its torque over the stiffness.

        Static torques of the planned posture, the ground carrying the robot's weight and the
        COM's planned acceleration at the planned ZMP, shared between the support feet.
        """
        k = self.config.leg_stiffness_nm_per_rad
        if k <= 0.0:
            return {n: 0.0 for n in legs}
        model, data = self.robot.model, self.data
        q = self.configuration(legs, pelvis)
        pin.computeJointJacobians(model, data, q)
        pin.updateFramePlacements(model, data)
        tau = pin.rnea(model, data, q, np.zeros(model.nv), np.zeros(model.nv))
        force = self.mass * np.array([com_acc[0], com_acc[1], GRAVITY_M_S2])
        for side, (share, cop) in self.load_shares(support, feet, zmp).items():
            fid = self.robot.frame_id(FOOT_FRAMES[side])
            f = share * force
            lx, ly, lz = np.array([cop[0], cop[1], 0.0]) - data.oMf[fid].translation
            moment = (ly * f[2] - lz * f[1], lz * f[0] - lx * f[2], lx * f[1] - ly * f[0])
            wrench = np.concatenate([f, moment])
            tau -= pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED).T @ wrench
        return {n: float(tau[self.robot.joints[n].v_indices[0]]) / k for n in legs}

    def load_shares(
        self, support: tuple[Side, ...], feet: dict[Side, pin.SE3], zmp: np.ndarray
    ) -> dict[Side, tuple[float, np.ndarray]]:
        """Each support foot's share of the load and its centre of pressure, so that together they make `zmp`."""
        if len(support) == 1:
            return {support[0]: (1.0, zmp)}
        pts = {side: feet[side].translation[:2] + feet[side].rotation[:2, :2] @ self.zmp_point[side] for side in SIDES}
        axis = pts["left"] - pts["right"]
        alpha = float(np.clip((zmp - pts["right"]) @ axis / (axis @ axis), 0.0, 1.0))
        residual = zmp - (pts["right"] + alpha * axis)
        return {"right": (1.0 - alpha, pts["right"] + residual), "left": (alpha, pts["left"] + residual)}
