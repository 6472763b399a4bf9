"""The walk's data: its status, configuration, scheduled steps and the output of one cycle.

Shared by the walking controller (`motion.walking`), the model-based corrections
(`motion.walking_body`), the supervisor-facing walker and the skills that wait on a walk. It holds
data and its validation only: no planning, no robot model.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from motion.footsteps import Footstep, FootstepLimits, Side
from motion.swing import SwingProfile


class WalkStatus(enum.Enum):
    """What the walk is doing, for the skill that drives it and the supervisor."""

    STOPPED = "stopped"  # standing still over the last stance; a new target starts a walk
    WALKING = "walking"  # stepping toward the target stance
    STOPPING = "stopping"  # no more steps to plan: finishing the last ones and settling


@dataclass(frozen=True)
class WalkingConfig:
    """Timing, posture, gains and corrections of the walk.

    single_support_s / double_support_s: Hubo2+ walks slowly, ~1 s per step; 0.2 s of double
      support lets the ZMP slide between the feet without a jump in the COM's acceleration.
    start_hold_s: the ZMP stays where the robot stands this long before its first shift. A plan
      enters the preview window all at once when a walk starts; the COM, at rest, cannot already be
      moving as the plan would like, and the shorter the hold the harder the first correction: 1.2 s
      keeps that transient under 1 cm of planned ZMP.
    final_transition_s / settle_s: after the last step the ZMP slides to the middle of the feet,
      then the COM settles over it before the walk reports STOPPED.
    pelvis_height_m: pelvis (Body_Hip) height above the soles while walking, 1.6 cm below the home
      posture's: at home height the trailing leg straightens out of reach at a 0.15 m step.
    zmp_inward_m: how far inside the sole's middle (toward the other foot) the ZMP is planned in
      single support. The COM sways less, and so does the pelvis: with the ZMP at the sole's middle
      the swing leg's hip ends 0.1 m beside its foot and the ankle roll (+-11 deg) runs out.
    preview_s, q_error, r_jerk: Kajita's preview settings (see zmp_preview.preview_gains).
    leg_stiffness_nm_per_rad: the leg servos' position gain (the MJCF's leg actuators, kp 2500),
      for the sag correction; 0 turns it off (in simulation the robot then falls within 9 s of a
      0.9 m walk: the stance hip and ankle roll give ~0.01 rad as the swing foot unloads).
    swing_momentum: take the swing leg's predicted ZMP shift out of the preview's reference (without
      it the real ZMP swings +-5 cm fore and aft at every step, and the same walk falls within 7 s).
    """

    single_support_s: float = 0.8
    double_support_s: float = 0.2
    start_hold_s: float = 1.2
    final_transition_s: float = 0.6
    settle_s: float = 1.0
    pelvis_height_m: float = 0.80
    zmp_inward_m: float = 0.045
    dt_s: float = 0.005
    preview_s: float = 1.6
    q_error: float = 1.0
    r_jerk: float = 1e-6
    leg_stiffness_nm_per_rad: float = 2500.0
    swing_momentum: bool = True
    limits: FootstepLimits = field(default_factory=FootstepLimits)
    swing: SwingProfile = field(default_factory=SwingProfile)

    def __post_init__(self) -> None:
        for name in (
            "single_support_s",
            "double_support_s",
            "final_transition_s",
            "pelvis_height_m",
            "dt_s",
            "preview_s",
            "q_error",
            "r_jerk",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"walking config {name} must be positive and finite, got {value}")
        for name in ("start_hold_s", "settle_s", "zmp_inward_m", "leg_stiffness_nm_per_rad"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"walking config {name} must be finite and not negative, got {value}")


@dataclass(frozen=True)
class ScheduledStep:
    """One footstep in time: double support from `start_s`, the swing from `swing_s` to `end_s`."""

    index: int
    footstep: Footstep  # where the swing foot lands
    lift_off: Footstep  # where it leaves from
    stance: Footstep  # the foot it stands on meanwhile
    start_s: float
    swing_s: float
    end_s: float


@dataclass(frozen=True)
class WalkingOutput:
    """What one cycle of the walk asks for, and what the supervisor's ZMP guard checks it against."""

    time_s: float
    status: WalkStatus
    step_index: int  # the step under way (0-based), -1 when none is
    steps_total: int  # steps in the plan (past and future)
    support: tuple[Side, ...]  # feet meant to be on the floor now
    joints: dict[str, float]  # the 12 leg joint targets, by Hubo-Ach name (rad)
    planned_zmp: np.ndarray  # (2,) world x-y: the ZMP the planned motion makes (pendulum + swing leg)
    zmp_reference: np.ndarray  # (2,) where the footsteps want the ZMP
    support_polygon: np.ndarray  # (n, 2) world x-y hull of the planned support soles, CCW
    com: np.ndarray  # (3,) planned centre of mass (world)
    measured_zmp: np.ndarray | None  # (2,) from the foot FT sensors on the planned feet; None unloaded
    pelvis: pin.SE3  # planned pelvis pose (world)
    feet: dict[Side, pin.SE3]  # planned foot frames (world)
