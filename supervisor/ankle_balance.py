"""The thesis's active ankle balance controller (section 0.7.1, equation 25), on top of the references.

    theta_n = theta_t + (Kp + s Kd) (sum theta_t - theta_c)

Per plane (pitch, roll) the ankle references theta_t get an offset from a PD on the pelvis IMU's
tilt theta_c against the tilt the lower-body references imply (`reference_tilt`, the thesis's
sum theta_t). The derivative is the IMU's measured rate, never a difference of noisy angles, and
it acts on the measurement only, so a change of the desired tilt does not kick the ankles. The
offsets are saturated and slew-limited.

Sign: a positive ankle pitch (RAP, LAP) rotates the body backwards over flat feet and a positive
ankle roll (RAR, LAR) leans it to its left, i.e. against a positive IMU tilt_y (leaning forward)
and tilt_x (leaning right). So offset = +Kp (tilt - desired) + Kd rate, with positive gains.

It only computes offsets and adds them to a reference it is given: it reads no channel, writes no
`hubo-ref`, clamps nothing to joint ranges (the supervisor's limiter and hubo-daemon do), and must
not import MuJoCo or sim_worlds.

The gains (`AnkleGains()` defaults) and how they were chosen:
- The thesis models Hubo as a single inverted pendulum on a compliant ankle (eq. 23-24),
  I s^2 + C s + (K - m g L), with K = 753 N m/rad and C = 18 N m s (Cho et al., free vibration).
  For Hubo2+ here (36.3 kg above the ankles, COM L = 0.51 m above them, I = 14.3 kg m^2 about
  them) that is a 1.0 Hz resonance with damping ratio 0.10.
- The simulated robot's frequency response from both ankle pitch references to the IMU pitch
  (0.3-90 Hz, 4 mrad sines through the whole lock-step stack) fits the same model below 3 Hz with
  K = 2700 N m/rad, C = 43 N m s (stiffer position servos: a 2.1 Hz resonance, damping ratio
  0.11) plus 15 ms of loop delay (state read, the 5 ms cycle, the boards' interpolation).
  Above the resonance the tilt lags the command by half a turn, and by 10 Hz the delay has added
  another: that, not the pendulum, bounds the gains. A PD with a 6 dB gain margin and a modulus
  margin of 0.5 (Nyquist on the measured response) allows at most Kp = 0.5, Kd = 0.02 s in pitch
  (margins 2.5 and 0.56). Beyond them the standing robot rocks without end: pitch rate +-0.4 rad/s
  with Kp = 2, +-0.23 rad/s at 8 Hz with Kd = 0.1 s, against +-0.01 rad/s with these gains. In
  the thesis's model these gains raise the resonance to 1.3 Hz and its damping to 0.14; in the
  simulation's, to 2.6 Hz and 0.21.
- What they buy (pushes on the torso of the robot standing at home, the windows
  tests/test_ankle_balance.py pushes in; falls start at): 40 N backward from 0.48 s of push to
  0.565 s, 45 N forward from 0.55 s to 0.75 s, 40 N forward from 0.87 s to beyond 1.5 s; 0.1 s
  pushes from 140 N to 153 N forward, from 122 N to 125 N backward. Modest, because the stiff
  servos already make the robot one rigid body on its soles: there is little compliance in the
  ankles left to correct.
- In roll, in double support, equal ankle rolls mostly slide the pelvis sideways (the legs form
  a parallelogram): the tilt moves 0.19 rad per rad of offset and resonates at 4 Hz, so the same
  margins allow Kp = 2, Kd = 0.05 s (gain margin 2.75, modulus margin 0.58). In double support it
  neither helps nor harms sideways pushes measurably (70 N falls from 0.54-0.55 s of push with or
  without it); it is meant for single support, where the stance ankle's roll turns the body over
  the sole as the pitch does over both.
- max_offset_rad = 0.15: rotating the body 0.15 rad over the ankles moves the COM 0.08 m, the
  distance from the standing COM to the heel edge less the static margin; more would carry the COM
  out of the support polygon by the ankles alone.
- max_rate_rad_s = 3: above anything the PD asks for in a recovery (under 1 rad/s in the pushes
  above), below the ankle roll motor's 5.7 rad/s, so a step of the desired tilt becomes a ramp the
  daemon's step check accepts.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

ANKLE_PITCH = ("RAP", "LAP")
ANKLE_ROLL = ("RAR", "LAR")
_LEG_PITCH = (("RHP", "RKN", "RAP"), ("LHP", "LKN", "LAP"))
_LEG_ROLL = (("RHR", "RAR"), ("LHR", "LAR"))


@dataclass(frozen=True)
class AnkleGains:
    """PD gains per plane (offset rad per rad of tilt error; rad per rad/s of rate), and the limits."""

    kp_pitch: float = 0.5
    kd_pitch: float = 0.02  # s
    kp_roll: float = 2.0
    kd_roll: float = 0.05  # s
    max_offset_rad: float = 0.15
    max_rate_rad_s: float = 3.0

    def __post_init__(self) -> None:
        for name in ("kp_pitch", "kd_pitch", "kp_roll", "kd_roll"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"AnkleGains.{name} must be a finite, non-negative number, got {value!r}")
        for name in ("max_offset_rad", "max_rate_rad_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"AnkleGains.{name} must be a finite, positive number, got {value!r}")


@dataclass(frozen=True)
class AnkleOffsets:
    """What to add to both ankles' references (rad)."""

    pitch_rad: float = 0.0
    roll_rad: float = 0.0


