"""ZMP preview control on the cart-table model (Kajita et al., ICRA 2003): COM motion from a ZMP plan.

The linear inverted pendulum, written as Kajita's cart-table: per horizontal axis the state is
the COM's position, velocity and acceleration, the input its jerk, and the output the ZMP
p = c - (z_c / g) c''. The controller is Katayama's optimal preview servo: an integral of the
ZMP error, state feedback, and a feed-forward sum over the ZMP reference's next `preview_s`
seconds, with gains from the discrete Riccati equation (scipy.linalg.solve_discrete_are).
`ZmpReference` is the piecewise-linear reference built from support phases: a transition (the
double support, the ZMP sliding from one foot to the next) then a hold (single support).

It computes a COM trajectory only; it knows nothing of legs, joints or channels, and commands nothing.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.linalg

GRAVITY_M_S2 = 9.81


def cart_table(dt_s: float, com_height_m: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of the discrete cart-table: x = [c, c', c''], u = c''', p = C x."""
    a = np.array([[1.0, dt_s, dt_s**2 / 2.0], [0.0, 1.0, dt_s], [0.0, 0.0, 1.0]])
    b = np.array([[dt_s**3 / 6.0], [dt_s**2 / 2.0], [dt_s]])
    c = np.array([[1.0, 0.0, -com_height_m / GRAVITY_M_S2]])
    return a, b, c


@dataclass(frozen=True)
class PreviewGains:
    """Gains of the preview servo u = -gi * sum(e) - gx . x - sum_j gd[j] * p_ref(k + 1 + j)."""

    dt_s: float
    com_height_m: float
    gi: float
    gx: np.ndarray  # (3,)
    gd: np.ndarray  # (N,): weight of the reference 1..N samples ahead


def preview_gains(
    com_height_m: float, dt_s: float = 0.005, preview_s: float = 1.6, q_error: float = 1.0, r_jerk: float = 1e-6
) -> PreviewGains:
    """Katayama's preview gains for the cart-table at COM height `com_height_m`.

    The defaults are Kajita's (Q_e = 1, R = 1e-6, 1.6 s of preview at 5 ms): with them the
    ZMP follows a footstep reference within millimetres, and the gain 1.6 s ahead is below 0.5 %
    of the first, so a longer preview would change next to nothing.
    """
    for name, value in (
        ("com_height_m", com_height_m),
        ("dt_s", dt_s),
        ("preview_s", preview_s),
        ("q_error", q_error),
        ("r_jerk", r_jerk),
    ):
        if not (math.isfinite(value) and value > 0.0):
            raise ValueError(f"preview_gains: {name} must be positive and finite, got {value}")
    a, b, c = cart_table(dt_s, com_height_m)
    # Augmented with the ZMP error's integral: [e, x], so the servo has no steady-state error.
    a_t = np.block([[np.eye(1), c @ a], [np.zeros((3, 1)), a]])
    b_t = np.vstack([c @ b, b])
    i_t = np.array([[1.0], [0.0], [0.0], [0.0]])
    q_t = np.diag([q_error, 0.0, 0.0, 0.0])
    r = np.array([[r_jerk]])
    p = scipy.linalg.solve_discrete_are(a_t, b_t, q_t, r)
    inv = np.linalg.inv(r + b_t.T @ p @ b_t)
    k = inv @ b_t.T @ p @ a_t
    gi, gx = float(k[0, 0]), k[0, 1:].copy()
    a_c = a_t - b_t @ k
    n = int(round(preview_s / dt_s))
    gd = np.empty(n)
    gd[0] = -gi
    x = -a_c.T @ p @ i_t
    for j in range(1, n):
        gd[j] = (inv @ b_t.T @ x).item()
        x = a_c.T @ x
    return PreviewGains(dt_s, com_height_m, gi, gx, gd)


@dataclass(frozen=True)
class ComState:
    """The cart-table's state in the world's x-y: COM position, velocity, acceleration, and its ZMP."""

    position: np.ndarray  # (2,) m
    velocity: np.ndarray  # (2,) m/s
    acceleration: np.ndarray  # (2,) m/s^2
    zmp: np.ndarray  # (2,) m


