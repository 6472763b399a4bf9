"""What the head camera has seen around the robot, remembered: a voxel map of depth returns in the
odometry frame, so that an arm's sweep can be checked against what stands beside the valve.

Each frame, placed in the odometry frame by the caller, is back-projected on a grid of pixels;
returns on the floor, beyond the useful range, or on the robot itself (its body as capsules about
the measured skeleton, given by the caller, widened by a margin) are dropped, and what is left
marks voxels. A voxel is occupied once it has been marked in `min_hits` frames: depth noise and the
edge of a moving arm mark a voxel once. Space the robot's body fills is free: a voxel inside the
body's capsules is forgotten (the body swept through it), which also clears a mark the arm left in
a frame its own filter missed.

Space the camera sees through is free as well: a voxel whose whole image, in a frame, shows
depth returns farther than it by more than `see_through_m` is forgotten (projective clearing, a
ray cast from each pixel's return back to the camera without walking the rays). A frame placed a
few centimetres wrong (dead reckoning over a walk drifts, the pelvis sways) marks a fixture where
it is not, and from then on the arm would plan around a wall standing in front of the real one;
the frames taken from where the robot now stands see through such marks and clear them. A thing
taken away is cleared the same way.

The valve is in the map like anything else the camera sees; a caller that judges its distance to
the valve by the estimate leaves out what lies within the valve's solid (`snapshot(exclude=...)`).

It must not know about the simulator, valves or skills; it stores marks and answers distances.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.ndimage import minimum_filter
from scipy.spatial import cKDTree

from lowlevel.camera_frame import CameraFrame, Intrinsics


@dataclass(frozen=True)
class ObstacleMapConfig:
    voxel_m: float = 0.03  # edge of a voxel (m): a finger's width, the hand's sweep is judged to it
    pixel_stride: int = 6  # every 6th pixel each way: 1.4 cm apart at 1 m (640 x 480, 58 deg), half a voxel
    max_range_m: float = 1.8  # farther than this is out of the arm's reach from anywhere near, and the map grows
    floor_z_m: float = 0.04  # returns this low are the floor
    min_hits: int = 2  # frames a voxel must be marked in to count as occupied
    self_margin_m: float = 0.05  # the body's capsules widened by this for the returns dropped as the robot's
    # a voxel is seen through when every return over its image is this much farther than its centre:
    # its half diagonal (2.6 cm), the depth noise at the range (mm) and a walking frame's pose error
    see_through_m: float = 0.08

    def __post_init__(self) -> None:
        for name in ("voxel_m", "max_range_m", "self_margin_m", "floor_z_m", "see_through_m"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0.0) or (name in ("voxel_m", "max_range_m") and v == 0.0):
                raise ValueError(f"obstacle map: {name} must be a finite, positive distance, got {v!r}")
        if self.pixel_stride < 1 or self.min_hits < 1:
            raise ValueError(
                f"obstacle map: pixel_stride and min_hits must be at least 1, got {self.pixel_stride}, {self.min_hits}"
            )


@dataclass(frozen=True)
class BodyCapsules:
    """The robot's body as capsules: segment ends `a`, `b` (K, 3) and radii (K,), in one frame."""

    a: np.ndarray
    b: np.ndarray
    radius: np.ndarray

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance (m) from each point (N, 3) to the nearest capsule's surface; negative inside."""
        p = np.atleast_2d(np.asarray(points, float))[:, None, :]
        ab = self.b - self.a
        t = np.clip(
            np.einsum("nkj,kj->nk", p - self.a, ab) / np.maximum(np.einsum("kj,kj->k", ab, ab), 1e-12), 0.0, 1.0
        )
        nearest = self.a + t[..., None] * ab
        return np.min(np.linalg.norm(p - nearest, axis=2) - self.radius, axis=1)

    def near(self, points: np.ndarray, margin_m: float) -> np.ndarray:
        """A mask of the points (N, 3) inside the body's bounding box widened by `margin_m`: only
        those can lie within `margin_m` of a capsule, so the capsule distances need no others."""
        ends = np.vstack([self.a, self.b])
        r = float(np.max(self.radius)) + margin_m
        lo, hi = ends.min(axis=0) - r, ends.max(axis=0) + r
        return np.all((points >= lo) & (points <= hi), axis=1)

    def interpolated(self, other: BodyCapsules, alpha: float) -> BodyCapsules:
        """The body a fraction `alpha` of the way to `other` (the same skeleton at a later time)."""
        return BodyCapsules(self.a + alpha * (other.a - self.a), self.b + alpha * (other.b - self.b), self.radius)