def _finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} is {value!r}: the ankle balance controller needs finite readings")
    return value


def reference_tilt(joints: Mapping[str, float]) -> tuple[float, float]:
    """(roll, pitch) of the pelvis that the leg references imply with the feet flat (the thesis's
    sum theta_t), the mean of the two legs; joints not named are 0.

    Exact for pitch alone (the hip, knee and ankle pitch axes are parallel); to first order when
    roll and pitch combine.
    """
    pitch = -sum(sum(_finite(j, joints.get(j, 0.0)) for j in leg) for leg in _LEG_PITCH) / 2.0
    roll = -sum(sum(_finite(j, joints.get(j, 0.0)) for j in leg) for leg in _LEG_ROLL) / 2.0
    return roll, pitch


class AnkleBalanceController:
    """Eq. 25 at the supervisor's rate: `offsets` once per cycle, then `apply` to the references."""

    def __init__(self, gains: AnkleGains = AnkleGains(), period_s: float = 0.005):
        if not (math.isfinite(period_s) and period_s > 0.0):
            raise ValueError(f"period_s must be a finite, positive number of seconds, got {period_s!r}")
        self.gains, self.period_s = gains, period_s
        self._max_step = gains.max_rate_rad_s * period_s
        self.last = AnkleOffsets()

    def reset(self) -> None:
        """Forget the previous offsets (the next ones ramp from zero again)."""
        self.last = AnkleOffsets()

    def _shape(self, raw: float, previous: float) -> float:
        g = self.gains
        target = min(max(raw, -g.max_offset_rad), g.max_offset_rad)
        return min(max(target, previous - self._max_step), previous + self._max_step)

    def offsets(
        self, tilt_x: float, tilt_y: float, rate_x: float, rate_y: float, desired_tilt: tuple[float, float] = (0.0, 0.0)
    ) -> AnkleOffsets:
        """This cycle's offsets from the IMU (rad, rad/s; x roll, y pitch) and the desired (roll, pitch)."""
        tilt_x, tilt_y = _finite("tilt_x", tilt_x), _finite("tilt_y", tilt_y)
        rate_x, rate_y = _finite("rate_x", rate_x), _finite("rate_y", rate_y)
        want_x, want_y = (_finite(f"desired_tilt[{i}]", v) for i, v in enumerate(desired_tilt))
        g = self.gains
        pitch = g.kp_pitch * (tilt_y - want_y) + g.kd_pitch * rate_y
        roll = g.kp_roll * (tilt_x - want_x) + g.kd_roll * rate_x
        self.last = AnkleOffsets(self._shape(pitch, self.last.pitch_rad), self._shape(roll, self.last.roll_rad))
        return self.last

    def apply(self, joints: Mapping[str, float], offsets: AnkleOffsets | None = None) -> dict[str, float]:
        """`joints` with the offsets (default: this cycle's) added to both ankles' pitch and roll.

        Both legs get the same offsets: their ankle axes point the same way (pitch +y, roll +x),
        so equal offsets turn the body over both feet together.
        """
        missing = [j for j in (*ANKLE_PITCH, *ANKLE_ROLL) if j not in joints]
        if missing:
            raise ValueError(f"the reference has no {', '.join(missing)}: the ankle offsets need all four ankles")
        use = self.last if offsets is None else offsets
        out = {name: _finite(name, value) for name, value in joints.items()}
        for j in ANKLE_PITCH:
            out[j] += use.pitch_rad
        for j in ANKLE_ROLL:
            out[j] += use.roll_rad
        return out
