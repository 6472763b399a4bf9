"""The supervisor's torque guarantee: joint torques of a commanded motion, and how much to slow it.

`TorqueGuard.torques` computes, by floating-base inverse dynamics, the motor torques a reference
(q, v, a) needs while the given feet carry the robot; `TorqueGuard.time_scale_for` finds how much
slower a sampled motion must be played for every sample to stay under margin x tau_max, and
refuses (`TorqueRefusal`) a motion whose static posture alone over-torques a motor. The thesis
lost 10 % of its throws to over-torque: a reference the supervisor sends must never need more
than its motors give.

It computes and judges, never commands: it writes no channel, holds no state between calls other
than scratch buffers, and must not import MuJoCo or sim_worlds (the model is Pinocchio's, read from
the same MJCF). It does not check that the contact wrenches are physically available (unilateral
contact, friction cone, centre of pressure inside the sole): that is the balance guard's job.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from supervisor.robot_model import FEET, RobotModel

#: Torques must stay below this fraction of each motor's rating. The 10 % headroom covers what the
#: check cannot see: the primitive model's masses and inertias against the real links, friction and
#: gear losses the model has no term for, the contact split between two feet (not unique: the
#: minimum-norm split below is one choice, the real one depends on the floor and the soles), torque
#: peaks between the 5 ms samples, and the ankle balance controller's offsets added on top of the
#: references after this check.
DEFAULT_MARGIN = 0.9

#: Length (m) that weights a contact moment against a contact force in the minimum-norm split:
#: a moment of L N m costs as much as a force of 1 N. About the soles' half-length, so moving a
#: foot's centre of pressure to the edge of its sole costs as much as the force that causes it.
MOMENT_SCALE_M = 0.1

#: A time scale on the torque limit exactly is shrunk by this fraction so that round-off cannot
#: put the re-evaluated torque a hair above the limit.
_SCALE_SHRINK = 1e-6

_QUAT_NORM_TOL = 1e-6


@dataclass(frozen=True)
class TorqueReport:
    """Motor torques of one reference and the worst motor's share of its rating.

    `max_ratio` is |tau| / tau_max of the motor `joint`; `torques` holds every motor's torque
    (N m, Hubo-Ach names, a finger's knuckles summed). `base_balanced` is False when no foot is in
    contact: nothing supplies the base's wrench (the robot is falling or in flight), and the joint
    torques are those of the motion with the base's acceleration as given. `contact_wrenches`
    maps each foot in contact to the wrench the floor applies at its sole frame: force (N) then
    moment (N m) about the frame's origin, both in world axes.
    """

    max_ratio: float
    joint: str
    torques: dict[str, float]
    base_balanced: bool = True
    contact_wrenches: dict[str, tuple[float, ...]] = field(default_factory=dict)
    margin: float = DEFAULT_MARGIN

    @property
    def within_limits(self) -> bool:
        return self.max_ratio <= self.margin


class TorqueRefusal(Exception):
    """A motion that over-torques a motor even played infinitely slowly: gravity alone is too much.

    `report` holds the static torques (v = 0, a = 0) of the offending sample, `sample` its index.
    """

    def __init__(self, report: TorqueReport, sample: int, tau_max: float):
        self.report = report
        self.sample = sample
        super().__init__(
            f"torque limit: {report.joint} needs {report.max_ratio:.0%} of its {tau_max:g} N m rating "
            f"to hold sample {sample} static (limit {report.margin:.0%}); slowing the motion cannot help"
        )


class TorqueGuard:
    """Floating-base inverse dynamics of the Hubo2+ under its motors' torque ratings.

    tau = RNEA(q, v, a) - J_c^T f: the feet in contact supply the wrenches f that make the six
    unactuated base rows zero; f is the weighted minimum-norm solution (cost |force|^2 +
    |moment / MOMENT_SCALE_M|^2 per foot), which leaves no internal squeeze between the feet.
    The base's velocity and acceleration in v and a must be the ones the contacts allow (zero for
    a motion with the feet planted and the legs still).
    """

    def __init__(self, robot: RobotModel, margin: float = DEFAULT_MARGIN, moment_scale_m: float = MOMENT_SCALE_M):
        if not (isinstance(margin, (int, float)) and 0.0 < margin <= 1.0):
            raise ValueError(f"margin must lie in (0, 1], got {margin!r}")
        if not (isinstance(moment_scale_m, (int, float)) and np.isfinite(moment_scale_m) and moment_scale_m > 0):
            raise ValueError(f"moment_scale_m must be a positive length, got {moment_scale_m!r}")
        model = robot.model
        if model.joints[1].shortname() != "JointModelFreeFlyer":
            raise ValueError("the robot model's first joint must be its free-flying base")
        self.robot = robot
        self.margin = float(margin)
        self._model = model
        # Its own Data: the guard runs every cycle and must not disturb the shared model's state.
        self._data = model.createData()
        self._names = tuple(robot.joints)
        self._tau_max = np.array([j.tau_max for j in robot.joints.values()])
        self._limit = self.margin * self._tau_max
        # Motor torques = S tau: a finger's one motor drives its coupled knuckles.
        self._selection = np.zeros((len(self._names), model.nv))
        for row, info in enumerate(robot.joints.values()):
            self._selection[row, list(info.v_indices)] = 1.0
        self._damping = np.asarray(model.damping, dtype=float).copy()
        self._foot_ids = {foot: robot.frame_id(foot) for foot in FEET}
        w_inv = np.diag([1.0, 1.0, 1.0] + [moment_scale_m**2] * 3)
        self._w_inv = {n: np.kron(np.eye(n), w_inv) for n in range(1, len(FEET) + 1)}

    # --- one reference ----------------------------------------------------------------------------

    def torques(self, q: np.ndarray, v: np.ndarray, a: np.ndarray, feet_in_contact: tuple[str, ...]) -> TorqueReport:
        """Motor torques for the reference (q, v, a) with `feet_in_contact` carrying the robot.

        Bad input (wrong shape, NaN or inf, a non-unit base quaternion, an unknown or repeated
        foot) raises ValueError naming it.
        """
        q, v, a = self._state(q, v, a)
        feet = _feet(feet_in_contact)
        motor_tau, wrenches = self._motor_torques(q, v, a, feet)
        return self._report(motor_tau, bool(feet), wrenches)

    def _motor_torques(
        self, q: np.ndarray, v: np.ndarray, a: np.ndarray, feet: tuple[str, ...]
    ) -> tuple[np.ndarray, dict[str, tuple[float, ...]]]:
        tau = pin.rnea(self._model, self._data, q, v, a) + self._damping * v
        wrenches: dict[str, tuple[float, ...]] = {}
        if feet:
            jac, gain = self._contacts(q, feet)
            f = gain @ tau[:6]
            tau = tau - jac.T @ f
            wrenches = {foot: tuple(w) for foot, w in zip(feet, f.reshape(-1, 6).tolist(), strict=True)}
        return self._selection @ tau, wrenches

    # --- a posture held at rest, under any tilt ---------------------------------------------------

    def gravity_map(self, q: np.ndarray, feet_in_contact: tuple[str, ...]) -> np.ndarray:
        """(motors x 3) M with the motor torques holding q's joints at rest = M @ g_base.

        g_base is gravity in the base frame. At rest the torques are the gravity terms through the
        contact split, linear in gravity; the split's weights treat every force direction alike and
        every moment direction alike, so turning the whole robot turns its contact wrenches with it
        and leaves the motor torques a function of the joints and g_base alone. Three base
        orientations with independent g_base give M; `static_ratio` then judges any tilt exactly.
        """
        q = np.array(self._state(q, np.zeros(self._model.nv), np.zeros(self._model.nv))[0])
        rest = np.zeros(self._model.nv)
        gravity = np.asarray(self._model.gravity.linear, dtype=float)
        columns, directions = [], []
        for rotation in (np.eye(3), pin.utils.rotate("x", np.pi / 2), pin.utils.rotate("y", np.pi / 2)):
            q[3:7] = pin.Quaternion(rotation).coeffs()
            columns.append(self._motor_torques(q, rest, rest, _feet(feet_in_contact))[0])
            directions.append(rotation.T @ gravity)
        return np.column_stack(columns) @ np.linalg.inv(np.column_stack(directions))

    def static_ratio(self, gravity_map: np.ndarray, base_rotation: np.ndarray) -> tuple[float, str]:
        """`max_ratio` and `joint` of `torques` for the posture of `gravity_map` held at rest, its
        base turned by `base_rotation` (world from base), without building the report."""
        g_base = np.asarray(base_rotation, dtype=float).T @ np.asarray(self._model.gravity.linear, dtype=float)
        ratios = np.abs(gravity_map @ g_base) / self._tau_max
        worst = int(np.argmax(ratios))
        return float(ratios[worst]), self._names[worst]

    # --- a sampled motion -------------------------------------------------------------------------

    def time_scale_for(
        self,
        segment_q: np.ndarray,
        segment_v: np.ndarray,
        segment_a: np.ndarray,
        feet: tuple[str, ...] | Sequence[tuple[str, ...]],
    ) -> float:
        """Largest s in (0, 1] such that the motion played 1/s times slower stays under the limit.

        The samples (N x nq, N x nv, N x nv) keep their postures; slowed by s, v -> s v and
        a -> s^2 a, so each motor torque is tau(s) = A s^2 + B s + G (A: inertia and velocity
        products, B: joint damping, G: gravity, all through the contact split) and the scale is
        where the first |tau(s)| meets margin x tau_max, solved in closed form. The returned s
        keeps the whole range (0, s] safe, so the supervisor may combine it with other guards'
        scales by taking the smallest. `feet` is one tuple for the whole segment or one per
        sample. 1.0 when the motion is already safe; TorqueRefusal when a sample's static
        posture alone (s -> 0) reaches the limit. Bad input raises ValueError naming it.
        """
        qs, vs, accs = self._segment(segment_q, segment_v, segment_a)
        per_sample = _feet_per_sample(feet, len(qs))
        n_motors = len(self._names)
        quad = np.empty((len(qs), n_motors))
        lin = np.empty_like(quad)
        const = np.empty_like(quad)
        model, data = self._model, self._data
        for k, (q, v, acc) in enumerate(zip(qs, vs, accs, strict=True)):
            gravity = pin.computeGeneralizedGravity(model, data, q).copy()
            inertial = pin.rnea(model, data, q, v, acc) - gravity
            damping = self._damping * v
            parts = np.stack([inertial, damping, gravity])  # 3 x nv, one row per power of s
            if per_sample[k]:
                jac, gain = self._contacts(q, per_sample[k])
                parts = parts - (parts[:, :6] @ gain.T) @ jac
            motors = parts @ self._selection.T
            quad[k], lin[k], const[k] = motors

        static = np.abs(const) / self._tau_max
        worst = np.unravel_index(int(np.argmax(static)), static.shape)
        # At the limit already (not only beyond it): the roots below need |G| strictly inside.
        if static[worst] >= self.margin:
            k = int(worst[0])
            rest = np.zeros(model.nv)
            report = self.torques(qs[k], rest, rest, per_sample[k])
            raise TorqueRefusal(report, k, float(self._tau_max[worst[1]]))

        limit = self._limit
        s = min(_first_root_in_unit(quad, lin, const - limit), _first_root_in_unit(quad, lin, const + limit))
        return 1.0 if s >= 1.0 else s * (1.0 - _SCALE_SHRINK)

    # --- internals --------------------------------------------------------------------------------

    def _contacts(self, q: np.ndarray, feet: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
        """Stacked foot Jacobians J (6k x nv) and the gain K (6k x 6) with f = K tau_base.

        J_b^T f = tau_base has 6 equations in 6k unknowns; the weighted minimum-norm solution is
        f = W^-1 J_b (J_b^T W^-1 J_b)^-1 tau_base. J_b (the base columns) of one foot is an
        invertible adjoint, so the 6 x 6 system is never singular.
        """
        model, data = self._model, self._data
        pin.computeJointJacobians(model, data, q)
        jac = np.vstack([pin.getFrameJacobian(model, data, self._foot_ids[f], pin.LOCAL_WORLD_ALIGNED) for f in feet])
        base_t = jac[:, :6].T  # 6 x 6k
        w_at = self._w_inv[len(feet)] @ base_t.T
        gain = w_at @ np.linalg.inv(base_t @ w_at)
        return jac, gain

    def _report(self, motor_tau: np.ndarray, balanced: bool, wrenches: dict[str, tuple[float, ...]]) -> TorqueReport:
        ratios = np.abs(motor_tau) / self._tau_max
        worst = int(np.argmax(ratios))
        return TorqueReport(
            max_ratio=float(ratios[worst]),
            joint=self._names[worst],
            torques=dict(zip(self._names, motor_tau.tolist(), strict=True)),
            base_balanced=balanced,
            contact_wrenches=wrenches,
            margin=self.margin,
        )

    def _state(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        m = self._model
        q = _finite_array("q", q, (m.nq,))
        _check_quaternion("q", q)
        return q, _finite_array("v", v, (m.nv,)), _finite_array("a", a, (m.nv,))

    def _segment(self, qs: np.ndarray, vs: np.ndarray, accs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        m = self._model
        qs = np.asarray(qs, dtype=float)
        if qs.ndim != 2 or qs.shape[0] == 0:
            raise ValueError(f"segment_q must be N x {m.nq} with N >= 1, got shape {qs.shape}")
        n = qs.shape[0]
        qs = _finite_array("segment_q", qs, (n, m.nq))
        for k, q in enumerate(qs):
            _check_quaternion(f"segment_q[{k}]", q)
        return qs, _finite_array("segment_v", vs, (n, m.nv)), _finite_array("segment_a", accs, (n, m.nv))


def _finite_array(name: str, x: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    try:
        arr = np.asarray(x, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be an array of numbers") from None
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {arr.shape}")
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{name} has a non-finite value at index {tuple(int(i) for i in bad)}")
    return arr


def _check_quaternion(name: str, q: np.ndarray) -> None:
    norm = float(np.linalg.norm(q[3:7]))
    if abs(norm - 1.0) > _QUAT_NORM_TOL:
        raise ValueError(f"{name}: the base quaternion q[3:7] (xyzw) must be unit, its norm is {norm:.9g}")


def _feet(feet: object) -> tuple[str, ...]:
    if isinstance(feet, str) or not isinstance(feet, (tuple, list)):
        raise ValueError(f"feet in contact must be a tuple of foot names from {FEET}, got {feet!r}")
    for foot in feet:
        if foot not in FEET:
            raise ValueError(f"unknown foot {foot!r}; the feet are {FEET}")
    if len(set(feet)) != len(feet):
        raise ValueError(f"a foot is named twice in {tuple(feet)!r}")
    return tuple(feet)


def _feet_per_sample(feet: object, n: int) -> list[tuple[str, ...]]:
    """One tuple of feet for all n samples, or one tuple per sample."""
    if isinstance(feet, (tuple, list)) and feet and all(isinstance(f, (tuple, list)) for f in feet):
        if len(feet) != n:
            raise ValueError(f"feet has {len(feet)} entries for {n} samples")
        return [_feet(f) for f in feet]
    return [_feet(feet)] * n


def _first_root_in_unit(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    """Smallest root in (0, 1] over all the quadratics a s^2 + b s + c (elementwise), else 1.0.

    Each c has the sign the quadratic keeps near s = 0, so its smallest positive root is where it
    first reaches zero. The numerically stable form (-b -+ sqrt(disc)) / 2a = c / q also covers
    a -> 0, where the quadratic is linear and the root is -c / b.
    """
    disc = b * b - 4.0 * a * c
    real = disc >= 0.0
    root_disc = np.sqrt(np.where(real, disc, 0.0))
    q = -0.5 * (b + np.where(b >= 0.0, root_disc, -root_disc))
    with np.errstate(divide="ignore", invalid="ignore"):
        r1, r2 = q / a, c / q  # a = 0 or q = 0 give inf or nan: no root there, filtered below
    roots = np.concatenate([r1[real], r2[real]])
    roots = roots[np.isfinite(roots) & (roots > 0.0) & (roots <= 1.0)]
    return float(roots.min()) if roots.size else 1.0
