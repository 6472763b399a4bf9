"""The thesis's on-line trapezoidal motion profile (TMP, section 0.5.5), vectorised over joints.

Each 200 Hz cycle it turns a joint-space position goal into the next commanded position and
velocity under a velocity and an acceleration limit, re-planning from the current state so the
goal may move between cycles. It must not hold or replay a precomputed profile (the point of the
method is that none is stored), and it knows nothing of joint ranges or jerk: the caller clamps
goals into range (see `supervisor.limiters.TmpLimiter`).

Also home of the input checks every joint-space limiter shares (`joint_vector`, `joint_label`),
kept here because this module depends on numpy alone.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

#: Relative slack on the snap thresholds: the terminal state of an exactly planned stop sits on
#: the threshold itself, and float rounding must not push it to the wrong side.
_SNAP_SLACK = 1e-9
#: Absolute slack (rad) on the snap's landing distance, for when its bound is exactly 0 (v0 = a_m tau).
_SNAP_ABS = 1e-15

#: Relative slack before a scaled joint counts as too fast to stop: an exact scaled stop sits on
#: v0^2 = 2 a_m d_g, and float rounding must not switch it to the full acceleration.
_LATE_SLACK = 1e-6


def joint_label(index: int, names: Sequence[str] | None) -> str:
    """`joint 3 (RHP)` when names are known, else `joint 3`: how errors name a joint."""
    if names is None:
        return f"joint {index}"
    return f"joint {index} ({names[index]})"


def joint_vector(label: str, value: ArrayLike, n: int, names: Sequence[str] | None = None) -> np.ndarray:
    """`value` as a float vector of shape (n,); ValueError naming the field and joint otherwise."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{label} must be {n} numbers, got {value!r}") from exc
    if arr.shape != (n,):
        raise ValueError(f"{label} must have shape ({n},), got shape {arr.shape}")
    finite = np.isfinite(arr)
    # np.count_nonzero rather than .all()/.any(): a third of the cost on a 38-vector, and
    # these checks run on every 200 Hz cycle.
    if np.count_nonzero(finite) < n:
        i = int(np.argmin(finite))
        raise ValueError(f"{label} of {joint_label(i, names)} is {float(arr[i])!r}: must be finite")
    return arr


def positive_vector(
    label: str, value: ArrayLike, n: int | None = None, names: Sequence[str] | None = None
) -> np.ndarray:
    """A finite, strictly positive limit vector (read-only copy); ValueError naming the joint."""
    arr = joint_vector(label, value, int(np.size(value)) if n is None else n, names).copy()
    bad = np.flatnonzero(arr <= 0.0)
    if bad.size:
        i = int(bad[0])
        raise ValueError(f"{label} of {joint_label(i, names)} is {float(arr[i])!r}: must be > 0")
    arr.flags.writeable = False
    return arr


