"""Whole-body differential inverse kinematics for the Hubo2+: tasks, limits and one QP per step.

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
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
import pink
import pinocchio as pin
import qpsolvers
from pink.limits import ConfigurationLimit, Limit, VelocityLimit
from pink.tasks import ComTask, FrameTask, PostureTask, Task

from lowlevel.joints import HOME_POSTURE
from supervisor.balance import BalanceConfig
from supervisor.requests import GROUPS
from supervisor.robot_model import FEET, RobotModel, polygon_margin, shrink_polygon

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


def _finite_vector(value: object, size: int, what: str) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    if v.shape != (size,):
        raise ValueError(f"{what} must have {size} components, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise ValueError(f"{what} is not finite: {v.tolist()}")
    return v


def _rotation(value: object, what: str) -> np.ndarray:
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


# --- tasks and limits pink lacks ------------------------------------------------------------------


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
        self.target = _finite_vector(position, 3, f"{self.frame} position target")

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
        self.axis = _finite_vector(axis, 3, "gaze axis") / np.linalg.norm(axis)
        self.target: np.ndarray | None = None

    def set_target(self, point: np.ndarray) -> None:
        self.target = _finite_vector(point, 3, "gaze target")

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


class SupportPolygonLimit(Limit):
    """The COM's floor projection stays inside a convex polygon (already shrunk by the margin).

    Edge i (inward normal n_i, offset c_i: inside is n_i . x >= c_i) after the step:
    n_i . (com + J_com dq) >= c_i, i.e. -n_i J_com dq <= n_i . com - c_i.
    """

    def __init__(self, polygon: np.ndarray):
        poly = np.asarray(polygon, dtype=float)
        if poly.ndim != 2 or poly.shape[1] != 2 or len(poly) < 3:
            raise ValueError("the support polygon, shrunk by the COM margin, has vanished: no COM can be kept inside")
        edges = np.roll(poly, -1, axis=0) - poly
        normals = np.stack([-edges[:, 1], edges[:, 0]], axis=1) / np.linalg.norm(edges, axis=1)[:, None]
        self.polygon = poly
        self.normals = normals
        self.offsets = np.einsum("ij,ij->i", normals, poly)

    def compute_qp_inequalities(self, configuration: pink.Configuration, dt: float) -> tuple[np.ndarray, np.ndarray]:
        Jc = pin.jacobianCenterOfMass(configuration.model, configuration.data, configuration.q)
        com = configuration.data.com[0]
        return -self.normals @ Jc[:2], self.normals @ com[:2] - self.offsets


#: pink's joint limits are boxes on dq; handing them to the solver as bounds, not as 4 x nv rows
#: of G, is what keeps the step's QP small (daqp treats bounds apart from general constraints).
_BOX_LIMITS = (ConfigurationLimit, VelocityLimit)


def solve(
    configuration: pink.Configuration,
    tasks: Sequence[Task],
    dt: float,
    limits: Sequence[Limit] = (),
    constraints: Sequence[Task] = (),
    *,
    damping: float = 1e-6,
    solver: str = DEFAULT_SOLVER,
) -> np.ndarray:
    """One differential IK step: the velocity (tangent, per second) that best serves `tasks` for `dt`
    under `limits` (inequalities) and `constraints` (tasks held exactly). Raises IKError if none exists.

    The QP is pink's (the same objective, limits and equalities as `pink.solve_ik`), with its box
    limits passed as bounds.
    """
    if not (dt > 0 and math.isfinite(dt)):
        raise ValueError(f"dt must be a positive number of seconds, got {dt!r}")
    nv = configuration.model.nv
    H = damping * np.eye(nv)
    c = np.zeros(nv)
    for task in tasks:
        Ht, ct = task.compute_qp_objective(configuration)
        H += Ht
        c += ct
    lb, ub = np.full(nv, -np.inf), np.full(nv, np.inf)
    G_rows, h_rows = [], []
    for limit in limits:
        got = limit.compute_qp_inequalities(configuration, dt)
        if got is None:
            continue
        G, h = got
        if isinstance(limit, _BOX_LIMITS):
            k = len(limit.indices)
            ub[limit.indices] = np.minimum(ub[limit.indices], h[:k])
            lb[limit.indices] = np.maximum(lb[limit.indices], -h[k:])
        else:
            G_rows.append(G)
            h_rows.append(h)
    A = b = None
    if constraints:
        A = np.vstack([t.compute_jacobian(configuration) for t in constraints])
        b = np.concatenate([-t.gain * t.compute_error(configuration) for t in constraints])
    problem = qpsolvers.Problem(
        H, c, np.vstack(G_rows) if G_rows else None, np.concatenate(h_rows) if h_rows else None, A, b, lb, ub
    )
    result = qpsolvers.solve_problem(problem, solver=solver)
    if not result.found or result.x is None:
        raise IKError("the IK step has no solution: the limits and the held frames contradict each other")
    if not np.all(np.isfinite(result.x)):
        raise IKError("the IK step is not finite")
    return result.x / dt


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
        p = _finite_vector(position, 3, f"{frame} position target")
        r = None if rotation is None else _rotation(rotation, f"{frame} rotation target")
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
        target = _finite_vector(xy, 2, "COM target")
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
