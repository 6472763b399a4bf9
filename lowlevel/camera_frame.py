"""Camera frames: one RGB-D image with its time and intrinsics, and its fixed binary layout.

The layout both the simulated sensor (`sim_worlds.camera`) and perception share, so a frame can go
over an Ach-style channel in real-time mode or be handed over as an object in lock-step mode. This
module only describes pixels, geometry and bytes: it must not import MuJoCo, render, or open
channels itself.

Conventions: OpenCV camera frame (x right, y down, z forward); pixel (u, v) = (column, row) with
the centre of the top-left pixel at (0, 0); depth is metric along the optical axis (z), NaN or 0
where the sensor has no return. A frame carries no camera pose: where the camera was is the
robot's own estimate (perception computes it from odometry and the measured joints), never the
simulator's.

Wire layout: a `FRAME_HEADER_DTYPE` header (little-endian, C-aligned, pinned by tests), then the
RGB bytes (height x width x 3, row-major), then the depth as little-endian float32 (height x width).
Perception asks for a frame with one `FRAME_REQUEST_DTYPE` message (its seq, its clock) on
`CAMERA_REQUESTS`; the camera answers on `CAMERA_FRAMES`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Final

import numpy as np

CAMERA_FRAMES: Final = "camera-head"
"""Channel of the head camera's frames (one `CameraFrame.to_bytes()` per message)."""
CAMERA_REQUESTS: Final = "camera-head-request"
"""Channel on which perception asks the head camera for a frame (`FRAME_REQUEST_DTYPE`)."""

FRAME_MAGIC: Final = int.from_bytes(b"HCAM", "little")
FRAME_VERSION: Final = 2  # 2: no camera pose in the header

FRAME_HEADER_DTYPE: Final = np.dtype(
    [
        ("magic", "<u4"),
        ("version", "<u2"),
        ("header_size", "<u2"),
        ("seq", "<u8"),
        ("time", "<f8"),
        ("width", "<u4"),
        ("height", "<u4"),
        ("fx", "<f8"),
        ("fy", "<f8"),
        ("cx", "<f8"),
        ("cy", "<f8"),
    ],
    align=True,
)

FRAME_REQUEST_DTYPE: Final = np.dtype([("seq", "<u8"), ("time", "<f8")], align=True)


class CameraFrameError(ValueError):
    """Bytes or arrays that are not a valid camera frame."""