class ObstacleCloud:
    """Occupied voxels as points (M, 3) in one frame, each standing for a ball of `radius_m` (the
    voxel's half diagonal: every point of the voxel is inside it)."""

    def __init__(self, points: np.ndarray, radius_m: float):
        self.points = np.asarray(points, float).reshape(-1, 3)
        self.radius_m = float(radius_m)
        self._tree = cKDTree(self.points) if len(self.points) else None

    def moved(self, T: pin.SE3) -> ObstacleCloud:
        """The same voxels in the frame T maps this one's into."""
        return ObstacleCloud(self.points @ T.rotation.T + T.translation, self.radius_m)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """Distance (m) from each point (N, 3) to the nearest voxel's ball (+inf with no voxel)."""
        p = np.atleast_2d(np.asarray(points, float))
        if self._tree is None:
            return np.full(len(p), math.inf)
        return self._tree.query(p)[0] - self.radius_m

    def __len__(self) -> int:
        return len(self.points)


@dataclass(frozen=True)
class _PixelGrid:
    """The pixels a frame is sampled on, and their lines of sight: fixed by the intrinsics and the
    stride, so computed once per camera rather than per frame."""

    stride: int
    x_per_z: np.ndarray  # (H', W') camera-frame x / z of each sampled pixel
    y_per_z: np.ndarray

    @classmethod
    def of(cls, k: Intrinsics, stride: int) -> _PixelGrid:
        vv, uu = np.mgrid[0 : k.height : stride, 0 : k.width : stride]
        return cls(stride, (uu.astype(float) - k.cx) / k.fx, (vv.astype(float) - k.cy) / k.fy)


