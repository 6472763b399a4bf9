"""The robot's kinematic and dynamic model (Pinocchio) and collision geometry (coal), built from the MJCF.

Forward kinematics, Jacobians, centre of mass, inverse dynamics (RNEA) and the support polygon of
the feet in contact. The supervisor owns it; skills may use it read-only. It computes, never
commands, and must not import MuJoCo: it reads the same MJCF file through Pinocchio.

Configuration vectors are Pinocchio's: [x y z qx qy qz qw, joints in tree order]. Joint values
cross the boundary by Hubo-Ach name (`HUBO2PLUS_JOINTS`); a finger name sets its three coupled
knuckles, as its one motor does.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from lowlevel.joints import HUBO2PLUS_JOINTS

FEET = ("rightFoot", "leftFoot")
FINGER_SUFFIXES = ("_k1", "_k2", "_k3")
_CYLINDER_SAMPLES = 12


@dataclass(frozen=True)
class JointInfo:
    """One actuated joint: where it sits in q and v, and its limits from the model."""

    name: str
    q_indices: tuple[int, ...]  # one, or a finger's three knuckles
    v_indices: tuple[int, ...]
    lower: float  # rad
    upper: float  # rad
    vmax: float  # rad/s
    tau_max: float  # N m


def _joint_user_data(mjcf_path: Path) -> dict[str, tuple[float, float]]:
    """(vmax, tau_max) per MJCF joint, from its `user` attribute."""
    out = {}
    for el in ET.parse(mjcf_path).getroot().iter("joint"):
        name, user = el.get("name"), el.get("user")
        if name and user:
            vmax, tau = (float(v) for v in user.split()[:2])
            out[name] = (vmax, tau)
    return out


# Support polygons have a few dozen corners and run several times a cycle: at this size plain
# Python on floats beats numpy's per-call overhead, so points leave numpy once, by `tolist()`.


def hull_indices(points: np.ndarray) -> list[int]:
    """Indices of the counter-clockwise convex hull of 2D points (Andrew's monotone chain);
    repeated points count once and collinear points on an edge are left out."""
    pts = np.asarray(points, dtype=float)[:, :2].tolist()
    order = sorted(range(len(pts)), key=lambda i: (pts[i][0], pts[i][1]))
    unique = [i for k, i in enumerate(order) if k == 0 or pts[i] != pts[order[k - 1]]]
    if len(unique) <= 2:
        return unique

    def half(seq: list[int]) -> list[int]:
        chain: list[int] = []
        for i in seq:
            px, py = pts[i]
            while len(chain) >= 2:
                (ax, ay), (bx, by) = pts[chain[-2]], pts[chain[-1]]
                if (bx - ax) * (py - ay) - (by - ay) * (px - ax) > 0:
                    break
                chain.pop()
            chain.append(i)
        return chain

    return half(unique)[:-1] + half(unique[::-1])[:-1]


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull of 2D points (Andrew's monotone chain), as an (n, 2) array."""
    pts = np.asarray(points, dtype=float)[:, :2]
    return pts[hull_indices(pts)].reshape(-1, 2)


def inward_lines(polygon: np.ndarray) -> list[tuple[float, float, float]]:
    """(nx, ny, c) per edge of a CCW polygon, n the unit inward normal: inside is n . x >= c."""
    pts = np.asarray(polygon, dtype=float)[:, :2].tolist()
    lines = []
    for (ax, ay), (bx, by) in zip(pts, pts[1:] + pts[:1], strict=True):
        ex, ey = bx - ax, by - ay
        norm = (ex * ex + ey * ey) ** 0.5
        nx, ny = -ey / norm, ex / norm
        lines.append((nx, ny, nx * ax + ny * ay))
    return lines


def polygon_margin(polygon: np.ndarray, point: np.ndarray) -> float:
    """Signed distance from `point` to the edge of a CCW convex polygon: positive inside."""
    px, py = float(point[0]), float(point[1])
    return min([nx * px + ny * py - c for nx, ny, c in inward_lines(polygon)])


def shrink_polygon(polygon: np.ndarray, margin: float) -> np.ndarray:
    """The convex polygon moved inward by `margin` on every edge (empty when it vanishes)."""
    lines = [(nx, ny, c + margin) for nx, ny, c in inward_lines(polygon)]
    corners = []
    for k, (nx, ny, c) in enumerate(lines):
        px, py, pc = lines[k - 1]  # each corner is where the previous edge meets this one
        det = px * ny - py * nx
        if abs(det) < 1e-12:
            continue  # parallel edges: no corner (and none that is not NaN)
        x, y = (pc * ny - c * py) / det, (px * c - nx * pc) / det
        # A corner outside any moved edge is cut off.
        if all(x * ax + y * ay >= ac - 1e-9 for ax, ay, ac in lines):
            corners.append((x, y))
    if len(corners) < 3:
        return np.zeros((0, 2))
    # Consecutive edges' corners of a convex polygon are already in order, unless an edge vanished.
    out = np.array(corners)
    return out if len(corners) == len(lines) else convex_hull(out)


class RobotModel:
    """Pinocchio model, data and collision geometry of the Hubo2+; one per process, shared read-only."""

    def __init__(self, mjcf_path: str | Path):
        path = Path(mjcf_path)
        self.mjcf_path = path
        self.model: pin.Model = pin.buildModelFromMJCF(str(path))
        self.data: pin.Data = self.model.createData()
        self.collision_model: pin.GeometryModel = pin.buildGeomFromMJCF(self.model, str(path), pin.COLLISION)
        user = _joint_user_data(path)
        joints = {}
        for name in HUBO2PLUS_JOINTS:
            parts = [name + s for s in FINGER_SUFFIXES] if self.model.existJointName(name + "_k1") else [name]
            ids = [self.model.getJointId(p) for p in parts]
            q_idx = tuple(self.model.joints[i].idx_q for i in ids)
            v_idx = tuple(self.model.joints[i].idx_v for i in ids)
            vmax, tau = user[parts[0]]
            joints[name] = JointInfo(
                name,
                q_idx,
                v_idx,
                float(self.model.lowerPositionLimit[q_idx[0]]),
                float(self.model.upperPositionLimit[q_idx[0]]),
                vmax,
                tau,
            )
        self.joints: dict[str, JointInfo] = joints
        self._frame_ids: dict[str, int] = {}  # the model is fixed: frame lookups by name are cached
        self._sole_outline = {foot: self._sole_points(foot) for foot in FEET}

    # --- configurations ---------------------------------------------------------------------------

    def neutral(self) -> np.ndarray:
        return pin.neutral(self.model)

    def configuration(
        self, joints: Mapping[str, float], base_position=(0.0, 0.0, 0.0), base_quat_xyzw=(0.0, 0.0, 0.0, 1.0)
    ) -> np.ndarray:
        """q from Hubo-Ach joint values (unnamed joints 0) and a base pose."""
        q = self.neutral()
        q[:3] = base_position
        q[3:7] = base_quat_xyzw
        for name, value in joints.items():
            for i in self.joints[name].q_indices:
                q[i] = value
        return q

    def joint_values(self, q: np.ndarray) -> dict[str, float]:
        return {n: float(q[j.q_indices[0]]) for n, j in self.joints.items()}

    # --- kinematics and dynamics ------------------------------------------------------------------

    def frame_id(self, frame: str) -> int:
        fid = self._frame_ids.get(frame)
        if fid is None:
            if not self.model.existFrame(frame):
                raise KeyError(f"no frame {frame!r} in the robot model")
            fid = self._frame_ids[frame] = self.model.getFrameId(frame)
        return fid

    def forward(self, q: np.ndarray) -> None:
        """Update every frame placement for q (call before frame_placement)."""
        pin.framesForwardKinematics(self.model, self.data, q)

    def frame_placement(self, frame: str) -> pin.SE3:
        return self.data.oMf[self.frame_id(frame)]

    def frame_jacobian(
        self, q: np.ndarray, frame: str, reference: pin.ReferenceFrame = pin.LOCAL_WORLD_ALIGNED
    ) -> np.ndarray:
        return pin.computeFrameJacobian(self.model, self.data, q, self.frame_id(frame), reference)

    def com(self, q: np.ndarray) -> np.ndarray:
        return pin.centerOfMass(self.model, self.data, q).copy()

    def mass(self) -> float:
        return float(sum(i.mass for i in self.model.inertias))

    def rnea(self, q: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
        """Generalised forces for (q, v, a), the armature and joint damping included."""
        return pin.rnea(self.model, self.data, q, v, a) + self.model.damping * v

    def actuated_torques(self, tau: np.ndarray) -> dict[str, float]:
        """Torque per motor; a finger's motor carries its knuckles' sum through the coupling."""
        return {n: float(sum(tau[i] for i in j.v_indices)) for n, j in self.joints.items()}

    # --- support polygon --------------------------------------------------------------------------

    def _sole_points(self, foot: str) -> np.ndarray:
        """Outline points of a sole's primitives, in the foot frame (boxes' corners, discs' rims)."""
        fid = self.frame_id(foot)
        joint_of_foot = self.model.frames[fid].parentJoint
        foot_in_joint = self.model.frames[fid].placement
        pts: list[np.ndarray] = []
        for obj in self.collision_model.geometryObjects:
            if obj.parentJoint != joint_of_foot:
                continue
            local = foot_in_joint.actInv(obj.placement)
            if abs(local.translation[2]) > 0.02:  # the ankle housing, not the sole
                continue
            g = obj.geometry
            if isinstance(g, coal.Box):
                hx, hy = g.halfSide[0], g.halfSide[1]
                corners = [(sx * hx, sy * hy, 0.0) for sx in (-1, 1) for sy in (-1, 1)]
            elif isinstance(g, coal.Cylinder):
                a = np.linspace(0, 2 * np.pi, _CYLINDER_SAMPLES, endpoint=False)
                corners = [(g.radius * np.cos(t), g.radius * np.sin(t), 0.0) for t in a]
            else:
                continue
            pts.extend(local.act(np.array(c))[:2] for c in corners)
        if not pts:
            raise ValueError(f"no sole primitives found under {foot}")
        return convex_hull(np.array(pts))

    def support_polygon(self, q: np.ndarray, feet_in_contact: Iterable[str]) -> np.ndarray:
        """Convex hull (world x-y, CCW) of the soles of the feet in contact; empty if none."""
        self.forward(q)
        return self.placed_support_polygon(feet_in_contact)

    def placed_support_polygon(self, feet_in_contact: Iterable[str], data: pin.Data | None = None) -> np.ndarray:
        """`support_polygon` at the frame placements already in `data` (the model's own data, as the
        last `forward` left it, by default): no kinematics of its own."""
        feet = tuple(feet_in_contact)
        if not feet:
            return np.zeros((0, 2))
        placements = (self.data if data is None else data).oMf
        pts = []
        for foot in feet:
            oMf = placements[self.frame_id(foot)]
            # The outline lies in the sole's plane (z = 0 in the foot frame): x-y rotate and shift.
            pts.append(self._sole_outline[foot] @ oMf.rotation[:2, :2].T + oMf.translation[:2])
        points = np.vstack(pts)
        indices = hull_indices(points)
        return points[indices].reshape(-1, 2)
