"""Footstep planning on flat ground: the sequence of foot placements that takes the robot to a stance.

A footstep places a foot frame (RobotModel's "rightFoot"/"leftFoot": the sole's underside, 0.071 m
ahead of the ankle axes, near the front of the sole). A stance is where the robot stands: the
point midway between the two soles' middles, and the feet's mean heading; turning in place turns
about it. The planner walks a greedy "walking frame" toward the target stance: each step moves the
frame by the remaining offset clamped to the step limits, expressed in the frame the stance foot
defines, and puts the swing foot beside it at the nominal width. Limits are taken relative to the
stance foot, so they hold whatever the feet's starting placement:
- forward/backward step length (the frame's advance per step);
- sideways steps only outward (the left foot leads a step to the left and the right foot closes
  the gap), so the feet never come closer than the nominal width and never cross;
- turns only outward (toe-out: the left foot leads a left turn), so the toes never converge; the
  heels do, so a turning step is widened until the soles keep a clearance.
Planning from given feet and a forced first swing side is how a walk is re-planned from its next
step on. It plans placements only (no timing, no motion) and commands nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

Side = Literal["right", "left"]
SIDES: tuple[Side, Side] = ("right", "left")
_REACHED_M = 1e-6
_REACHED_RAD = 1e-6


def _sign(side: Side) -> float:
    return 1.0 if side == "left" else -1.0


def other(side: Side) -> Side:
    return "left" if side == "right" else "right"


def wrap_angle(a: float) -> float:
    """a in [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class Stance:
    """A pose on the floor (m, m, rad; world frame): where the robot stands, or any planar frame."""

    x: float
    y: float
    yaw: float

    def __post_init__(self) -> None:
        for name in ("x", "y", "yaw"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"stance {name} must be finite, got {getattr(self, name)}")

    def compose(self, dx: float, dy: float, dyaw: float = 0.0) -> Stance:
        """The pose (dx, dy, dyaw) expressed in this one's frame, in the world."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return Stance(self.x + c * dx - s * dy, self.y + s * dx + c * dy, wrap_angle(self.yaw + dyaw))

    def relative(self, other_pose: Stance) -> tuple[float, float, float]:
        """`other_pose` in this one's frame: (dx, dy, dyaw)."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        ex, ey = other_pose.x - self.x, other_pose.y - self.y
        return c * ex + s * ey, -s * ex + c * ey, wrap_angle(other_pose.yaw - self.yaw)


@dataclass(frozen=True)
class Footstep:
    """One foot placement on the floor: which foot, where its foot frame goes (m) and its yaw (rad)."""

    side: Side
    x: float
    y: float
    yaw: float

    def __post_init__(self) -> None:
        if self.side not in SIDES:
            raise ValueError(f"footstep side must be 'right' or 'left', got {self.side!r}")
        for name in ("x", "y", "yaw"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"footstep {name} must be finite, got {getattr(self, name)}")

    @property
    def pose(self) -> Stance:
        return Stance(self.x, self.y, self.yaw)

    @classmethod
    def at(cls, side: Side, pose: Stance) -> Footstep:
        return cls(side, pose.x, pose.y, pose.yaw)


@dataclass(frozen=True)
class FootstepLimits:
    """Step limits (m, rad), relative to the stance foot, and the soles, sized for Hubo2+'s slow walk.

    width_m: nominal separation of the soles' middles; 0.1855 m is the home posture's (the legs
      hanging straight under the hip joints, 0.177 m apart, each sole's middle 5 mm outboard), so a
      walk ends squared up in it.
    max_forward_m / max_backward_m: the frame's advance per step. 0.15 m forward (a 0.3 m stride
      of the swinging foot) keeps the trailing knee bent at the walking height; backward is shorter
      because the heel is only 0.08 m behind the ankle (the toe 0.14 m ahead): less sole behind.
    max_sideways_m: how much wider than nominal a sideways step may open the feet. The ankle roll
      joints (+-11 deg) must undo the hip roll that a wide stance needs, while the pelvis is still
      over the other foot: 0.04 m keeps them a degree inside.
    max_turn_rad: relative yaw a step may open between the feet (toe-out); 20 deg per step.
    sole_length_m, sole_width_m, sole_middle_x_m, sole_middle_outward_m: the sole (Hubo2+'s is
      0.222 x 0.152, its middle 0.0405 m behind the foot frame and 5 mm outboard).
    clearance_m: the least gap between the two soles; toe-out brings the heels together.
    """

    width_m: float = 0.1855
    max_forward_m: float = 0.15
    max_backward_m: float = 0.08
    max_sideways_m: float = 0.04
    max_turn_rad: float = math.radians(20.0)
    max_steps: int = 200
    sole_length_m: float = 0.222
    sole_width_m: float = 0.152
    sole_middle_x_m: float = -0.0405
    sole_middle_outward_m: float = 0.005
    clearance_m: float = 0.01

    def __post_init__(self) -> None:
        for name in (
            "width_m",
            "max_forward_m",
            "max_backward_m",
            "max_sideways_m",
            "max_turn_rad",
            "sole_length_m",
            "sole_width_m",
            "clearance_m",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"footstep limit {name} must be positive and finite, got {value}")
        for name in ("sole_middle_x_m", "sole_middle_outward_m"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"footstep limit {name} must be finite, got {getattr(self, name)}")
        if self.width_m < self.sole_width_m + self.clearance_m:
            raise ValueError(
                f"footstep width_m {self.width_m} m is below the sole width plus clearance "
                f"({self.sole_width_m + self.clearance_m} m): the soles would collide"
            )
        if self.max_turn_rad > math.radians(45.0):
            raise ValueError(f"footstep max_turn_rad {self.max_turn_rad:.3f} rad is above 45 deg")
        if self.max_steps < 1:
            raise ValueError(f"footstep max_steps must be at least 1, got {self.max_steps}")

    def sole_middle(self, foot: Footstep) -> Stance:
        """Where the middle of this foot's sole is (and its heading)."""
        return foot.pose.compose(self.sole_middle_x_m, _sign(foot.side) * self.sole_middle_outward_m)

    def foot_at(self, side: Side, middle: Stance) -> Footstep:
        """The footstep whose sole's middle is `middle`."""
        return Footstep.at(side, middle.compose(-self.sole_middle_x_m, -_sign(side) * self.sole_middle_outward_m))


def stance_of(right: Footstep, left: Footstep, limits: FootstepLimits = FootstepLimits()) -> Stance:
    """The stance two placed feet make: the midpoint of their soles' middles, their mean heading."""
    r, lt = limits.sole_middle(right), limits.sole_middle(left)
    mean_yaw = r.yaw + 0.5 * wrap_angle(lt.yaw - r.yaw)
    return Stance(0.5 * (r.x + lt.x), 0.5 * (r.y + lt.y), wrap_angle(mean_yaw))


def feet_of(stance: Stance, limits: FootstepLimits = FootstepLimits()) -> tuple[Footstep, Footstep]:
    """(right, left) placements of a squared-up stance at the nominal width."""
    return (
        limits.foot_at("right", stance.compose(0.0, -0.5 * limits.width_m)),
        limits.foot_at("left", stance.compose(0.0, 0.5 * limits.width_m)),
    )


def _reached(foot: Footstep, goal: Footstep) -> bool:
    return (
        math.hypot(foot.x - goal.x, foot.y - goal.y) < _REACHED_M
        and abs(wrap_angle(foot.yaw - goal.yaw)) < _REACHED_RAD
    )


def _first_swing(right: Footstep, left: Footstep, target: Stance, limits: FootstepLimits) -> Side:
    """Lead with the foot on the side the robot must go or turn to (its steps can open that way)."""
    _, dy, dyaw = stance_of(right, left, limits).relative(target)
    lean = dy / limits.max_sideways_m + dyaw / limits.max_turn_rad
    return "left" if lean > 1e-9 else "right"


def _heel_widening(limits: FootstepLimits, dyaw: float) -> float:
    """Extra offset (along the turned foot's own y) a step turned by `dyaw` needs to keep the clearance.

    Across the stance foot, the turned sole reaches (L/2)|sin| + (W/2)cos from its middle, and its
    middle sits half + (half + widening) cos from the stance sole's middle.
    """
    half = 0.5 * limits.width_m
    reach = 0.5 * limits.sole_length_m * abs(math.sin(dyaw)) + 0.5 * limits.sole_width_m * math.cos(dyaw)
    needed = reach + 0.5 * limits.sole_width_m + limits.clearance_m
    return max(0.0, (needed - half) / math.cos(dyaw) - half)


def plan_footsteps(
    right: Footstep,
    left: Footstep,
    target: Stance,
    limits: FootstepLimits = FootstepLimits(),
    first_swing: Side | None = None,
) -> list[Footstep]:
    """The footsteps from the feet's placements (`right`, `left`) to the squared-up `target` stance.

    `first_swing` forces the first foot to move (re-planning mid-walk: the foot after the one
    landing); None picks the foot on the side of the motion. Returns [] when the feet already
    stand at the target. Raises ValueError for a target the limits cannot reach in `max_steps`.
    """
    if not (isinstance(right, Footstep) and isinstance(left, Footstep)) or right.side != "right" or left.side != "left":
        raise ValueError(f"plan_footsteps: expected a right and a left Footstep, got {right!r} and {left!r}")
    if not isinstance(target, Stance):
        raise ValueError(f"plan_footsteps: target must be a Stance, got {target!r}")
    goal = dict(zip(SIDES, feet_of(target, limits)))
    feet = {"right": right, "left": left}
    if _reached(right, goal["right"]) and _reached(left, goal["left"]):
        return []
    swing = first_swing if first_swing is not None else _first_swing(right, left, target, limits)
    if swing not in SIDES:
        raise ValueError(f"plan_footsteps: first_swing must be 'right', 'left' or None, got {swing!r}")
    half = 0.5 * limits.width_m
    steps: list[Footstep] = []
    while len(steps) < limits.max_steps:
        s = _sign(swing)
        frame = limits.sole_middle(feet[other(swing)]).compose(0.0, s * half)
        dx, dy, dyaw = frame.relative(target)
        dx = min(max(dx, -limits.max_backward_m), limits.max_forward_m)
        dy = min(max(s * dy, 0.0), limits.max_sideways_m) * s
        dyaw = min(max(s * dyaw, 0.0), limits.max_turn_rad) * s
        # A step that is long and wide at once would put the foot outside the limits' box corner
        # the legs can reach: keep (dx, dy) inside the ellipse the two limits span.
        reach_x = limits.max_forward_m if dx >= 0.0 else limits.max_backward_m
        norm = math.hypot(dx / reach_x, dy / limits.max_sideways_m)
        if norm > 1.0:
            dx, dy = dx / norm, dy / norm
        middle = frame.compose(dx, dy, dyaw).compose(0.0, s * (half + _heel_widening(limits, dyaw)))
        placed = limits.foot_at(swing, middle)
        steps.append(placed)
        feet[swing] = placed
        if _reached(feet["right"], goal["right"]) and _reached(feet["left"], goal["left"]):
            return steps
        swing = other(swing)
    raise ValueError(
        f"target stance ({target.x:.3f} m, {target.y:.3f} m, {math.degrees(target.yaw):.1f} deg) "
        f"is not reached within {limits.max_steps} steps of the footstep limits"
    )
