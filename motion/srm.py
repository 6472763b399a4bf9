"""The sparse reachable map (thesis 0.5.2): where one hand can be, each place with a posture known to reach it.

Build: the chain's joints (the active joints) are drawn uniformly within their limits, every
other joint (the static joints) held at a fixed posture; the self-collision guard keeps the
collision-free samples, and for each the end-effector's position and orientation are stored with
the joint values. Query: "the nearest known pose within distance d" through a KD-tree
(scipy.spatial.cKDTree), optionally the best-oriented one among those within d. The map lives in
the robot frame of `motion.ik` (the origin on the floor under the pelvis, x forward, z up).
Maps are cached on disk (default ~/.cache/hubo-drc/srm, or $HUBO_DRC_SRM_CACHE, or an argument)
by `motion.srm_cache`, keyed by a hash of everything the samples depend on.

Uses: seeding IK with a known posture near the target, the thesis's velocity line (0.5.3), and
choosing where to stand in front of a valve so that the whole rim path (or the lever's arc) is
inside the map with margin. What it must not do: move the robot or send requests; it computes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.spatial import cKDTree

from lowlevel.joints import HOME_POSTURE
from motion.ik import joints_of_groups, robot_frame_configuration
from motion.srm_cache import CachedSamples, cache_dir, cache_key, load_cached, write_atomically
from supervisor.robot_model import RobotModel
from supervisor.self_collision import SelfCollisionGuard

#: End-effector of each arm chain unless told otherwise: the palm centre.
DEFAULT_FRAMES: dict[str, str] = {"right_arm": "rightPalm", "left_arm": "leftPalm"}

# Where the margin probes a path point: the point itself and six points `margin` away along the
# robot's axes (a stance misplaced by the walk, or a valve seen a little off, moves the path by
# about that much in any direction).
_PROBES = np.vstack([np.zeros(3), np.eye(3), -np.eye(3)])


@dataclass(frozen=True)
class SrmHit:
    """One stored sample: where the end-effector was, how it was turned, and the joints that did it."""

    index: int
    distance_m: float  # from the queried point
    position: np.ndarray  # (3,) robot frame
    rotation: np.ndarray  # (3, 3) end-effector axes in the robot frame
    joints: dict[str, float]  # the chain's joints, rad


class SparseReachableMap:
    """The collision-free samples of one chain: positions (n, 3), orientations (n, 4 xyzw), joints (n, k)."""

    def __init__(
        self,
        chain: str,
        joint_names: Sequence[str],
        frame: str,
        static_q: np.ndarray,
        positions: np.ndarray,
        quaternions: np.ndarray,
        joint_values: np.ndarray,
        samples_drawn: int,
        seed: int,
        key: str,
        q_indices: Sequence[int],
    ):
        self.chain = chain
        self.joint_names = tuple(joint_names)
        self.frame = frame
        self.static_q = static_q
        self.positions = positions
        self.quaternions = quaternions
        self.joint_values = joint_values
        self.samples_drawn = samples_drawn
        self.seed = seed
        self.key = key
        self._q_indices = np.asarray(q_indices)
        if len(positions) == 0:
            raise ValueError(f"the {chain} map kept no sample: every draw of {samples_drawn} collided")
        self.tree = cKDTree(positions)

    def __len__(self) -> int:
        return len(self.positions)

    def rotation(self, index: int) -> np.ndarray:
        return pin.Quaternion(self.quaternions[index]).toRotationMatrix()

    def posture(self, index: int) -> dict[str, float]:
        return {n: float(v) for n, v in zip(self.joint_names, self.joint_values[index])}

    def configuration(self, index: int) -> np.ndarray:
        """The full model q of sample `index` (the static joints at the map's static posture)."""
        q = self.static_q.copy()
        q[self._q_indices] = self.joint_values[index]
        return q

    def _hit(self, index: int, distance: float) -> SrmHit:
        return SrmHit(
            int(index), float(distance), self.positions[index].copy(), self.rotation(index), self.posture(index)
        )

    def nearest(self, point: np.ndarray, d: float = math.inf, rotation: np.ndarray | None = None) -> SrmHit | None:
        """The nearest sample within d of `point` (None if there is none); given a rotation, the
        sample within d whose end-effector orientation is closest to it."""
        p = np.asarray(point, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ValueError(f"query point must be a finite 3-vector, got {np.asarray(point).tolist()}")
        if not d > 0:
            raise ValueError(f"the distance d must be positive, got {d!r}")
        if rotation is None:
            dist, idx = self.tree.query(p, distance_upper_bound=d)
            return None if not math.isfinite(dist) else self._hit(idx, dist)
        r = np.asarray(rotation, dtype=float)
        if r.shape != (3, 3) or not np.all(np.isfinite(r)):
            raise ValueError("rotation must be a finite 3x3 matrix")
        if not math.isfinite(d):
            raise ValueError("an oriented query needs a finite distance d")
        candidates = self.tree.query_ball_point(p, d)
        if not candidates:
            return None
        q_target = pin.Quaternion(r)
        q_target.normalize()
        dots = np.abs(self.quaternions[candidates] @ q_target.coeffs())
        best = candidates[int(np.argmax(dots))]
        return self._hit(best, float(np.linalg.norm(self.positions[best] - p)))

    def distances(self, points: np.ndarray, d: float = math.inf) -> np.ndarray:
        """Distance from each point to its nearest sample (inf beyond d)."""
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
            raise ValueError("points must be a finite (n, 3) array")
        return self.tree.query(pts, distance_upper_bound=d)[0]

    def within(self, points: np.ndarray, d: float) -> np.ndarray:
        """Thesis eq. 28 for each point: is some sample closer than d?"""
        return self.distances(points, d) < d


def build_srm(
    robot: RobotModel,
    chain: str | Sequence[str] = "right_arm",
    samples: int = 20000,
    seed: int = 0,
    *,
    frame: str | None = None,
    static_posture: Mapping[str, float] = HOME_POSTURE,
    guard: SelfCollisionGuard | None = None,
    cache: str | Path | None = None,
    use_cache: bool = True,
) -> SparseReachableMap:
    """The SRM of `chain` (a joint group or joint names), from the cache when it holds this one.

    `samples` is the number of draws; the map keeps those the guard finds collision-free.
    """
    joint_names = joints_of_groups([chain]) if isinstance(chain, str) else tuple(chain)
    name = chain if isinstance(chain, str) else "+".join(joint_names)
    unknown = [j for j in joint_names if j not in robot.joints]
    if unknown or not joint_names:
        raise ValueError(f"chain {name!r}: unknown joints {unknown}" if unknown else "the chain has no joints")
    if frame is None:
        if name not in DEFAULT_FRAMES:
            raise ValueError(f"chain {name!r} has no default end-effector frame: give `frame`")
        frame = DEFAULT_FRAMES[name]
    if not robot.model.existFrame(frame):
        raise ValueError(f"no frame {frame!r} in the robot model")
    if not (isinstance(samples, int) and samples > 0):
        raise ValueError(f"samples must be a positive integer, got {samples!r}")
    guard = guard or SelfCollisionGuard(robot)
    if guard.robot is not robot:
        raise ValueError("the collision guard was built for another robot model")
    static_q = robot_frame_configuration(robot, {k: v for k, v in static_posture.items() if k not in joint_names})
    # The samples are the guard's verdicts on the robot model's kinematics, drawn by this function.
    code = (type(guard), type(robot), build_srm)
    key = cache_key(robot, joint_names, frame, static_posture, guard.scale, seed, samples, static_q=static_q, code=code)
    path = cache_dir(cache) / f"srm-{name}-{key[:24]}.npz"
    q_idx = [robot.joints[j].q_indices[0] for j in joint_names]

    def made(positions: np.ndarray, quats: np.ndarray, values: np.ndarray) -> SparseReachableMap:
        return SparseReachableMap(
            name, joint_names, frame, static_q, positions, quats, values, samples, seed, key, q_idx
        )

    cached = load_cached(path, key) if use_cache else None
    if cached is not None:
        return made(cached.positions, cached.quaternions, cached.joint_values)

    lower = np.array([robot.joints[j].lower for j in joint_names])
    upper = np.array([robot.joints[j].upper for j in joint_names])
    draws = np.random.default_rng(seed).uniform(lower, upper, size=(samples, len(joint_names)))
    model, data = robot.model, robot.model.createData()
    fid = model.getFrameId(frame)
    q = static_q.copy()
    kept, positions, quats = [], [], []
    for k, row in enumerate(draws):
        q[q_idx] = row
        if guard.first_collision(q) is not None:
            continue
        pin.forwardKinematics(model, data, q)
        oMf = pin.updateFramePlacement(model, data, fid)
        kept.append(k)
        positions.append(oMf.translation.copy())
        quats.append(pin.Quaternion(oMf.rotation).coeffs().copy())
    srm = made(np.array(positions).reshape(-1, 3), np.array(quats).reshape(-1, 4), draws[kept])
    if use_cache:
        write_atomically(path, key, CachedSamples(srm.positions, srm.quaternions, srm.joint_values))
    return srm


# --- where to stand ------------------------------------------------------------------------------


def _unit(v: np.ndarray, what: str) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    if v.shape != (3,) or not np.all(np.isfinite(v)) or np.linalg.norm(v) < 1e-9:
        raise ValueError(f"{what} must be a finite, non-zero 3-vector, got {np.asarray(v).tolist()}")
    return v / np.linalg.norm(v)


def _point(v: np.ndarray, what: str) -> np.ndarray:
    p = np.asarray(v, dtype=float)
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"{what} must be a finite 3-vector, got {np.asarray(v).tolist()}")
    return p


def _face_axes(normal: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(right, up) in the valve's face as seen by someone facing it (looking along -normal)."""
    up = np.array([0.0, 0.0, 1.0])
    right = np.cross(up, normal)
    if np.linalg.norm(right) < 1e-6:
        raise ValueError("the valve's face normal is vertical: there is no front to stand in")
    right /= np.linalg.norm(right)
    return right, np.cross(normal, right)


def wheel_rim_path(
    centre: np.ndarray,
    normal: np.ndarray,
    radius_m: float,
    start_rad: float = 0.0,
    arc_rad: float = 2 * math.pi,
    points: int = 36,
) -> np.ndarray:
    """Points (world) on a handwheel's rim over a turn: angle 0 at the right of someone facing the
    valve, positive counter-clockwise as seen from the front; `arc_rad` negative turns clockwise."""
    c, n = _point(centre, "valve centre"), _unit(normal, "valve face normal")
    if not (radius_m > 0 and math.isfinite(radius_m)):
        raise ValueError(f"rim radius must be a positive length, got {radius_m!r}")
    if not (math.isfinite(start_rad) and math.isfinite(arc_rad)) or points < 2:
        raise ValueError("start_rad and arc_rad must be finite and points at least 2")
    right, up = _face_axes(n)
    full = abs(abs(arc_rad) - 2 * math.pi) < 1e-9
    a = start_rad + np.linspace(0.0, arc_rad, points, endpoint=not full)
    return c + radius_m * (np.cos(a)[:, None] * right + np.sin(a)[:, None] * up)


def lever_arc_path(
    pivot: np.ndarray,
    normal: np.ndarray,
    handle_direction: np.ndarray,
    length_m: float,
    arc_rad: float = math.pi / 2,
    grip_fraction: float = 0.8,
    points: int = 19,
) -> np.ndarray:
    """Points (world) where a hand gripping a lever at `grip_fraction` of its length goes as the
    lever turns by `arc_rad` about the face normal, starting along `handle_direction`; positive
    turns the handle's tip from the right towards the floor (the DRC lever pushed down)."""
    p, n = _point(pivot, "lever pivot"), _unit(normal, "valve face normal")
    h0 = _unit(handle_direction, "handle direction")
    h0 = h0 - (h0 @ n) * n
    if np.linalg.norm(h0) < 1e-6:
        raise ValueError("the handle direction is along the face normal: it must lie in the face")
    h0 /= np.linalg.norm(h0)
    if not (length_m > 0 and math.isfinite(length_m)) or not (0 < grip_fraction <= 1):
        raise ValueError("lever length must be positive and grip_fraction in (0, 1]")
    if not math.isfinite(arc_rad) or points < 2:
        raise ValueError("arc_rad must be finite and points at least 2")
    side = np.cross(-n, h0)  # h0 turned by +90 deg about -normal
    a = np.linspace(0.0, arc_rad, points)
    return p + grip_fraction * length_m * (np.cos(a)[:, None] * h0 + np.sin(a)[:, None] * side)


@dataclass(frozen=True)
class Stance:
    """Where the robot's pelvis should stand (floor x, y and yaw, world) and how good it is there."""

    x: float
    y: float
    yaw: float  # rad; the robot's x axis is (cos yaw, sin yaw)
    score: float  # fraction of path points within d of a map, with margin
    robust_scores: tuple[float, float]  # the same at twice and three times the margin (tie-breakers)


def to_robot_frame(points_world: np.ndarray, x: float, y: float, yaw: float) -> np.ndarray:
    """World points into the robot frame of a robot standing at (x, y, yaw)."""
    c, s = math.cos(yaw), math.sin(yaw)
    d = np.asarray(points_world, dtype=float) - np.array([x, y, 0.0])
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1], d[..., 2]], axis=-1)


