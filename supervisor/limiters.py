"""The joint limiter the 200 Hz supervisor runs on every reference, selectable by name.

`JointLimiter` is the interface the supervisor codes against; `make_limiter("ruckig" | "tmp")`
builds one: `RuckigLimiter` (jerk-limited, ruckig) or `TmpLimiter` (the thesis's trapezoidal
profile behind the same interface). This module only adapts and selects: it must not add limits
of its own, and it must not import MuJoCo.
"""

from __future__ import annotations

from typing import Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from supervisor.otg import JointLimits, RuckigLimiter
from supervisor.tmp import TmpLimits, TrapezoidalProfile, joint_label, joint_vector, positive_scalar

LimiterKind = Literal["ruckig", "tmp"]
LIMITER_KINDS: tuple[LimiterKind, ...] = ("ruckig", "tmp")


@runtime_checkable
class JointLimiter(Protocol):
    """One reference per cycle toward a joint goal, within the joints' limits."""

    @property
    def dofs(self) -> int: ...

    @property
    def cycle_s(self) -> float: ...

    @property
    def limits(self) -> JointLimits: ...

    @property
    def is_settled(self) -> bool:
        """True once the last step ended the motion at rest (False right after `reset`)."""
        ...

    def reset(self, q: ArrayLike, v: ArrayLike | None = None, a: ArrayLike | None = None) -> None:
        """Take (q, v, a) as the current state, v and a defaulting to 0; q must lie in the range."""
        ...

    def step(
        self, goal_q: ArrayLike, goal_v: ArrayLike | None = None, time_scale: float = 1.0
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Advance one cycle toward goal_q (clamped into the range) and return the reference
        (q, v, a). time_scale s in (0, 1] makes the motion 1/s times slower. Bad input (wrong
        shape, NaN or inf, goal_v beyond what the limiter supports) raises ValueError naming the
        joint, and changes nothing."""
        ...


class TmpLimiter:
    """`TrapezoidalProfile` as a `JointLimiter`: fixed cycle, goals clamped into the joint range.

    The TMP limits velocity and acceleration only: `limits.j_max` is not enforced (its
    acceleration is piecewise constant per cycle and may switch from +a_max to -a_max), and it
    brings every joint to rest on its goal, so a goal velocity cannot be tracked. The returned
    acceleration is the one held over the cycle just run, (v - v_previous) / cycle_s. From a state
    that can stop in range it never overshoots a static goal (a time scale dropped mid-motion
    brakes at the full a_max where needed), so clamping goals keeps the range.
    """

    def __init__(self, dofs: int, cycle_s: float, limits: JointLimits) -> None:
        if limits.dofs != dofs:
            raise ValueError(f"limits are for {limits.dofs} joints, not dofs={dofs}")
        self._cycle = positive_scalar("cycle_s", cycle_s)
        self._limits = limits
        self._tmp = TrapezoidalProfile(TmpLimits(limits.v_max, limits.a_max, limits.names))
        self._v = np.zeros(dofs)
        self._ready = False

    @property
    def dofs(self) -> int:
        return self._limits.dofs

    @property
    def cycle_s(self) -> float:
        return self._cycle

    @property
    def limits(self) -> JointLimits:
        return self._limits

    @property
    def is_settled(self) -> bool:
        return self._tmp.is_settled

    def reset(self, q: ArrayLike, v: ArrayLike | None = None, a: ArrayLike | None = None) -> None:
        """Start from (q, v); `a` is checked but unused, the TMP has no acceleration state."""
        n, names = self.dofs, self._limits.names
        q = joint_vector("q", q, n, names)
        v = np.zeros(n) if v is None else joint_vector("v", v, n, names).copy()
        if a is not None:
            joint_vector("a", a, n, names)
        self._limits.check_in_range("q", q)
        self._tmp.reset(q, v)
        self._v = v
        self._ready = True

    def step(
        self, goal_q: ArrayLike, goal_v: ArrayLike | None = None, time_scale: float = 1.0
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        if not self._ready:
            raise RuntimeError("TmpLimiter.step before reset(): the current state is unknown")
        # The same contract as RuckigLimiter.step; a non-zero goal_v is refused.
        lim = self._limits
        goal = joint_vector("goal_q", goal_q, self.dofs, lim.names)
        if goal_v is not None:
            gv = joint_vector("goal_v", goal_v, self.dofs, lim.names)
            moving = np.flatnonzero(gv)
            if moving.size:
                i = int(moving[0])
                raise ValueError(
                    f"goal_v of {joint_label(i, lim.names)} is {float(gv[i])!r}: the TMP "
                    "stops at its goal and cannot track a goal velocity; use the "
                    "'ruckig' limiter for timed trajectories"
                )
        goal = np.minimum(np.maximum(goal, lim.q_min), lim.q_max)
        q, v = self._tmp.step(goal, self._cycle, time_scale)
        a = (v - self._v) / self._cycle
        self._v = v
        return q, v.copy(), a


def make_limiter(kind: LimiterKind, limits: JointLimits, cycle_s: float = 0.005) -> JointLimiter:
    """The limiter named `kind` ("ruckig" or "tmp") for all joints of `limits` at `cycle_s`."""
    if kind == "ruckig":
        return RuckigLimiter(limits.dofs, cycle_s, limits)
    if kind == "tmp":
        return TmpLimiter(limits.dofs, cycle_s, limits)
    raise ValueError(f"unknown limiter kind {kind!r}; choose one of {', '.join(LIMITER_KINDS)}")
