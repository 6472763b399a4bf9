"""Whole-body differential inverse kinematics for the Hubo2+: tasks, limits and one QP per step.

The parts, as pink lays them out: `motion.ik_model` (the model, its frame, the result),
`motion.ik_tasks` (the tasks pink lacks), `motion.ik_limits` (the COM over the support polygon),
`motion.ik_solve` (one QP step); this module holds `WholeBodyIK`, which sets the goals and iterates,
and names the parts' public types for its callers.

What it is for: turning Cartesian goals (a hand's pose or position, the feet held where they
stand, the centre of mass kept over the support polygon, a posture to stay near, a point for the
head camera to look at) into joint targets by Hubo-Ach name, grouped as the supervisor's joint
groups. What it must not do: command anything. It never writes hubo-ref nor sends a request; the
caller sends the targets through a `SupervisorClient`, and the supervisor still judges them.

Formulation: each step is the QP of pink (Pinocchio-based, maintained; solved by daqp)

    min_dq  sum_i || J_i dq + e_i ||^2_{W_i} + damping ||dq||^2
    s.t.    q_min <= q + dq <= q_max,  |dq| <= v_max dt,  COM + J_com dq inside the shrunk polygon,
            J_foot dq = -e_foot  (feet in contact do not move).

A QP rather than damped least squares because the guarantees here are inequalities and
equalities that must hold at every step, not weights: DLS can only clip joints after the fact,
which undoes the task it just solved and lets the COM slide over the sole's edge, and it trades
the feet against the hand. With pink the step stays inside the 1 ms budget (0.35-0.6 ms on the
34-DOF model, on a busy 2-core machine) and the tasks are small classes in pink's (and mink's) mould.

The IK's model is the robot's with every joint it does not move locked (pin.buildReducedModel):
the fingers always (a finger is three coupled knuckles on one motor), and whatever joint groups
are left out. Its world is the robot frame: x forward, z up, the origin on the floor under the
pelvis, the pelvis upright at the height that puts the feet (their mean) on the floor z = 0; the
sparse reachable map uses the same frame.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import pink
import pinocchio as pin
from pink.limits import Limit
from pink.tasks import ComTask, FrameTask, Task

from lowlevel.joints import HOME_POSTURE
from motion.ik_limits import SupportPolygonLimit
from motion.ik_model import (
    DEFAULT_COM_MARGIN_M,
    DEFAULT_DT_S,
    DEFAULT_POSTURE_COST,
    DEFAULT_SOLVER,
    HAND_FRAMES,
    WHOLE_BODY_GROUPS,
    IKError,
    IKModel,
    IKResult,
    checked_rotation,
    finite_vector,
    joints_of_groups,
    robot_frame_configuration,
    standing_base_height,
)
from motion.ik_solve import solve
from motion.ik_tasks import GazeTask, JointPostureTask, PositionTask
from supervisor.robot_model import FEET, RobotModel, polygon_margin, shrink_polygon

__all__ = [
    "DEFAULT_COM_MARGIN_M",
    "GazeTask",
    "HAND_FRAMES",
    "IKError",
    "IKModel",
    "IKResult",
    "JointPostureTask",
    "PositionTask",
    "SupportPolygonLimit",
    "WHOLE_BODY_GROUPS",
    "WholeBodyIK",
    "joints_of_groups",
    "robot_frame_configuration",
    "solve",
    "standing_base_height",
]


@dataclass
class _FrameGoal:
    task: Task
    position: np.ndarray
    rotation: np.ndarray | None
    position_cost: float
    orientation_cost: float


@dataclass
class _Goals:
    frames: dict[str, _FrameGoal] = field(default_factory=dict)
    gaze: GazeTask | None = None
    com: ComTask | None = None


class WholeBodyIK:
    """Hands (or any frame) to targets with the feet held, the COM over the support polygon, the
    joints within position and velocity limits, the head looking where asked.

    Usage: `reset(posture)` from the robot's current joints, set targets, then `reach()` (iterate
    to convergence) or `step()` once per control tick; the result's `group_targets()` go to the
    supervisor. With `floating_base=False` only the chosen groups move, the rest of the body is
    fixed in the robot frame (an arm alone: no feet and no COM limit, since nothing else moves).
    """

    def __init__(
        self,
        robot: RobotModel,
        groups: Sequence[str] = WHOLE_BODY_GROUPS,
        *,
        floating_base: bool = True,
        dt: float = DEFAULT_DT_S,
        com_margin_m: float = DEFAULT_COM_MARGIN_M,
        posture_cost: float = DEFAULT_POSTURE_COST,
        damping: float = 1e-6,
        solver: str = DEFAULT_SOLVER,
    ):
        self.robot = robot
        self.groups = tuple(groups)
        self.joint_names = joints_of_groups(self.groups)
        if floating_base and "legs" not in self.groups:
            raise ValueError("a floating-base IK needs the legs: they are what carries the pelvis")
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
        if not (com_margin_m >= 0 and math.isfinite(com_margin_m)):
            raise ValueError(f"com_margin_m must be a finite, non-negative distance, got {com_margin_m!r}")
        self.floating_base = floating_base
        self.dt = dt
        self.com_margin_m = com_margin_m
        self.damping = damping
        self.solver = solver
        self._posture_cost = posture_cost
        self._ik_model: IKModel | None = None
        self._goals = _Goals()
        self._support_cache: tuple[object, np.ndarray, SupportPolygonLimit] | None = None
        self.reset(HOME_POSTURE)

    # --- state -----------------------------------------------------------------------------------

    def reset(self, posture: Mapping[str, float], feet_in_contact: Sequence[str] = FEET) -> None:
        """Start from `posture` (the robot's current joints by name): the feet in contact are held
        where this posture puts them, and the support polygon is theirs. Targets are kept, except
        a target on a foot now in contact (a held foot does not go anywhere)."""
        bad = [k for k, v in posture.items() if k not in self.robot.joints or not math.isfinite(v)]
        if bad:
            raise ValueError(f"posture: unknown or non-finite joints {bad}")
        unknown_feet = [f for f in feet_in_contact if f not in FEET]
        if unknown_feet:
            raise ValueError(f"unknown feet {unknown_feet}; feet: {', '.join(FEET)}")
        locked = {**HOME_POSTURE, **{k: v for k, v in posture.items() if k not in self.joint_names}}
        if self._ik_model is None or self._ik_model.locked != locked:
            self._ik_model = IKModel(self.robot, self.joint_names, locked, self.floating_base)
            self._rebuild_goals()
        m = self._ik_model
        q = m.configuration(posture)
        self.configuration = pink.Configuration(m.model, m.data, q, copy_data=False)
        self._limits: list[Limit] = list(m.box_limits)
        self._contacts: list[FrameTask] = []
        self.support_polygon = np.zeros((0, 2))
        if self.floating_base:
            for foot in feet_in_contact:
                self._goals.frames.pop(foot, None)
                t = FrameTask(foot, position_cost=1.0, orientation_cost=1.0)
                t.set_target_from_configuration(self.configuration)
                self._contacts.append(t)
            if feet_in_contact:
                self.support_polygon, limit = self._support(q, tuple(feet_in_contact))
                self._limits.append(limit)
        self._posture = JointPostureTask(cost=self._posture_cost)
        self._posture.set_target(q)
        self.iterations = 0

    def _support(self, q: np.ndarray, feet: tuple[str, ...]) -> tuple[np.ndarray, SupportPolygonLimit]:
        """The feet's polygon and its COM limit, kept while the feet stay put (two hulls cost more
        than the rest of a reset, and a skill resets from much the same stance every time)."""
        key = (
            feet,
            tuple(
                np.round(
                    np.concatenate(
                        [self.configuration.get_transform_frame_to_world(f).homogeneous.ravel() for f in feet]
                    ),
                    9,
                )
            ),
        )
        if self._support_cache is None or self._support_cache[0] != key:
            polygon = self.robot.support_polygon(self._ik_model.full_configuration(q), feet)
            self._support_cache = (key, polygon, SupportPolygonLimit(shrink_polygon(polygon, self.com_margin_m)))
        return self._support_cache[1], self._support_cache[2]

    def _rebuild_goals(self) -> None:
        """Goals survive a model rebuild (the frames and their targets do not depend on it)."""
        old = self._goals
        self._goals = _Goals()
        for frame, g in old.frames.items():
            self._set_frame_goal(frame, g.position, g.rotation, g.position_cost, g.orientation_cost)
        if old.gaze is not None:
            self.set_gaze_target(old.gaze.target, old.gaze.cost)

    @property
    def q(self) -> np.ndarray:
        """The robot model's full configuration at the IK's current state."""
        return self._ik_model.full_configuration(self.configuration.q)

    @property
    def joints(self) -> dict[str, float]:
        return self._ik_model.joint_values(self.configuration.q)

    @property
    def model(self) -> IKModel:
        return self._ik_model

    # --- targets ---------------------------------------------------------------------------------

    def _set_frame_goal(
        self,
        frame: str,
        position: np.ndarray,
        rotation: np.ndarray | None,
        position_cost: float,
        orientation_cost: float,
    ) -> None:
        self._ik_model.frame_id(frame)
        if rotation is None:
            task: Task = PositionTask(frame, cost=position_cost)
            task.set_target(position)
        else:
            task = FrameTask(frame, position_cost=position_cost, orientation_cost=orientation_cost)
            task.set_target(pin.SE3(rotation, position))
        self._goals.frames[frame] = _FrameGoal(task, position, rotation, position_cost, orientation_cost)

    def set_frame_target(
        self,
        frame: str,
        position: np.ndarray,
        rotation: np.ndarray | None = None,
        *,
        position_cost: float = 1.0,
        orientation_cost: float = 0.5,
    ) -> None:
        """A frame's origin to `position` (robot frame, m), and its axes to `rotation` when given."""
        if frame in (t.frame for t in self._contacts):
            raise ValueError(f"{frame} is held in contact; reset with it out of contact to move it")
        p = finite_vector(position, 3, f"{frame} position target")
        r = None if rotation is None else checked_rotation(rotation, f"{frame} rotation target")
        for name, c in (("position_cost", position_cost), ("orientation_cost", orientation_cost)):
            if not (c >= 0 and math.isfinite(c)):
                raise ValueError(f"{name} must be a finite, non-negative weight, got {c!r}")
        self._set_frame_goal(frame, p, r, float(position_cost), float(orientation_cost))

    def set_hand_target(
        self,
        hand: str,
        position: np.ndarray,
        rotation: np.ndarray | None = None,
        *,
        frame: str | None = None,
        position_cost: float = 1.0,
        orientation_cost: float = 0.5,
    ) -> None:
        """The right or left hand's frame (the palm by default; e.g. "rightGrasp") to a target."""
        if hand not in HAND_FRAMES:
            raise ValueError(f"unknown hand {hand!r}; hands: {', '.join(HAND_FRAMES)}")
        self.set_frame_target(
            frame or HAND_FRAMES[hand],
            position,
            rotation,
            position_cost=position_cost,
            orientation_cost=orientation_cost,
        )

    def clear_frame_target(self, frame: str) -> None:
        self._goals.frames.pop(frame, None)

    def set_gaze_target(self, point: np.ndarray | None, cost: float = 0.1) -> None:
        """Turn the head camera towards `point` (robot frame), or stop caring where it looks (None)."""
        if point is None:
            self._goals.gaze = None
            return
        task = GazeTask(cost=cost)
        task.set_target(point)
        self._goals.gaze = task

    def set_com_target(self, xy: np.ndarray | None, cost: float = 1.0) -> None:
        """Pull the COM's floor projection towards `xy` (robot frame; the polygon limit holds
        regardless); `reach` then also waits for the COM to be within its position tolerance."""
        if xy is None:
            self._goals.com = None
            return
        if not self.floating_base:
            raise ValueError("a fixed-base IK cannot move the COM over the feet")
        target = finite_vector(xy, 2, "COM target")
        task = ComTask(cost=np.array([cost, cost, 0.0]))
        task.set_target(np.array([target[0], target[1], 0.0]))
        self._goals.com = task

    # --- solving ---------------------------------------------------------------------------------

    def tasks(self) -> list[Task]:
        out: list[Task] = [g.task for g in self._goals.frames.values()]
        if self._goals.gaze is not None:
            out.append(self._goals.gaze)
        if self._goals.com is not None:
            out.append(self._goals.com)
        out.append(self._posture)
        return out

    def step(self) -> np.ndarray:
        """One QP and its integration over dt; returns the velocity (the IK model's tangent)."""
        v = solve(
            self.configuration,
            self.tasks(),
            self.dt,
            self._limits,
            self._contacts,
            damping=self.damping,
            solver=self.solver,
        )
        self.configuration.integrate_inplace(v, self.dt)
        self.iterations += 1
        return v

    def errors(self) -> tuple[float, float]:
        """Worst position error (m) and orientation error (rad) over the frame targets."""
        pos, rot = 0.0, 0.0
        for frame, g in self._goals.frames.items():
            oMf = self.configuration.get_transform_frame_to_world(frame)
            pos = max(pos, float(np.linalg.norm(oMf.translation - g.position)))
            if g.rotation is not None:
                rot = max(rot, float(np.linalg.norm(pin.log3(g.rotation.T @ oMf.rotation))))
        return pos, rot

    def result(self, tolerance_m: float = 1e-3, tolerance_rad: float = 1e-2) -> IKResult:
        """The IK's current state as a result, converged by these tolerances (m, rad)."""
        pos, rot = self.errors()
        q_full = self.q
        com_margin = math.nan
        if len(self.support_polygon) >= 3:
            com_margin = polygon_margin(self.support_polygon, self.robot.com(q_full))
        feet = self._feet_error() if self._contacts else math.nan
        gaze = math.nan if self._goals.gaze is None else self._goals.gaze.angle(self.configuration)
        return IKResult(
            self.joints,
            q_full,
            self._converged(tolerance_m, tolerance_rad),
            self.iterations,
            pos,
            rot,
            gaze,
            com_margin,
            feet,
        )

    def _converged(self, tolerance_m: float, tolerance_rad: float) -> bool:
        """Every frame target and the COM target within tolerance, and the held feet within it of
        where they were (large steps drift them by their second-order error); with no frame or
        COM target, the gaze within tolerance_rad."""
        if not self._goals.frames and self._goals.com is None:
            return self._goals.gaze is not None and self._goals.gaze.angle(self.configuration) <= tolerance_rad
        pos, rot = self.errors()
        if self._goals.com is not None:
            pos = max(pos, float(np.linalg.norm(self._goals.com.compute_error(self.configuration)[:2])))
        return pos <= tolerance_m and rot <= tolerance_rad and self._feet_error() <= tolerance_m

    def _feet_error(self) -> float:
        return max(
            (float(np.linalg.norm(t.compute_error(self.configuration)[:3])) for t in self._contacts), default=0.0
        )

    def reach(self, tolerance_m: float = 1e-3, tolerance_rad: float = 1e-2, max_iterations: int = 200) -> IKResult:
        """Step until the targets are within tolerance (position m, orientation rad) or max_iterations."""
        if not self._goals.frames and self._goals.gaze is None and self._goals.com is None:
            raise ValueError("no target set: nothing to reach")
        if max_iterations < 1:
            raise ValueError(f"max_iterations must be at least 1, got {max_iterations}")
        start = self.iterations
        for _ in range(max_iterations):
            if self._converged(tolerance_m, tolerance_rad):
                break
            self.step()
        return replace(self.result(tolerance_m, tolerance_rad), iterations=self.iterations - start)