def _scores(
    path: np.ndarray, maps: Sequence[SparseReachableMap], stances: np.ndarray, d: float, margin: float, require: str
) -> np.ndarray:
    """Score of each stance row (x, y, yaw): the fraction of path points whose probes all pass."""
    c, s = np.cos(stances[:, 2]), np.sin(stances[:, 2])
    rel = path[None, :, :] - np.concatenate([stances[:, :2], np.zeros((len(stances), 1))], axis=1)[:, None, :]
    local = np.stack(
        [
            c[:, None] * rel[..., 0] + s[:, None] * rel[..., 1],
            -s[:, None] * rel[..., 0] + c[:, None] * rel[..., 1],
            rel[..., 2],
        ],
        axis=-1,
    )
    probes = local[:, :, None, :] + margin * _PROBES[None, None, :, :]  # (stances, points, 7, 3)
    flat = probes.reshape(-1, 3)
    ok = np.stack([m.tree.query(flat, distance_upper_bound=d, workers=-1)[0] < d for m in maps])
    ok = ok.any(axis=0) if require == "any" else ok.all(axis=0)
    return ok.reshape(probes.shape[:3]).all(axis=2).mean(axis=1)


def stance_score(
    path_world: np.ndarray,
    maps: Sequence[SparseReachableMap],
    x: float,
    y: float,
    yaw: float,
    d: float = 0.03,
    margin: float = 0.03,
    require: str = "any",
) -> float:
    """Fraction of the path's points reachable from the stance (x, y, yaw): within d of a map
    (`require="all"`: of every map) at the point and at the six probes `margin` away from it."""
    path = _check_path(path_world)
    _check_maps(maps, d, margin, require)
    return float(_scores(path, maps, np.array([[x, y, yaw]], dtype=float), d, margin, require)[0])


