"""The balance guarantees: COM over the support polygon, ZMP inside it, capture point inside it.

`BalanceGuard.check` judges a whole-body motion sample (q, v, a) of the model against the support
polygon of the feet in contact, each criterion against the polygon shrunk by its own margin:
- static: the centre of mass projected on the floor (a posture the robot can hold at rest);
- dynamic: the zero-moment point the motion needs, from the centroidal dynamics (the rate of the
  total linear and angular momentum, Pinocchio's `computeCentroidalMomentumTimeVariation`);
- capture point: where the linear inverted pendulum would have to put its ZMP to come to rest,
  xi = c + c_dot / omega, omega = sqrt(g / h) (h: COM height above the soles).
`measured_zmp` is the centre of pressure the foot force/torque sensors read, for comparison with
the model's. `refusal` turns a failed report into the reason a request is refused.

It judges, never commands: it writes no channel and changes no reference, keeps no state between
calls, and must not import MuJoCo or sim_worlds (the model is Pinocchio's, read from the MJCF).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from supervisor.robot_model import FEET, RobotModel, inward_lines, polygon_margin, shrink_polygon

GRAVITY_M_S2 = 9.81

#: Below this vertical contact force (N) the motion asks the floor to pull: no ZMP exists.
_MIN_NORMAL_FORCE_N = 1e-6


@dataclass(frozen=True)
class BalanceConfig:
    """Margins (m) by which each criterion's support polygon is shrunk, and the contact threshold.

    static_margin_m: the COM projection must stay this far inside the soles' hull. It covers what
      the model cannot see at rest: the primitive model's COM against the real robot's (link masses
      and cables, a few mm), the servos' give under load (40 N on the torso for 0.1 s tilts the
      standing robot 0.014 rad: 7 mm of COM, 0.51 m above the ankles) and the soles' edges, where
      the foot starts to roll, so that a posture judged holdable leaves the ankle balance
      controller room to act.
    zmp_margin_m: the model ZMP of a motion must stay this far inside. Smaller than the static
      margin because the ZMP is a transient (it sits at the edge only for the instants of peak
      acceleration) and the static margin already bounds where the motion starts and ends; 1 cm
      keeps the centre of pressure off the sole's edge, where the foot starts to roll.
    capture_margin_m: the capture point must stay this far inside. The robot stops by putting its
      ZMP on the capture point, and that ZMP is held to the ZMP margin, hence the same figure.
    contact_force_n: a foot carries the robot when its FT sensor reads at least this normal force:
      about 8 % of the robot's weight (380 N on the sensors), well above the sensor noise (0.5 N)
      and the swing foot's own weight on its sensor, well below a stance foot's share.
    """

    static_margin_m: float = 0.02
    zmp_margin_m: float = 0.01
    capture_margin_m: float = 0.01
    contact_force_n: float = 30.0

    def __post_init__(self) -> None:
        for name in ("static_margin_m", "zmp_margin_m", "capture_margin_m", "contact_force_n"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"BalanceConfig.{name} must be a finite, non-negative number, got {value!r}")


@dataclass(frozen=True)
class BalanceReport:
    """One motion sample judged: the support, and each criterion's point and signed margin (m).

    A margin is the signed distance from the point to the edge of the support polygon shrunk by
    that criterion's margin: positive inside, negative outside (by how much). With no foot in
    contact, or a motion that needs the floor to pull (no ZMP), the margins are -inf.
    """

    feet_in_contact: tuple[str, ...]
    support_polygon: np.ndarray  # (n, 2) world x-y, counter-clockwise; (0, 2) with no support
    com_xy: np.ndarray
    com_margin_m: float
    zmp_xy: np.ndarray | None  # None when the motion needs a pulling contact
    zmp_margin_m: float
    capture_point_xy: np.ndarray
    capture_margin_m: float

    @property
    def balanced(self) -> bool:
        return min(self.com_margin_m, self.zmp_margin_m, self.capture_margin_m) >= 0.0


def signed_distance(polygon: np.ndarray, point: np.ndarray) -> float:
    """Distance from `point` to the edge of a CCW convex polygon: positive inside, negative outside.

    Outside, it is the Euclidean distance to the nearest edge (how far the point must move to get
    back in), not the half-plane distance, which understates it near a corner. An empty polygon
    (a support shrunk away) is -inf everywhere.
    """
    if len(polygon) < 3:
        return -math.inf
    p = np.asarray(point, dtype=float)[:2]
    inside = polygon_margin(polygon, p)
    if inside >= 0.0:
        return inside
    nearest = math.inf
    for a, b in zip(polygon, np.roll(polygon, -1, axis=0), strict=True):
        edge = b - a
        t = min(1.0, max(0.0, float(edge @ (p - a)) / float(edge @ edge)))
        nearest = min(nearest, float(np.linalg.norm(p - (a + t * edge))))
    return -nearest


def _shrunk_distances(polygon: np.ndarray, margins: Sequence[float], points: list[np.ndarray]) -> list[float]:
    """`signed_distance(shrink_polygon(polygon, margin), point)` for each point and its margin.

    While every edge of the polygon keeps some length when all are moved in by the margin, the
    shrunk polygon has the same edges, moved: a point at depth d >= margin inside the polygon is
    at depth d - margin inside the shrunk one, with no shrunk polygon built. An edge moved in by m
    loses m (cot(A/2) + cot(B/2)) of its length, A and B the polygon's angles at its ends. Any
    other case (a point nearer the edge or outside, an edge that vanishes) is computed in full.
    """
    if len(polygon) < 3:
        return [-math.inf] * len(points)
    lines = inward_lines(polygon)
    pts = np.asarray(polygon, dtype=float)[:, :2].tolist()
    lengths = [
        ((bx - ax) ** 2 + (by - ay) ** 2) ** 0.5 for (ax, ay), (bx, by) in zip(pts, pts[1:] + pts[:1], strict=True)
    ]
    # cot(A/2) at each vertex from the unit directions (ny, -nx) of the edges meeting there.
    cot_half = []
    for (n1x, n1y, _), (n2x, n2y, _) in zip(lines[-1:] + lines[:-1], lines, strict=True):
        cross = n1y * -n2x - -n1x * n2y
        cot_half.append((1.0 - (n1y * n2y + n1x * n2x)) / cross if cross > 0.0 else math.inf)
    shrink_per_m = [cot_half[k] + cot_half[(k + 1) % len(lines)] for k in range(len(lines))]
    out = []
    for point, margin in zip(points, margins, strict=False):
        px, py = float(point[0]), float(point[1])
        depth = min([nx * px + ny * py - c for nx, ny, c in lines]) - margin
        edges_kept = all(length - margin * k > 1e-9 for length, k in zip(lengths, shrink_per_m, strict=True))
        out.append(depth if depth >= 0.0 and edges_kept else signed_distance(shrink_polygon(polygon, margin), point))
    return out


def _finite_vector(name: str, value: np.ndarray | Sequence[float], size: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (size,):
        raise ValueError(f"{name} must have shape ({size},), got {arr.shape}")
    if np.isfinite(arr).all():
        return arr
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        raise ValueError(f"{name}[{int(bad[0])}] is {float(arr[bad[0]])!r}: balance needs finite values")
    return arr


def _feet(feet: Iterable[str]) -> tuple[str, ...]:
    names = tuple(feet)
    for foot in names:
        if foot not in FEET:
            raise ValueError(f"unknown foot {foot!r}; the feet are {', '.join(FEET)}")
    if len(set(names)) != len(names):
        raise ValueError(f"a foot is named twice in {names!r}")
    return tuple(f for f in FEET if f in names)


class BalanceGuard:
    """Judges motion samples against the support polygon; one per supervisor, on its RobotModel."""

    def __init__(self, robot: RobotModel, config: BalanceConfig = BalanceConfig()):
        self.robot, self.config = robot, config
        # Its own Pinocchio data, so a check never disturbs the frame placements another user of
        # the shared model has just computed.
        self._data = robot.model.createData()
        self._mass = robot.mass()

    # --- contact ---------------------------------------------------------------------------------

    def feet_in_contact(self, fz_right: float, fz_left: float) -> tuple[str, ...]:
        """The feet whose FT sensor normal force (N, positive when loaded) reaches the threshold."""
        loads = {"rightFoot": fz_right, "leftFoot": fz_left}
        for foot, fz in loads.items():
            if not math.isfinite(fz):
                raise ValueError(f"normal force of {foot} is {fz!r}: balance needs a finite reading")
        return tuple(f for f in FEET if loads[f] >= self.config.contact_force_n)

    # --- the model's criteria --------------------------------------------------------------------

    def check(self, q: np.ndarray, v: np.ndarray, a: np.ndarray, feet: Iterable[str]) -> BalanceReport:
        """Judge the motion sample (q, v, a) (Pinocchio vectors, base included) on the given feet.

        v and a must be the whole body's, base motion included: a standing robot's base moves so that
        its stance feet stay put (`supported_motion` computes that base motion from the joints').
        """
        model = self.robot.model
        q = _finite_vector("q", q, model.nq)
        v = _finite_vector("v", v, model.nv)
        a = _finite_vector("a", a, model.nv)
        support = _feet(feet)
        cfg = self.config
        data = self._data
        # One forward pass: the centroidal dynamics' kinematics give the feet's placements too.
        hdot = pin.computeCentroidalMomentumTimeVariation(model, data, q, v, a)
        com = data.com[0].copy()
        vcom = data.vcom[0].copy()
        pin.updateFramePlacements(model, data)
        polygon = self.robot.placed_support_polygon(support, data)
        if not support:
            inf = -math.inf
            return BalanceReport((), polygon, com[:2], inf, None, inf, com[:2].copy(), inf)
        # The foot frames sit on the sole's underside; the floor is their mean height (the feet are
        # level on flat ground; on uneven ground the ZMP is an approximation anyway).
        floor_z = sum(float(data.oMf[self.robot.frame_id(f)].translation[2]) for f in support) / len(support)
        height = float(com[2] - floor_z)
        if height <= 0.0:
            raise ValueError(f"the centre of mass is {height:.3f} m above the soles: not a standing posture")

        # Contact wrench = rate of momentum minus gravity; its moment about the ZMP p on the floor
        # has no horizontal part: L_dot + (c - p) x f = 0 in x and y, with f = m (c_ddot + g z).
        force = np.asarray(hdot.linear) + np.array([0.0, 0.0, self._mass * GRAVITY_M_S2])
        ldot = np.asarray(hdot.angular)
        zmp: np.ndarray | None = None
        if force[2] > _MIN_NORMAL_FORCE_N:
            zmp = np.array(
                [com[0] - (height * force[0] + ldot[1]) / force[2], com[1] - (height * force[1] - ldot[0]) / force[2]]
            )
        omega = math.sqrt(GRAVITY_M_S2 / height)
        capture = com[:2] + vcom[:2] / omega
        points = [com[:2], capture] if zmp is None else [com[:2], capture, zmp]
        com_m, capture_m, *zmp_m = _shrunk_distances(
            polygon, (cfg.static_margin_m, cfg.capture_margin_m, cfg.zmp_margin_m), points
        )
        return BalanceReport(
            feet_in_contact=support,
            support_polygon=polygon,
            com_xy=com[:2].copy(),
            com_margin_m=com_m,
            zmp_xy=zmp,
            zmp_margin_m=zmp_m[0] if zmp_m else -math.inf,
            capture_point_xy=capture,
            capture_margin_m=capture_m,
        )

    def supported_motion(
        self, q: np.ndarray, v: np.ndarray, a: np.ndarray, feet: Iterable[str]
    ) -> tuple[np.ndarray, np.ndarray]:
        """(v, a) with the base's part replaced by the motion that keeps the stance feet still.

        The joints' velocities and accelerations are kept; the base's six are the least-squares
        solution of J_foot v = 0 and J_foot a + J_foot_dot v = 0 over the feet in contact (exact in
        single support, and in double support when the legs move consistently). With no foot in
        contact the base motion cannot be known and is left as given.
        """
        model = self.robot.model
        q = _finite_vector("q", q, model.nq)
        v = _finite_vector("v", v, model.nv).copy()
        a = _finite_vector("a", a, model.nv).copy()
        support = _feet(feet)
        if not support:
            return v, a
        if not (np.any(v[6:]) or np.any(a[6:])):
            # Joints at rest: the stance feet stay put with the base at rest (the solution below is 0).
            v[:6] = a[:6] = 0.0
            return v, a
        data = self._data
        pin.computeJointJacobians(model, data, q)
        jac = np.vstack([pin.getFrameJacobian(model, data, self.robot.frame_id(f), pin.LOCAL) for f in support])
        base, joints = jac[:, :6], jac[:, 6:]
        # The base columns of a foot's Jacobian are an invertible adjoint: full column rank, so the
        # least-squares solutions are those of the normal equations, one factorisation for both.
        base_pinv = np.linalg.solve(base.T @ base, base.T)
        v[:6] = -base_pinv @ (joints @ v[6:])
        # The feet's spatial acceleration at zero joint-space acceleration: the J_dot v drift term.
        pin.forwardKinematics(model, data, q, v, np.zeros(model.nv))
        drift = np.concatenate(
            [pin.getFrameAcceleration(model, data, self.robot.frame_id(f), pin.LOCAL).vector for f in support]
        )
        a[:6] = -base_pinv @ (joints @ a[6:] + drift)
        return v, a

    # --- the sensors' criterion ------------------------------------------------------------------

    def measured_zmp(self, q: np.ndarray, ft_right: Sequence[float], ft_left: Sequence[float]) -> np.ndarray | None:
        """World x-y centre of pressure from the foot FT sensors (mx, my, fz), or None if unloaded.

        The sensors sit at the foot frames, on the sole's underside, so no shear term enters. Their
        convention (sim_worlds/sensors.py, as hubo-state carries it): fz is positive when the foot
        is loaded, and mx, my are the moments the ankle exerts on the foot, i.e. the floor's moment
        reversed; the sole's centre of pressure is then (my / fz, -mx / fz) in the foot frame. Feet
        below the contact threshold are left out; the two feet's points are averaged by load.
        """
        q = _finite_vector("q", q, self.robot.model.nq)
        readings = {
            "rightFoot": _finite_vector("ft_right", ft_right, 3),
            "leftFoot": _finite_vector("ft_left", ft_left, 3),
        }
        model, data = self.robot.model, self._data
        pin.forwardKinematics(model, data, q)  # the joints' placements; only loaded feet's frames follow
        total, weighted = 0.0, np.zeros(2)
        for foot, (mx, my, fz) in readings.items():
            if fz < self.config.contact_force_n:
                continue
            local = np.array([my / fz, -mx / fz, 0.0])
            weighted += fz * pin.updateFramePlacement(model, data, self.robot.frame_id(foot)).act(local)[:2]
            total += fz
        return weighted / total if total > 0.0 else None

    # --- reasons ---------------------------------------------------------------------------------

    def refusal(self, report: BalanceReport) -> str | None:
        """Why the sample breaks a balance guarantee (every one it breaks), or None if it keeps them."""
        if not report.feet_in_contact:
            return (
                f"no foot in contact (each foot's FT below {self.config.contact_force_n:g} N): "
                f"there is no support polygon to balance on"
            )
        # The support first: a refusal's detail is cut to the answer's 200 bytes, and which feet
        # carried the robot is what tells a user why a motion that looked safe was not.
        reasons = []
        if report.com_margin_m < 0.0:
            reasons.append(
                f"COM {-report.com_margin_m:.3f} m outside the support polygon shrunk by "
                f"{self.config.static_margin_m:g} m"
            )
        if report.zmp_xy is None:
            reasons.append(
                "ZMP undefined: the motion needs the floor to pull the robot down (vertical COM acceleration below -g)"
            )
        elif report.zmp_margin_m < 0.0:
            reasons.append(
                f"ZMP {-report.zmp_margin_m:.3f} m outside the polygon shrunk by {self.config.zmp_margin_m:g} m"
            )
        if report.capture_margin_m < 0.0:
            reasons.append(
                f"capture point {-report.capture_margin_m:.3f} m outside the polygon shrunk by "
                f"{self.config.capture_margin_m:g} m"
            )
        if not reasons:
            return None
        where = "both feet" if len(report.feet_in_contact) == len(FEET) else " and ".join(report.feet_in_contact)
        return f"on {where}: " + "; ".join(reasons)
