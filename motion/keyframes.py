"""Keyframe motion (thesis 0.7.4): key poses in joint space joined by jerk-limited interpolation.

What it is for: motions written by hand (a wave, a throw's wind-up, a reset posture), loaded from
a YAML file, checked, interpolated, and handed to the supervisor as one TRAJECTORY request per
joint group. What it must not do: write hubo-ref, or play anything but through a SupervisorClient
(the supervisor still shapes or refuses the motion).

The file format (see missions/keyframes/wave.yaml); every mistake is reported as file:line:col:

    name: wave                        # the motion's name
    description: the right arm waves  # optional
    groups: [right_arm]               # supervisor joint groups it moves (legs, waist, left_arm,
                                      #   right_arm, left_hand, right_hand, head)
    keyframes:                        # at least one; times strictly increasing, the first > 0
      - time_s: 1.5                   # when this pose is reached, s from the start of the motion
        joints: {RSR: -1.4, REB: -1.5}  # rad by Hubo-Ach name; joints of `groups` only
        stop: true                    # optional (false): come to rest at this pose

A joint a keyframe does not name keeps its value from the keyframe before. The motion starts at
t = 0, at rest, from the posture it is given (the robot's current one: the setup phase), and it
ends at rest on the last keyframe; a joint of the groups no keyframe names holds its start value.

Interpolation: each joint is a piecewise quintic, each piece the Hermite quintic between two key
poses with position, velocity and acceleration fixed at both ends. The thesis asks for
fourth-order interpolation to limit the jerk; a quartic cannot meet those six end conditions,
the quintic can, so position, velocity and acceleration are continuous everywhere and the jerk
is bounded (smooth inside each piece). At each key pose the acceleration is 0 and the velocity is
0 at the start, the end, a `stop` key and wherever the joint turns back (so a joint never
overshoots a key pose, hence never leaves the limits the key poses respect); elsewhere it is the
harmonic mean of the two neighbouring slopes, which keeps every monotone stretch monotone
(the quintic with zero end accelerations is monotone while both end velocities are at most twice
the piece's mean slope, and the harmonic mean of two slopes is at most twice the smaller one).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, FiniteFloat

from lowlevel.config_files import ConfigError, KeyPath, LoadedYaml, parse_yaml, read_yaml, validate
from lowlevel.joints import JOINT_SLOTS
from supervisor.client import SupervisorClient
from supervisor.otg import limits_from_mjcf
from supervisor.requests import GROUP_NAMES, GROUPS, MAX_POINTS
from supervisor.robot_model import RobotModel

#: Sampling period of the trajectory sent to the supervisor, which interpolates between points and
#: then limits velocity, acceleration and jerk itself: 20 ms keeps a motion of up to 8 s within
#: one request (MAX_POINTS) and follows the quintics to well under a millimetre at the hand.
DEFAULT_PERIOD_S = 0.02

#: Resolution at which a motion's peak speed, acceleration and jerk are checked against the limits.
_CHECK_STEP_S = 0.002

GroupName = Literal[GROUP_NAMES]  # type: ignore[valid-type]


class _Strict(BaseModel):
    # strict: a quoted "1.5" or `yes` in a hand-written file is a mistake, not a number or a flag.
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class KeyPoseSpec(_Strict):
    time_s: Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
    joints: Annotated[dict[str, FiniteFloat], Field(min_length=1)]
    stop: bool = False


class KeyframeFile(_Strict):
    name: Annotated[str, Field(min_length=1, max_length=64)]
    description: str = ""
    groups: Annotated[list[GroupName], Field(min_length=1)]
    keyframes: Annotated[list[KeyPoseSpec], Field(min_length=1, max_length=MAX_POINTS)]


KNOWN_KEYS: dict[KeyPath, list[str]] = {
    (): list(KeyframeFile.model_fields),
    ("keyframes",): list(KeyPoseSpec.model_fields),
}


@dataclass(frozen=True)
class JointTrajectory:
    """Sampled motion: times (n,), and positions, velocities, accelerations (n, k) by joint_names."""

    times_s: np.ndarray
    joint_names: tuple[str, ...]
    positions: np.ndarray
    velocities: np.ndarray
    accelerations: np.ndarray

    def postures(self, joints: Sequence[str] | None = None) -> list[dict[str, float]]:
        names = self.joint_names if joints is None else tuple(joints)
        cols = [self.joint_names.index(j) for j in names]
        return [{j: float(row[c]) for j, c in zip(names, cols)} for row in self.positions]

    def for_groups(self, groups: Sequence[str]) -> tuple[list[float], list[dict[str, float]]]:
        """(times, postures) of the groups' joints, the arguments of `SupervisorClient.trajectory`."""
        joints: list[str] = []
        for group in groups:
            if group not in GROUPS:
                raise ValueError(f"unknown joint group {group!r}; groups: {', '.join(GROUP_NAMES)}")
            missing = [j for j in GROUPS[group] if j not in self.joint_names]
            if missing:
                raise ValueError(f"the trajectory does not move {group} (no {', '.join(missing)})")
            joints += GROUPS[group]
        return [float(t) for t in self.times_s], self.postures(joints)