def _check_path(path_world: np.ndarray) -> np.ndarray:
    path = np.asarray(path_world, dtype=float)
    if path.ndim != 2 or path.shape[1] != 3 or len(path) == 0 or not np.all(np.isfinite(path)):
        raise ValueError("the path must be a finite, non-empty (n, 3) array of world points")
    return path


def _check_maps(maps: Sequence[SparseReachableMap], d: float, margin: float, require: str) -> None:
    if not maps:
        raise ValueError("no reachable map given")
    if not (d > 0 and math.isfinite(d)) or not (margin >= 0 and math.isfinite(margin)):
        raise ValueError(f"d must be a positive distance and margin a non-negative one, got {d!r}, {margin!r}")
    if require not in ("any", "all"):
        raise ValueError(f"require must be 'any' (either hand) or 'all' (every hand), got {require!r}")


def choose_stance(
    path_world: np.ndarray,
    face_normal: np.ndarray,
    maps: Sequence[SparseReachableMap],
    *,
    d: float = 0.03,
    margin: float = 0.03,
    require: str = "any",
    standoff_m: tuple[float, float] = (0.3, 0.9),
    lateral_m: tuple[float, float] = (-0.5, 0.5),
    yaw_offset_rad: tuple[float, float] = (-math.pi / 6, math.pi / 6),
    step_m: float = 0.1,
    yaw_step_rad: float = math.radians(15.0),
    refinements: int = 2,
) -> Stance:
    """The stance in front of the valve from which most of the path is reachable with margin.

    Candidates face the valve (robot x along -normal) give or take `yaw_offset_rad`, with the
    pelvis `standoff_m` from the path's centre along the normal (0.3 m keeps the toes and chest,
    about 0.15 m ahead of the pelvis, clear of the valve) and `lateral_m` across it. The grid is
    refined `refinements` times, halving the steps around the best stance. Ranking: the score at
    `margin`, then at 2x and 3x the margin (the stance that survives a larger error), then facing
    the valve most squarely, then standing most centred. `d` is how far apart the map's samples
    may be and still count as continuous: 3 cm for the default 20000-draw arm map, 4 cm at 5000.
    """
    path = _check_path(path_world)
    _check_maps(maps, d, margin, require)
    n = _unit(face_normal, "valve face normal")
    n_h = np.array([n[0], n[1]])
    if np.linalg.norm(n_h) < 1e-6:
        raise ValueError("the valve's face normal is vertical: there is no front to stand in")
    n_h /= np.linalg.norm(n_h)
    facing = math.atan2(-n_h[1], -n_h[0])
    left = np.array([-math.sin(facing), math.cos(facing)])
    centre = path.mean(axis=0)[:2]
    for lo, hi, what in ((*standoff_m, "standoff_m"), (*lateral_m, "lateral_m"), (*yaw_offset_rad, "yaw_offset_rad")):
        if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi):
            raise ValueError(f"{what} must be a finite (low, high) range, got {(lo, hi)!r}")
    if not (step_m > 0 and yaw_step_rad > 0 and refinements >= 0):
        raise ValueError("step_m and yaw_step_rad must be positive and refinements non-negative")

    def axis(lo: float, hi: float, step: float, around: float | None = None) -> np.ndarray:
        if around is None:
            return np.linspace(lo, hi, max(1, int(round((hi - lo) / step)) + 1))
        return np.unique(np.clip(around + step * np.arange(-2, 3), lo, hi))

    def ranked(offsets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Offsets (standoff, lateral, yaw offset) sorted best first, with their three scores."""
        xy = centre + offsets[:, :1] * n_h + offsets[:, 1:2] * left
        stances = np.column_stack([xy, facing + offsets[:, 2]])
        s1 = _scores(path, maps, stances, d, margin, require)
        top = s1 >= s1.max() - 1e-12
        s2, s3 = np.zeros_like(s1), np.zeros_like(s1)
        s2[top] = _scores(path, maps, stances[top], d, 2 * margin, require)
        s3[top] = _scores(path, maps, stances[top], d, 3 * margin, require)
        mid = 0.5 * (lateral_m[0] + lateral_m[1])
        order = np.lexsort((np.abs(offsets[:, 1] - mid), np.abs(offsets[:, 2]), -s3, -s2, -s1))
        return offsets[order], np.column_stack([s1, s2, s3])[order]

    def grid(s: np.ndarray, lat: np.ndarray, dyaw: np.ndarray) -> np.ndarray:
        return np.stack(np.meshgrid(s, lat, dyaw, indexing="ij"), axis=-1).reshape(-1, 3)

    offsets, scores = ranked(
        grid(axis(*standoff_m, step_m), axis(*lateral_m, step_m), axis(*yaw_offset_rad, yaw_step_rad))
    )
    step, ystep = step_m, yaw_step_rad
    for _ in range(refinements):
        step, ystep = step / 2, ystep / 2
        best = offsets[0]
        local = grid(
            axis(*standoff_m, step, best[0]), axis(*lateral_m, step, best[1]), axis(*yaw_offset_rad, ystep, best[2])
        )
        offsets, scores = ranked(np.vstack([offsets[:1], local]))
    s0, l0, y0 = offsets[0]
    x, y = centre + s0 * n_h + l0 * left
    return Stance(
        float(x),
        float(y),
        float(math.remainder(facing + y0, 2 * math.pi)),
        float(scores[0, 0]),
        (float(scores[0, 1]), float(scores[0, 2])),
    )
