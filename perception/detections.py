"""What the valve detector answers for one camera frame, and what it is told to look for.

`ValveTarget` is the mission's valve (its colour, kind, spoke count, the valve model's fixed
dimensions); a frame's answer is a `WheelDetection`, a `LeverDetection` or a `NotFound` with the
reason, each in the camera frame of the frame it came from and placed by the camera pose given
with it. These are data: nothing here fits, renders or reads the simulator.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass, field
from typing import ClassVar, Literal

import numpy as np


@dataclass(frozen=True)
class ValveTarget:
    """Which valve to look for (the mission names it) and the valve model's fixed dimensions.

    `kind` None accepts either kind; `spokes` None estimates the spoke count from the image.
    The dimensions are those of the valve drawings (the simulator's valve model): the rim's
    tube radius; for a lever, how far in front of the hinge the handle bar's centre line runs,
    the bar's cross-section (width in the face, depth along the normal), and the grip's end cap
    beyond the handle's nominal length.
    """

    color_rgb: tuple[float, float, float]
    kind: Literal["wheel", "lever"] | None = None
    spokes: int | None = None
    wheel_radius_range_m: tuple[float, float] = (0.10, 0.20)
    lever_length_range_m: tuple[float, float] = (0.15, 0.50)
    rim_tube_radius_m: float = 0.014
    handle_axis_offset_m: float = 0.030
    grip_cap_m: float = 0.02
    handle_width_m: float = 0.030
    handle_depth_m: float = 0.024

    def __post_init__(self) -> None:
        if len(self.color_rgb) != 3 or not all(0.0 <= c <= 1.0 for c in self.color_rgb):
            raise ValueError(f"color_rgb must be three values in 0-1, got {self.color_rgb!r}")
        if self.spokes is not None and not 2 <= self.spokes <= 6:
            raise ValueError(f"spokes must be 2-6 or None, got {self.spokes}")
        s = colorsys.rgb_to_hsv(*self.color_rgb)[1]
        if s < 0.4:
            raise ValueError(f"colour {self.color_rgb} is too grey (saturation {s:.2f}) to segment by hue")


@dataclass(frozen=True)
class WheelDetection:
    """A handwheel, in the camera frame of frame `seq`, placed by `T_world_camera`: the camera pose
    perception gave with the frame (its odometry frame as the world).

    `normal` points out of the face towards the camera. `spoke_angle_rad` is the angle of the
    spoke nearest to 'up', counter-clockwise as seen from the front, from the face's up direction
    (world up projected into the face), in [-pi/n, pi/n) for n spokes: the wheel's angle modulo
    its spoke symmetry.
    """

    kind: ClassVar[str] = "wheel"
    seq: int
    time_s: float
    T_world_camera: np.ndarray = field(repr=False)
    centre: np.ndarray
    normal: np.ndarray
    radius_m: float
    spoke_angle_rad: float
    spoke_count: int
    confidence: float
    rim_coverage: float  # fraction of the rim's angle seen
    pixels: int

    def centre_world(self) -> np.ndarray:
        return self.T_world_camera[:3, :3] @ self.centre + self.T_world_camera[:3, 3]

    def normal_world(self) -> np.ndarray:
        return self.T_world_camera[:3, :3] @ self.normal


@dataclass(frozen=True)
class LeverDetection:
    """A lever (ball valve handle), in the camera frame of frame `seq` (placed as a wheel is).

    `pivot` is on the hinge axis; `direction` is the unit vector from the pivot to the handle's
    end; `angle_rad` is the handle's angle below the face's horizontal, positive pushing the
    handle down (0 = handle horizontal to the right as seen from the front, pi/2 = straight down).
    `normal` points out of the face towards the camera.
    """

    kind: ClassVar[str] = "lever"
    seq: int
    time_s: float
    T_world_camera: np.ndarray = field(repr=False)
    pivot: np.ndarray
    direction: np.ndarray
    normal: np.ndarray
    angle_rad: float
    length_m: float
    confidence: float
    pixels: int

    @property
    def centre(self) -> np.ndarray:
        return self.pivot

    def centre_world(self) -> np.ndarray:
        return self.T_world_camera[:3, :3] @ self.pivot + self.T_world_camera[:3, 3]

    def normal_world(self) -> np.ndarray:
        return self.T_world_camera[:3, :3] @ self.normal

    def direction_world(self) -> np.ndarray:
        return self.T_world_camera[:3, :3] @ self.direction


@dataclass(frozen=True)
class NotFound:
    """No valve of the target in this frame; `reason` says what was seen instead."""

    kind: ClassVar[str] = "none"
    seq: int
    time_s: float
    reason: str
    candidates: int = 0
    confidence: float = 0.0


Detection = WheelDetection | LeverDetection | NotFound
