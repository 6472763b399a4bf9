"""hubo-daemon's reference shaping, one cycle at a time: the Hubo-Ach reference modes plus what it lacked.

Per joint, the newest `hubo-ref` value r becomes the board reference f by its mode (L = 40, about
0.2 s at 200 Hz, Hubo-Ach's HUBO_REF_FILTER_LENGTH):
- REF_FILTER:  f <- ((L - 1) f + r) / L
- REF:         f <- r
- COMPLIANT:   f <- measured position (the joint follows what pushes it)
- ENC_FILTER:  f <- ((L - 1) p + r) / L, p the measured position
`comply = 1` behaves as COMPLIANT; going back to rigid, f filters from the measured position towards
r (ENC_FILTER) until |f - r| < 0.0075 rad, as Hubo-Ach does.
Added safety: a startup hold (the first 0.8 s hold the measured posture), a software joint-limit
clamp, a max-step check (|f - f_prev| <= vmax x period, the excess counted), NaN/inf references
rejected, and a stale-reference watchdog (no new hubo-ref for `stale_ref_s`: hold the last safe
reference and say so). Pure arithmetic on arrays indexed by Hubo-Ach slot: no I/O, no clock of its own.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from lowlevel.joint_limits import JointLimit
from lowlevel.joints import HUBO_JOINT_COUNT, JOINT_SLOTS
from lowlevel.messages import COMPLIANT, ENC_FILTER, REF, REF_FILTER

_MODES = np.array([REF_FILTER, REF, COMPLIANT, ENC_FILTER])

FILTER_LENGTH = 40
RIGID_RETURN_RAD = 0.0075


@dataclass(frozen=True)
class RefFilterConfig:
    period_s: float = 0.005
    filter_length: int = FILTER_LENGTH
    startup_hold_s: float = 0.8
    stale_ref_s: float = 0.1


@dataclass
class RefFilterStats:
    step_clamped: np.ndarray = field(default_factory=lambda: np.zeros(HUBO_JOINT_COUNT, dtype=np.int64))
    limit_clamped: np.ndarray = field(default_factory=lambda: np.zeros(HUBO_JOINT_COUNT, dtype=np.int64))
    rejected_refs: int = 0  # hubo-ref messages refused (NaN / inf values)
    stale_cycles: int = 0  # cycles held by the watchdog


class RefFilter:
    """Turns the newest hubo-ref into the references sent to the boards, cycle by cycle."""

    def __init__(self, limits: dict[str, JointLimit], config: RefFilterConfig = RefFilterConfig()):
        self.config = config
        n = HUBO_JOINT_COUNT
        self.active = np.zeros(n, dtype=bool)
        self.lower = np.full(n, -np.inf)
        self.upper = np.full(n, np.inf)
        self.max_step = np.full(n, np.inf)
        for name, lim in limits.items():
            s = JOINT_SLOTS[name]
            self.active[s] = True
            self.lower[s], self.upper[s] = lim.lower, lim.upper
            self.max_step[s] = lim.vmax * config.period_s
        self.f = np.zeros(n)
        self._r = np.zeros(n)
        self._mode = np.full(n, REF_FILTER, dtype=np.int16)
        self._comply = np.zeros(n, dtype=bool)
        self._returning = np.zeros(n, dtype=bool)
        self._started_at: float | None = None
        self._last_ref_at: float | None = None
        self.stale = False
        self.stats = RefFilterStats()

    def start(self, now_s: float, measured: np.ndarray) -> None:
        """Begin holding the measured posture; references are taken after the startup hold."""
        self._started_at = now_s
        self.f[:] = np.where(self.active, measured, 0.0)
        self._r[:] = self.f

    @property
    def started(self) -> bool:
        return self._started_at is not None

    def offer(self, now_s: float, ref: np.ndarray, mode: np.ndarray, comply: np.ndarray) -> bool:
        """A new hubo-ref arrived; returns False (and counts it) when it is refused."""
        if not np.all(np.isfinite(ref[self.active])):
            self.stats.rejected_refs += 1
            return False
        unknown = ~(mode[:, np.newaxis] == _MODES).any(axis=1) & self.active
        if np.any(unknown):
            self.stats.rejected_refs += 1
            return False
        newly_rigid = self._comply & ~comply.astype(bool)
        self._returning |= newly_rigid
        self._r[:] = ref
        self._mode[:] = mode
        self._comply[:] = comply.astype(bool)
        self._last_ref_at = now_s
        return True

    def hold(self, measured: np.ndarray) -> None:
        """Hold where the joints are now (e-stop, or a board that lost control)."""
        self.f[:] = np.where(self.active, measured, 0.0)
        self._r[:] = self.f
        self._mode[:] = REF

    def hold_joints(self, measured: np.ndarray, joints: tuple[str, ...]) -> None:
        """Restart some joints from where they are (control switched on for their board)."""
        for name in joints:
            s = JOINT_SLOTS[name]
            self.f[s] = measured[s]

    def cycle(self, now_s: float, measured: np.ndarray) -> np.ndarray:
        """The board references for this cycle."""
        if self._started_at is None:
            self.start(now_s, measured)
            started_at = now_s
        else:
            started_at = self._started_at
        in_startup = now_s - started_at < self.config.startup_hold_s
        fresh = self._last_ref_at is not None and now_s - self._last_ref_at <= self.config.stale_ref_s
        self.stale = not in_startup and self._last_ref_at is not None and not fresh
        if in_startup or self._last_ref_at is None or self.stale:
            if self.stale:
                self.stats.stale_cycles += 1
            return self.f.copy()  # hold: the startup posture, or the last safe reference
        L = self.config.filter_length
        r, p, f_prev = self._r, measured, self.f
        target = np.where(self._mode == REF, r, ((L - 1) * f_prev + r) / L)
        target = np.where(self._mode == ENC_FILTER, ((L - 1) * p + r) / L, target)
        compliant = (self._mode == COMPLIANT) | self._comply
        target = np.where(compliant, p, target)
        returning = self._returning & ~compliant
        target = np.where(returning, ((L - 1) * p + r) / L, target)
        self._returning &= ~(returning & (np.abs(target - r) < RIGID_RETURN_RAD))
        clamped = np.clip(target, self.lower, self.upper)
        self.stats.limit_clamped += (clamped != target) & self.active
        step = np.clip(clamped - f_prev, -self.max_step, self.max_step)
        over = (np.abs(clamped - f_prev) > self.max_step + 1e-12) & self.active & ~compliant
        self.stats.step_clamped += over
        f = np.where(compliant, clamped, f_prev + step)
        self.f = np.where(self.active, f, 0.0)
        return self.f.copy()