@dataclass
class PreviewController:
    """The preview servo on both horizontal axes; `advance` moves it one sample along a reference."""

    gains: PreviewGains
    x: np.ndarray = field(default_factory=lambda: np.zeros((3, 2)))  # rows c, c', c''; columns x, y
    error_sum: np.ndarray = field(default_factory=lambda: np.zeros(2))

    def __post_init__(self) -> None:
        a, b, c = cart_table(self.gains.dt_s, self.gains.com_height_m)
        self._a, self._b, self._c = a, b, c

    @classmethod
    def at_rest(cls, gains: PreviewGains, com_xy: Sequence[float]) -> PreviewController:
        com = np.asarray(com_xy, dtype=float)
        if com.shape != (2,) or not np.all(np.isfinite(com)):
            raise ValueError(f"preview controller: COM must be two finite numbers, got {com_xy!r}")
        x = np.zeros((3, 2))
        x[0] = com
        return cls(gains, x)

    @property
    def horizon(self) -> int:
        """How many future reference samples `advance` needs."""
        return len(self.gains.gd)

    def state(self) -> ComState:
        zmp = (self._c @ self.x)[0]
        return ComState(self.x[0].copy(), self.x[1].copy(), self.x[2].copy(), zmp)

    def advance(self, zmp_now: Sequence[float], zmp_future: np.ndarray) -> ComState:
        """One sample: the reference now (2,) and over the next `horizon` samples (horizon, 2)."""
        now = np.asarray(zmp_now, dtype=float)
        future = np.asarray(zmp_future, dtype=float)
        if now.shape != (2,) or future.shape != (self.horizon, 2):
            raise ValueError(
                f"preview controller: reference must be (2,) now and ({self.horizon}, 2) ahead, "
                f"got {now.shape} and {future.shape}"
            )
        if not (np.all(np.isfinite(now)) and np.all(np.isfinite(future))):
            raise ValueError("preview controller: the ZMP reference is not finite")
        g = self.gains
        self.error_sum += (self._c @ self.x)[0] - now
        u = -g.gi * self.error_sum - g.gx @ self.x - g.gd @ future
        self.x = self._a @ self.x + self._b @ u[None, :]
        return self.state()


@dataclass(frozen=True)
class SupportPhase:
    """The ZMP slides in a straight line to `point` over `transition_s` from `start_s`, then holds it."""

    start_s: float
    transition_s: float
    point: tuple[float, float]

    def __post_init__(self) -> None:
        if not (math.isfinite(self.start_s) and math.isfinite(self.transition_s) and self.transition_s >= 0.0):
            raise ValueError(
                f"support phase: start {self.start_s} s and transition {self.transition_s} s "
                "must be finite, the transition not negative"
            )
        if len(self.point) != 2 or not all(math.isfinite(v) for v in self.point):
            raise ValueError(f"support phase: point must be two finite numbers, got {self.point!r}")


class ZmpReference:
    """A piecewise-linear ZMP reference in time; constant before its first and after its last knot."""

    def __init__(self, times: Sequence[float], points: np.ndarray):
        t = np.asarray(times, dtype=float)
        p = np.asarray(points, dtype=float)
        if t.ndim != 1 or p.shape != (len(t), 2) or len(t) == 0:
            raise ValueError(f"ZMP reference: need n times and (n, 2) points, got {t.shape} and {p.shape}")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(p))):
            raise ValueError("ZMP reference: times and points must be finite")
        if np.any(np.diff(t) < 0.0):
            raise ValueError("ZMP reference: times must not decrease")
        self.times, self.points = t, p

    @classmethod
    def from_phases(cls, start_s: float, start_xy: Sequence[float], phases: Sequence[SupportPhase]) -> ZmpReference:
        """From the ZMP at `start_s` through consecutive support phases (each starting after the last)."""
        times, points = [start_s], [tuple(start_xy)]
        for ph in phases:
            if ph.start_s < times[-1] - 1e-9:
                raise ValueError(
                    f"ZMP reference: support phase at {ph.start_s:.3f} s starts before "
                    f"the previous one ends ({times[-1]:.3f} s)"
                )
            times += [ph.start_s, ph.start_s + ph.transition_s]
            points += [points[-1], ph.point]
        return cls(times, np.array(points))

    def continued(self, t_s: float, phases: Sequence[SupportPhase]) -> ZmpReference:
        """This reference up to `t_s`, then new support phases from there: a re-plan that leaves the past alone."""
        keep = self.times < t_s
        tail = ZmpReference.from_phases(t_s, self.sample(t_s), phases)
        return ZmpReference(
            np.concatenate([self.times[keep], tail.times]), np.concatenate([self.points[keep], tail.points])
        )

    def sample(self, t_s: float | np.ndarray) -> np.ndarray:
        """The reference at time(s) t: (2,) for a scalar, (n, 2) for an array."""
        t = np.asarray(t_s, dtype=float)
        out = np.stack([np.interp(t, self.times, self.points[:, 0]), np.interp(t, self.times, self.points[:, 1])], -1)
        return out

    @property
    def end_s(self) -> float:
        return float(self.times[-1])