class QuinticSpline:
    """Piecewise quintic through knots (m,) with values (m, k), velocities (m, k), zero accelerations."""

    def __init__(self, knots: np.ndarray, values: np.ndarray, velocities: np.ndarray):
        self.knots = np.asarray(knots, dtype=float)
        self.values = np.asarray(values, dtype=float)
        self.velocities = np.asarray(velocities, dtype=float)
        if np.any(np.diff(self.knots) <= 0):
            raise ValueError("spline knots must increase strictly")
        h = np.diff(self.knots)[:, None]
        dp = np.diff(self.values, axis=0)
        v0, v1 = self.velocities[:-1] * h, self.velocities[1:] * h
        # The Hermite quintic on tau in [0, 1] with zero end accelerations: p = c0 + c1 tau + c3 tau^3 + ...
        self._c = np.stack(
            [
                self.values[:-1],
                v0,
                np.zeros_like(v0),
                10 * dp - 6 * v0 - 4 * v1,
                -15 * dp + 8 * v0 + 7 * v1,
                6 * dp - 3 * v0 - 3 * v1,
            ]
        )  # (6, pieces, k)

    @property
    def duration_s(self) -> float:
        return float(self.knots[-1])

    def evaluate(self, t: np.ndarray, derivative: int = 0) -> np.ndarray:
        """Position (0), velocity (1), acceleration (2) or jerk (3) at times t, shape (len(t), k).
        Before the first knot and after the last the spline holds its end value, at rest."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if not np.all(np.isfinite(t)):
            raise ValueError("times must be finite")
        piece = np.clip(np.searchsorted(self.knots, t, side="right") - 1, 0, len(self.knots) - 2)
        h = (self.knots[piece + 1] - self.knots[piece])[:, None]
        tau = np.clip((t - self.knots[piece]) / h[:, 0], 0.0, 1.0)[:, None]
        c = self._c[:, piece, :]  # (6, n, k)
        out = np.zeros((len(t), self.values.shape[1]))
        for power in range(derivative, 6):
            factor = math.factorial(power) / math.factorial(power - derivative)
            out += factor * c[power] * tau ** (power - derivative)
        out /= h**derivative
        outside = (t < self.knots[0]) | (t > self.knots[-1])
        if derivative and outside.any():
            out[outside] = 0.0
        return out


def _knot_velocities(knots: np.ndarray, values: np.ndarray, stops: np.ndarray) -> np.ndarray:
    v = np.zeros_like(values)
    slopes = np.diff(values, axis=0) / np.diff(knots)[:, None]
    s0, s1 = slopes[:-1], slopes[1:]
    same_way = s0 * s1 > 0
    with np.errstate(divide="ignore", invalid="ignore"):
        harmonic = np.where(same_way, 2.0 * s0 * s1 / (s0 + s1), 0.0)
    v[1:-1] = np.where(stops[1:-1, None], 0.0, harmonic)
    return v


@dataclass(frozen=True)
class KeyframeMotion:
    """A loaded keyframe file: key times (K,), the joints each key names, and the groups moved."""

    name: str
    description: str
    groups: tuple[str, ...]
    times_s: np.ndarray
    poses: tuple[dict[str, float], ...]  # as written: each key names some joints
    stops: tuple[bool, ...]
    source: str = "<keyframes>"

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j for g in self.groups for j in GROUPS[g])

    @property
    def duration_s(self) -> float:
        return float(self.times_s[-1])

    def key_table(self, start: Mapping[str, float]) -> np.ndarray:
        """(K+1, k) joint values at t = 0 (the start posture) and at each key, carried forward."""
        missing = [j for j in self.joint_names if j not in start]
        if missing:
            raise ValueError(f"{self.name}: the start posture lacks {', '.join(missing)}")
        bad = [j for j in self.joint_names if not math.isfinite(start[j])]
        if bad:
            raise ValueError(f"{self.name}: the start posture is not finite for {', '.join(bad)}")
        rows = [[float(start[j]) for j in self.joint_names]]
        for pose in self.poses:
            rows.append([pose.get(j, prev) for j, prev in zip(self.joint_names, rows[-1])])
        return np.array(rows)

    def spline(self, start: Mapping[str, float]) -> QuinticSpline:
        knots = np.concatenate([[0.0], self.times_s])
        values = self.key_table(start)
        stops = np.array([True, *self.stops[:-1], True])  # at rest at the start and at the end
        return QuinticSpline(knots, values, _knot_velocities(knots, values, stops))

    def trajectory(
        self, start: Mapping[str, float], period_s: float = DEFAULT_PERIOD_S, robot: RobotModel | None = None
    ) -> JointTrajectory:
        """The motion sampled every period_s from t = period_s to the end (the supervisor starts
        from the current posture at t = 0 itself). With a robot model, a motion over a joint's
        speed, acceleration or jerk limit (the supervisor's) is a ValueError naming the joint."""
        if not (period_s > 0 and math.isfinite(period_s)):
            raise ValueError(f"period_s must be a positive period, got {period_s!r}")
        spline = self.spline(start)
        n = int(math.ceil(self.duration_s / period_s - 1e-9))
        if n > MAX_POINTS:
            raise ValueError(
                f"{self.name}: {n} points at {period_s} s exceed one request's {MAX_POINTS}; "
                f"use a period of at least {self.duration_s / MAX_POINTS:.3f} s"
            )
        times = period_s * np.arange(1, n + 1)
        times[-1] = self.duration_s
        if robot is not None:
            _check_dynamics(self.name, spline, self.joint_names, robot)
        return JointTrajectory(
            times, self.joint_names, spline.evaluate(times), spline.evaluate(times, 1), spline.evaluate(times, 2)
        )


def _check_dynamics(name: str, spline: QuinticSpline, joint_names: Sequence[str], robot: RobotModel) -> None:
    """The supervisor shapes a motion over its joints' speed, acceleration or jerk limits (it would
    no longer be the motion written), so a keyframe file that asks for one is refused here."""
    limits = limits_from_mjcf(robot.mjcf_path, joint_names)
    t = np.arange(0.0, spline.duration_s + _CHECK_STEP_S, _CHECK_STEP_S)
    checks = (
        (1, "speed", "rad/s", limits.v_max),
        (2, "acceleration", "rad/s^2", limits.a_max),
        (3, "jerk", "rad/s^3", limits.j_max),
    )
    for derivative, what, unit, bound in checks:
        ratio = np.abs(spline.evaluate(t, derivative)) / np.asarray(bound)
        k, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
        if ratio[k, j] > 1.0:
            raise ValueError(
                f"{name}: {joint_names[j]} would need a {what} of {ratio[k, j] * bound[j]:.2f} {unit} "
                f"at t = {t[k]:.2f} s, over its {bound[j]:.2f} {unit}; give the keyframes more time"
            )


def _checked(doc: LoadedYaml, spec: KeyframeFile, robot: RobotModel | None) -> KeyframeMotion:
    """The checks pydantic cannot make: times in order, joints known and in the groups, limits."""
    problems: list[str] = []
    if len(set(spec.groups)) != len(spec.groups):
        problems.append(f"{doc.where(('groups',))}: groups: a group is listed twice (got {spec.groups})")
    allowed = {j for g in spec.groups for j in GROUPS[g]}
    prev = 0.0
    for i, key in enumerate(spec.keyframes):
        here = ("keyframes", i)
        if key.time_s <= prev:
            problems.append(
                f"{doc.where(here + ('time_s',))}: keyframes.{i}.time_s: must be later than "
                f"{prev:g} s (the previous keyframe, or the start) (got {key.time_s!r})"
            )
        prev = max(prev, key.time_s)
        for joint, value in key.joints.items():
            path = here + ("joints", joint)
            if joint not in JOINT_SLOTS:
                problems.append(f"{doc.where(path, key=True)}: keyframes.{i}.joints: unknown joint {joint!r}")
            elif joint not in allowed:
                problems.append(
                    f"{doc.where(path, key=True)}: keyframes.{i}.joints: {joint} is not in the groups {spec.groups}"
                )
            elif robot is not None:
                info = robot.joints[joint]
                if not info.lower <= value <= info.upper:
                    problems.append(
                        f"{doc.where(path)}: keyframes.{i}.joints.{joint}: outside its limits "
                        f"[{info.lower:.4f}, {info.upper:.4f}] rad (got {value!r})"
                    )
    if problems:
        raise ConfigError(doc.source, problems)
    return KeyframeMotion(
        spec.name,
        spec.description,
        tuple(spec.groups),
        np.array([k.time_s for k in spec.keyframes]),
        tuple(dict(k.joints) for k in spec.keyframes),
        tuple(k.stop for k in spec.keyframes),
        doc.source,
    )


def keyframes_from_doc(doc: LoadedYaml, robot: RobotModel | None = None) -> KeyframeMotion:
    """Validate a parsed keyframe document (with a robot model: joint limits too)."""
    return _checked(doc, validate(doc, KeyframeFile, KNOWN_KEYS), robot)


def load_keyframes(path: str | Path, robot: RobotModel | None = None) -> KeyframeMotion:
    """Read and validate a keyframe file; every problem comes back at once in a ConfigError."""
    return keyframes_from_doc(read_yaml(path), robot)


def keyframes_from_text(text: str, source: str = "<keyframes>", robot: RobotModel | None = None) -> KeyframeMotion:
    return keyframes_from_doc(parse_yaml(text, source), robot)


def play(
    client: SupervisorClient,
    motion: KeyframeMotion,
    start: Mapping[str, float],
    period_s: float = DEFAULT_PERIOD_S,
    robot: RobotModel | None = None,
    lease_s: float | None = None,
) -> dict[str, int]:
    """Send the motion through a SupervisorClient: one TRAJECTORY moving every group of the
    motion together (the supervisor judges the whole-body path they make, not each group's
    against the others frozen).

    The lease covers the whole motion (plus a second) so the groups are not released half way;
    returns each group's request sequence number (the one request's), to match the supervisor's answers.
    """
    traj = motion.trajectory(start, period_s, robot)
    lease = motion.duration_s + 1.0 if lease_s is None else lease_s
    groups = tuple(motion.groups)
    times, postures = traj.for_groups(groups)
    seq = client.trajectory(groups[0], times, postures, lease_s=lease, with_groups=groups[1:])
    return dict.fromkeys(groups, seq)