class ObstacleMap:
    """Voxels the head camera's depth has marked, in the odometry frame.

    The marks are kept as two arrays, the voxels' packed indices (sorted) and their counts, so a
    frame's voxels are merged and the body's are forgotten without a Python loop over the map.
    """

    def __init__(self, config: ObstacleMapConfig = ObstacleMapConfig()):
        self.config = config
        self._grids: dict[Intrinsics, _PixelGrid] = {}
        self.reset()

    def reset(self) -> None:
        """Forget everything seen."""
        self._keys = np.zeros(0, np.int64)  # packed voxel indices (`_pack`), ascending
        self._counts = np.zeros(0, np.int64)  # frames each voxel was marked in
        self.frames = 0

    def integrate(self, frame: CameraFrame, T_map_camera: np.ndarray, body: BodyCapsules | None) -> int:
        """Mark the voxels this frame's depth returns fall in (`T_map_camera`: the camera in the
        map's frame at the frame's time, as the robot computed it; `body`: the robot there then,
        or None if not known, when the frame marks nothing); returns how many voxels it marked."""
        T = np.asarray(T_map_camera, float)
        if body is None or T.shape != (4, 4) or not np.all(np.isfinite(T)):
            return 0
        c = self.config
        k = frame.intrinsics
        grid = self._grids.get(k)
        if grid is None:
            grid = self._grids[k] = _PixelGrid.of(k, c.pixel_stride)
        z = frame.depth_m[:: c.pixel_stride, :: c.pixel_stride].astype(float)
        ok = np.isfinite(z) & (z > 0.0) & (z < c.max_range_m)
        zk = z[ok]
        pts = np.stack([grid.x_per_z[ok] * zk, grid.y_per_z[ok] * zk, zk], axis=-1)
        pts = pts @ T[:3, :3].T + T[:3, 3]
        pts = pts[pts[:, 2] > c.floor_z_m]
        self._forget_seen_through(z, k, T)
        if len(pts):
            near = np.flatnonzero(body.near(pts, c.self_margin_m))
            keep = np.ones(len(pts), bool)
            keep[near] = body.distance(pts[near]) > c.self_margin_m
            pts = pts[keep]
        self._forget_inside(body)
        self.frames += 1
        if not len(pts):
            return 0
        index = np.floor(pts / c.voxel_m).astype(np.int64)
        # a voxel too far from the origin to pack (beyond 31 km at 3 cm) is not kept
        index = index[np.all(np.abs(index) < _HALF_RANGE, axis=1)]
        if not len(index):
            return 0
        new = np.unique(_pack(index))
        at = np.searchsorted(self._keys, new)
        known = np.zeros(len(new), bool)
        inside = at < len(self._keys)
        known[inside] = self._keys[at[inside]] == new[inside]
        self._counts[at[known]] += 1
        self._keys = np.insert(self._keys, at[~known], new[~known])
        self._counts = np.insert(self._counts, at[~known], 1)
        return len(new)

    def _forget_seen_through(self, z: np.ndarray, k: Intrinsics, T: np.ndarray) -> None:
        """Forget the voxels this frame sees through: each voxel in front of the camera is
        projected onto the sampled depth grid `z` and kept unless every sample over its image (a
        window as wide as the voxel looks, at least the sample under its centre) is a return
        farther than its centre by `see_through_m`. A sample with no return (NaN, 0) or out of the
        image keeps the voxels over it: what the camera did not measure it did not see through."""
        if not len(self._keys):
            return
        c = self.config
        centres = (_unpack(self._keys) + 0.5) * c.voxel_m
        p = (centres - T[:3, 3]) @ T[:3, :3]  # camera frame: x right, y down, z along the view
        depth = p[:, 2]
        front = np.flatnonzero((depth > 0.05) & (depth < c.max_range_m))
        if not len(front):
            return
        d = depth[front]
        u = (k.fx * p[front, 0] / d + k.cx) / c.pixel_stride
        v = (k.fy * p[front, 1] / d + k.cy) / c.pixel_stride
        rows, cols = z.shape
        # the window's half width in samples: the voxel's image (fx * edge / depth px) over the stride
        half = np.ceil(0.5 * k.fx * c.voxel_m / d / c.pixel_stride).astype(int)
        half = np.minimum(half, MAX_WINDOW_HALF)
        ui, vi = np.rint(u).astype(int), np.rint(v).astype(int)
        inside = (ui - half >= 0) & (ui + half < cols) & (vi - half >= 0) & (vi + half < rows)
        measured = np.where(np.isfinite(z) & (z > 0.0), z, 0.0)
        nearest = np.zeros(len(front))
        for h in np.unique(half[inside]):
            sel = inside & (half == h)
            window = minimum_filter(measured, size=2 * int(h) + 1, mode="constant", cval=0.0)
            nearest[sel] = window[vi[sel], ui[sel]]
        gone = front[inside & (nearest > d + c.see_through_m)]
        if len(gone):
            self._keys = np.delete(self._keys, gone)
            self._counts = np.delete(self._counts, gone)

    def _forget_inside(self, body: BodyCapsules) -> None:
        if not len(self._keys):
            return
        centres = (_unpack(self._keys) + 0.5) * self.config.voxel_m
        # only the voxels in the body's bounding box can be inside it: the capsule distances for
        # the whole map cost more than the rest of a frame
        near = np.flatnonzero(body.near(centres, 0.0))
        if not len(near):
            return
        gone = near[body.distance(centres[near]) < 0.0]
        self._keys = np.delete(self._keys, gone)
        self._counts = np.delete(self._counts, gone)

    def occupied(self) -> np.ndarray:
        """Centres (M, 3) of the voxels marked in at least `min_hits` frames."""
        keys = self._keys[self._counts >= self.config.min_hits]
        if not len(keys):
            return np.zeros((0, 3))
        return (_unpack(keys) + 0.5) * self.config.voxel_m

    def snapshot(
        self, centre: np.ndarray, radius_m: float, exclude: Callable[[np.ndarray], np.ndarray] | None = None
    ) -> ObstacleCloud:
        """The occupied voxels within `radius_m` of `centre`, less those `exclude` (points -> bool
        mask) leaves out, as a cloud in the map's frame."""
        pts = self.occupied()
        pts = pts[np.linalg.norm(pts - np.asarray(centre, float), axis=1) <= radius_m]
        if exclude is not None and len(pts):
            pts = pts[~np.asarray(exclude(pts), bool)]
        return ObstacleCloud(pts, 0.5 * math.sqrt(3.0) * self.config.voxel_m)

    def __len__(self) -> int:
        return int(np.count_nonzero(self._counts >= self.config.min_hits))


#: The widest window (half width, in samples) a voxel is judged over: a voxel close to the camera
#: looks wider, and its centre's window of this many samples each way stands for it.
MAX_WINDOW_HALF = 4


#: Voxel indices pack into one int64, 21 bits a column offset to be non-negative: indices within
#: +-2^20 of the origin (31 km at 3 cm) pack exactly, and packed order is row order.
_HALF_RANGE = 1 << 20
_COLUMN = (1 << 21) - 1


def _pack(index: np.ndarray) -> np.ndarray:
    off = index + _HALF_RANGE
    return (off[:, 0] << 42) | (off[:, 1] << 21) | off[:, 2]


def _unpack(packed: np.ndarray) -> np.ndarray:
    return np.stack([(packed >> 42) & _COLUMN, (packed >> 21) & _COLUMN, packed & _COLUMN], axis=1) - _HALF_RANGE