def positive_scalar(label: str, value: float) -> float:
    """A finite, strictly positive number (cycle time, time scale); ValueError otherwise."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{label} must be a finite number > 0, got {value!r}") from None
    if not math.isfinite(x) or x <= 0.0:
        raise ValueError(f"{label} must be a finite number > 0, got {value!r}")
    return x


def time_scale_factor(value: float) -> float:
    """A time scale in (0, 1]; ValueError otherwise."""
    s = positive_scalar("time_scale", value)
    if s > 1.0:
        raise ValueError(f"time_scale must be in (0, 1], got {value!r}")
    return s


@dataclass(frozen=True)
class TmpLimits:
    """Per-joint TMP limits: velocity (rad/s) and acceleration (rad/s^2), both > 0."""

    v_max: np.ndarray
    a_max: np.ndarray
    names: tuple[str, ...] | None = None

    def __post_init__(self) -> None:
        names = None if self.names is None else tuple(self.names)
        v = positive_vector("v_max", self.v_max, names=names)
        a = positive_vector("a_max", self.a_max, v.size, names)
        if names is not None and len(names) != v.size:
            raise ValueError(f"names has {len(names)} entries for {v.size} joints")
        object.__setattr__(self, "v_max", v)
        object.__setattr__(self, "a_max", a)
        object.__setattr__(self, "names", names)

    @property
    def dofs(self) -> int:
        return int(self.v_max.size)


class TrapezoidalProfile:
    """On-line trapezoidal motion profile, thesis section 0.5.5, equations (18)-(22).

    Per joint, with d_g the distance to the goal, u = sign(d_g) (20) and v0 the current velocity,
    the commanded velocity v_c of this cycle is the critical velocity (22)
        v_c = u a_m ( sqrt((a_m tau^2 - 4 u v0 tau + 8 |d_g|) / (4 a_m)) - tau/2 ).
    Derivation: during this cycle the velocity ramps from v0 to v_c, so trapezoidal integration
    moves the joint d_i = v0 tau + (v_c - v0) tau / 2 (19); braking from v_c at a_m then covers
    v_c^2 / (2 a_m), the stopping distance d_s of (18). Asking d_i + d_s = |d_g| for the goal
    direction is the quadratic (21), v_c^2 + a_m tau v_c + a_m tau u v0 - 2 a_m |d_g| = 0, whose
    non-negative root is (22); its radicand is clamped at 0 when the joint is already too fast to
    stop (then it brakes at a_m). v_c is then clipped to +-v_max and to |v_c - v0| <= a_m tau.

    Region 1 (accelerate) is the acceleration clip, region 2 (cruise) the velocity clip, region 3
    (brake) the unclipped (22): once braking, (22) gives exactly v_c = v0 - a_m tau each cycle,
    so the stop lands on the goal. Short moves never reach v_max (triangular profile, peak
    sqrt(a_m d) for a rest-to-rest move of d). The last braking step would need less than one
    cycle, so when the joint moves toward the goal no faster than a_m tau and braking to rest in
    this cycle would land within (a_m tau - |v0|) tau / 2 of it (and |d_g| <= v_max tau), it snaps
    onto the goal with zero velocity: no overshoot, and the sent positions still change speed by
    at most a_m tau per cycle. From a state that can stop before a static goal the position
    never passes it; re-planning each cycle lets the goal move.
    """

    def __init__(self, limits: TmpLimits) -> None:
        self._limits = limits
        self._q = np.zeros(limits.dofs)
        self._v = np.zeros(limits.dofs)
        self._settled = False
        self._terms: _Terms | None = None

    @property
    def limits(self) -> TmpLimits:
        return self._limits

    @property
    def dofs(self) -> int:
        return self._limits.dofs

    @property
    def is_settled(self) -> bool:
        """True when the last step left every joint on its goal at rest (False after reset)."""
        return self._settled

    def reset(self, q: ArrayLike, v: ArrayLike | None = None) -> None:
        """Start from position q (rad) and velocity v (rad/s, default 0)."""
        n, names = self.dofs, self._limits.names
        q_new = joint_vector("q", q, n, names).copy()
        v_new = np.zeros(n) if v is None else joint_vector("v", v, n, names).copy()
        self._q, self._v = q_new, v_new
        self._settled = False

    def step(self, goal: ArrayLike, tau: float, time_scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
        """One cycle of length tau (s) toward `goal` (rad): returns the new (q, v).

        time_scale s in (0, 1] runs the profile with s v_max and s^2 a_max, i.e. the same motion
        1/s times slower; a joint the lower scale would carry past its goal brakes at full a_max.
        """
        lim = self._limits
        g = joint_vector("goal", goal, lim.dofs, lim.names)
        tau = positive_scalar("tau", tau)
        s = time_scale_factor(time_scale)
        if self._terms is None or self._terms.key != (tau, s):
            self._terms = _Terms.of((tau, s), lim.a_max * (s * s), lim.v_max * s, tau)
        c = self._terms
        q0, v0 = self._q, self._v

        d = g - q0
        u = np.sign(d)
        dist = np.abs(d)
        uv0 = u * v0
        if s < 1.0:
            # A scale dropped mid-motion may leave a joint too fast to stop on its goal at the
            # scaled rate: that joint brakes at its full a_max, the goal outranks the slow-down.
            late = (uv0 > 0.0) & (v0 * v0 > 2.0 * c.am * dist * (1.0 + _LATE_SLACK))
            if np.count_nonzero(late):
                c = _Terms.of(c.key, np.where(late, lim.a_max, c.am), c.vm, tau)
        # (22) rearranged: v_c = u (a_m sqrt(tau^2/4 - u v0 tau / a_m + 2 |d_g| / a_m) - a_m tau/2).
        radicand = np.maximum(c.quarter_tau2 - uv0 * c.tau_over_am + dist * c.two_over_am, 0.0)
        vc = u * (c.am * np.sqrt(radicand) - c.half_dv)
        # Velocity first, then acceleration: the acceleration limit wins when v0 exceeds v_max.
        vc = np.minimum(np.maximum(vc, -c.vm), c.vm)
        vc = np.minimum(np.maximum(vc, v0 - c.dv), v0 + c.dv)
        q = q0 + (v0 + vc) * (0.5 * tau)

        # Snap onto the goal where braking to rest this cycle (a trapezoid step of v0 tau / 2)
        # lands within (a_m tau - |v0|) tau / 2 of it: that much position correction keeps the
        # sent positions' finite-difference acceleration within a_m, whatever the last cycle did.
        speed = np.abs(v0)
        snap = (
            (uv0 >= 0.0)
            & (speed <= c.dv_snap)
            & (dist <= c.reach_snap)
            & (np.abs(dist - speed * (0.5 * tau)) <= (c.dv - speed) * c.half_tau_snap + _SNAP_ABS)
        )
        np.copyto(q, g, where=snap)
        np.copyto(vc, 0.0, where=snap)

        self._q, self._v = q, vc
        self._settled = np.count_nonzero(snap) == snap.size
        return q.copy(), vc.copy()


@dataclass(frozen=True)
class _Terms:
    """Per-joint terms of one cycle that depend only on the limits, tau and the time scale:
    computed once per (tau, scale) instead of every cycle."""

    key: tuple[float, float]
    am: np.ndarray
    vm: np.ndarray
    dv: np.ndarray
    half_dv: np.ndarray
    tau_over_am: np.ndarray
    two_over_am: np.ndarray
    quarter_tau2: float
    dv_snap: np.ndarray
    reach_snap: np.ndarray
    half_tau_snap: float

    @staticmethod
    def of(key: tuple[float, float], am: np.ndarray, vm: np.ndarray, tau: float) -> _Terms:
        slack = 1.0 + _SNAP_SLACK
        dv = am * tau
        return _Terms(
            key=key,
            am=am,
            vm=vm,
            dv=dv,
            half_dv=0.5 * dv,
            tau_over_am=tau / am,
            two_over_am=2.0 / am,
            quarter_tau2=0.25 * tau * tau,
            dv_snap=dv * slack,
            reach_snap=vm * tau * slack,
            half_tau_snap=0.5 * tau * slack,
        )