@dataclass(frozen=True)
class Intrinsics:
    """A pinhole camera without distortion (MuJoCo renders none)."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    @classmethod
    def from_fovy(cls, fovy_deg: float, width: int, height: int) -> Intrinsics:
        """Square pixels, vertical field of view edge to edge, principal point at the image centre."""
        if not 0.0 < fovy_deg < 180.0 or width < 1 or height < 1:
            raise CameraFrameError(f"invalid camera: fovy {fovy_deg} deg, {width}x{height} px")
        f = 0.5 * height / np.tan(np.radians(fovy_deg) / 2.0)
        # OpenGL puts the optical axis on the image's edge-to-edge centre; with pixel centres at
        # integer coordinates that is half a pixel before width/2.
        return cls(float(f), float(f), (width - 1) / 2.0, (height - 1) / 2.0, int(width), int(height))

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def project(self, points_cam: np.ndarray) -> np.ndarray:
        """(N, 3) camera-frame points -> (N, 2) pixel coordinates (u, v); NaN behind the camera."""
        p = np.asarray(points_cam, dtype=float).reshape(-1, 3)
        z = np.where(p[:, 2] > 0.0, p[:, 2], np.nan)
        return np.stack([self.fx * p[:, 0] / z + self.cx, self.fy * p[:, 1] / z + self.cy], axis=1)

    def backproject(self, u: np.ndarray, v: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """Pixel coordinates and depths (same shapes) -> (..., 3) camera-frame points."""
        u, v, z = np.asarray(u, dtype=float), np.asarray(v, dtype=float), np.asarray(depth, dtype=float)
        return np.stack([(u - self.cx) / self.fx * z, (v - self.cy) / self.fy * z, z], axis=-1)


@dataclass(frozen=True, eq=False)
class CameraFrame:
    """One RGB-D image as the sensor delivered it."""

    time_s: float
    seq: int
    rgb: np.ndarray  # (H, W, 3) uint8
    depth_m: np.ndarray  # (H, W) float32, metric along the optical axis; NaN/0 = no return
    intrinsics: Intrinsics

    def __post_init__(self) -> None:
        k = self.intrinsics
        if self.rgb.shape != (k.height, k.width, 3) or self.rgb.dtype != np.uint8:
            raise CameraFrameError(f"rgb must be {k.height}x{k.width}x3 uint8, got {self.rgb.shape} {self.rgb.dtype}")
        if self.depth_m.shape != (k.height, k.width) or self.depth_m.dtype != np.float32:
            raise CameraFrameError(
                f"depth must be {k.height}x{k.width} float32, got {self.depth_m.shape} {self.depth_m.dtype}"
            )

    def to_bytes(self) -> bytes:
        header = np.zeros((), dtype=FRAME_HEADER_DTYPE)
        k = self.intrinsics
        header["magic"], header["version"] = FRAME_MAGIC, FRAME_VERSION
        header["header_size"] = FRAME_HEADER_DTYPE.itemsize
        header["seq"], header["time"] = self.seq, self.time_s
        header["width"], header["height"] = k.width, k.height
        header["fx"], header["fy"], header["cx"], header["cy"] = k.fx, k.fy, k.cx, k.cy
        depth = np.ascontiguousarray(self.depth_m, dtype="<f4")
        return b"".join((header.tobytes(), np.ascontiguousarray(self.rgb).tobytes(), depth.tobytes()))

    @classmethod
    def from_bytes(cls, buf: bytes | bytearray | memoryview) -> CameraFrame:
        """Decode `to_bytes()` output; the arrays are copies, so `buf` may be reused afterwards."""
        view = memoryview(buf).cast("B")
        hsize = FRAME_HEADER_DTYPE.itemsize
        if view.nbytes < hsize:
            raise CameraFrameError(f"camera frame: {view.nbytes} bytes is shorter than the {hsize}-byte header")
        h = np.frombuffer(view, dtype=FRAME_HEADER_DTYPE, count=1)[0]
        if int(h["magic"]) != FRAME_MAGIC or int(h["version"]) != FRAME_VERSION or int(h["header_size"]) != hsize:
            raise CameraFrameError(
                f"camera frame: bad magic/version/header size "
                f"({int(h['magic']):#x}, {int(h['version'])}, {int(h['header_size'])})"
            )
        width, height = int(h["width"]), int(h["height"])
        expected = frame_nbytes(width, height)
        if view.nbytes != expected:
            raise CameraFrameError(f"camera frame {width}x{height} must be {expected} bytes, got {view.nbytes}")
        rgb_end = hsize + height * width * 3
        rgb = np.frombuffer(view[hsize:rgb_end], dtype=np.uint8).reshape(height, width, 3).copy()
        depth = np.frombuffer(view[rgb_end:], dtype="<f4").reshape(height, width).astype(np.float32)
        k = Intrinsics(float(h["fx"]), float(h["fy"]), float(h["cx"]), float(h["cy"]), width, height)
        return cls(float(h["time"]), int(h["seq"]), rgb, depth, k)


def frame_nbytes(width: int, height: int) -> int:
    """Size of one encoded frame: the channel's frame size for a camera of this resolution."""
    return FRAME_HEADER_DTYPE.itemsize + width * height * (3 + 4)


def request_bytes(seq: int, time_s: float) -> bytes:
    """One frame request (perception -> camera) as it goes on `CAMERA_REQUESTS`."""
    msg = np.zeros((), dtype=FRAME_REQUEST_DTYPE)
    msg["seq"], msg["time"] = seq, time_s
    return msg.tobytes()


def parse_request(buf: bytes | bytearray | memoryview) -> tuple[int, float]:
    """(seq, time_s) of a frame request; raises CameraFrameError on a wrong size."""
    view = memoryview(buf).cast("B")
    if view.nbytes != FRAME_REQUEST_DTYPE.itemsize:
        raise CameraFrameError(f"frame request must be {FRAME_REQUEST_DTYPE.itemsize} bytes, got {view.nbytes}")
    msg = np.frombuffer(view, dtype=FRAME_REQUEST_DTYPE, count=1)[0]
    return int(msg["seq"]), float(msg["time"])
