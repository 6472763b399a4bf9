"""Joint-space online trajectory generation with ruckig: one jerk-limited update per 200 Hz cycle.

Turns each cycle's joint goal (position, optionally velocity) into the next reference that
respects the joints' velocity, acceleration and jerk limits, re-planning state to state whenever
the goal or the time scale changes. Also reads the per-joint limits from the robot's MJCF.

It must not use ruckig's waypoints (the community build computes them in a cloud service, and
no network is reachable) and must not rely on ruckig for the joint range: the community build
ignores `min_position`/`max_position`. The range is kept here instead: goals are clamped into
it, and every new trajectory's position extrema are checked against it (see `RuckigLimiter`).
It must not import MuJoCo: the MJCF is read as plain XML.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import ruckig
from numpy.typing import ArrayLike

from supervisor.tmp import joint_label, joint_vector, positive_scalar, positive_vector, time_scale_factor

#: How far (rad) a planned trajectory may stray past the range before it counts as leaving it:
#: ruckig's extrema carry float rounding of this order.
_RANGE_TOL = 1e-9
_RUCKIG_DOF = re.compile(r"dof:? (\d+)")


class LimiterError(RuntimeError):
    """The limiter could not compute a reference from its current state; nothing was changed.

    `joint` names the joint ruckig failed on ("" when it did not say); the state stays the one
    before the failed step, so the caller can hold the last reference and reset from it.
    """

    def __init__(self, joint: str, reason: str) -> None:
        super().__init__(f"{joint + ': ' if joint else ''}{reason}")
        self.joint = joint
        self.reason = reason


@dataclass(frozen=True)
class JointLimits:
    """Per-joint limits, SI units (rad, rad/s, rad/s^2, rad/s^3); every array has one entry per joint.

    `tau_max` (N m) is carried for the torque guard and not enforced by the limiters.
    """

    q_min: np.ndarray
    q_max: np.ndarray
    v_max: np.ndarray
    a_max: np.ndarray
    j_max: np.ndarray
    names: tuple[str, ...] | None = None
    tau_max: np.ndarray | None = None

    def __post_init__(self) -> None:
        names = None if self.names is None else tuple(self.names)
        v = positive_vector("v_max", self.v_max, names=names)
        n = v.size
        if names is not None and len(names) != n:
            raise ValueError(f"names has {len(names)} entries for {n} joints")
        fields: dict[str, np.ndarray | None] = {
            "v_max": v,
            "a_max": positive_vector("a_max", self.a_max, n, names),
            "j_max": positive_vector("j_max", self.j_max, n, names),
            "tau_max": None if self.tau_max is None else positive_vector("tau_max", self.tau_max, n, names),
        }
        lo, hi = (joint_vector(label, getattr(self, label), n, names).copy() for label in ("q_min", "q_max"))
        for label, bound in (("q_min", lo), ("q_max", hi)):
            bound.flags.writeable = False
            fields[label] = bound
        bad = np.flatnonzero(lo > hi)
        if bad.size:
            i = int(bad[0])
            raise ValueError(f"{joint_label(i, names)}: q_min {float(lo[i])!r} > q_max {float(hi[i])!r}")
        for label, value in fields.items():
            object.__setattr__(self, label, value)
        object.__setattr__(self, "names", names)

    @property
    def dofs(self) -> int:
        return int(self.v_max.size)

    def check_in_range(self, label: str, q: np.ndarray) -> None:
        """ValueError naming the first joint of `q` outside [q_min, q_max], its value and range."""
        out = np.flatnonzero((q < self.q_min) | (q > self.q_max))
        if out.size:
            i = int(out[0])
            raise ValueError(
                f"{label} of {joint_label(i, self.names)} is {float(q[i])!r}, outside its "
                f"range [{float(self.q_min[i])!r}, {float(self.q_max[i])!r}]"
            )


@dataclass(frozen=True)
class ClassDynamics:
    """Default acceleration (rad/s^2) and jerk (rad/s^3) limits for one MJCF joint class."""

    a_max: float
    j_max: float


#: Defaults per MJCF joint class. The model's vmax (OpenRAVE `maxvel`, 3.6-18 rad/s) is a motor
#: figure, far faster than a 40 kg humanoid should move whole limbs, so these accelerations are
#: what bounds ordinary motions; each jerk gives a 0.1 s (legs, waist, arms) or shorter ramp to
#: full acceleration, which keeps the ZMP from jumping. Rationale per class:
#: - waist 3 rad/s^2, 30 rad/s^3: it swings the whole upper body (~18 kg, the largest yaw inertia);
#: - leg 4 rad/s^2, 40 rad/s^3: a 1 rad hip or knee move takes ~1 s rest to rest, slow enough for
#:   the balance guard and the ankle controller to keep the ZMP in the support polygon;
#: - arm 8 rad/s^2, 80 rad/s^3: ~3 kg per arm, reaching and valve turning, ~0.7 s for 1 rad;
#: - wrist 12 rad/s^2, 150 rad/s^3: hand and valve load only, 9 N m motors;
#: - neck 10 rad/s^2, 100 rad/s^3: a light head, but the RGB-D camera blurs under fast jerks;
#: - finger 20 rad/s^2, 400 rad/s^3: a few grams per phalanx; closing 1.6 rad takes ~0.6 s,
#:   slow enough for the grasp to settle on contact friction.
CLASS_DYNAMICS: Mapping[str, ClassDynamics] = {
    "waist": ClassDynamics(a_max=3.0, j_max=30.0),
    "leg": ClassDynamics(a_max=4.0, j_max=40.0),
    "arm": ClassDynamics(a_max=8.0, j_max=80.0),
    "wrist": ClassDynamics(a_max=12.0, j_max=150.0),
    "neck": ClassDynamics(a_max=10.0, j_max=100.0),
    "finger": ClassDynamics(a_max=20.0, j_max=400.0),
}


def limits_from_mjcf(
    path: str | Path, joint_names: Sequence[str], class_dynamics: Mapping[str, ClassDynamics] = CLASS_DYNAMICS
) -> JointLimits:
    """Limits of `joint_names` read from an MJCF file with xml.etree (no MuJoCo).

    A name is a joint, or an actuator whose joint is used (the model's fingers: `RF1` drives
    `RF1_k1`). Range comes from the joint's `range` (in the compiler's angle unit), v_max and
    tau_max from its `user="vmax tau"`, a_max and j_max from its class (the joint's `class`, else
    the nearest `childclass` above it) through `class_dynamics`. Only attributes written on the
    joint element are read, not values inherited from `<default>`: a missing one is a ValueError.
    """
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ValueError(f"{path}: not well-formed XML: {exc}") from None
    compiler = root.find("compiler")
    degrees = compiler is None or compiler.get("angle", "degree") == "degree"
    worldbody = root.find("worldbody")
    if worldbody is None:
        raise ValueError(f"{path}: no <worldbody>")
    parent_of = {child: parent for parent in worldbody.iter() for child in parent}
    joints = {j.get("name"): j for j in worldbody.iter("joint") if j.get("name")}
    actuated = {a.get("name"): a.get("joint") for a in root.findall("actuator/*") if a.get("name") and a.get("joint")}

    def class_of(elem: ET.Element) -> str | None:
        if elem.get("class"):
            return elem.get("class")
        node = parent_of.get(elem)
        while node is not None:
            if node.get("childclass"):
                return node.get("childclass")
            node = parent_of.get(node)
        return None

    rows: list[tuple[float, float, float, float, float, float]] = []
    for name in joint_names:
        joint_name = name if name in joints else actuated.get(name)
        elem = joints.get(joint_name) if joint_name is not None else None
        if elem is None:
            raise ValueError(f"{path}: no joint or actuator named {name!r}")
        where = f"{path}: joint {joint_name!r}" + ("" if joint_name == name else f" (actuator {name!r})")
        try:
            lo, hi = (float(x) for x in elem.get("range", "").split())
        except ValueError:
            raise ValueError(f'{where} needs range="lo hi", got {elem.get("range")!r}') from None
        user = elem.get("user", "").split()
        try:
            vmax, tau = float(user[0]), float(user[1])
        except (IndexError, ValueError):
            raise ValueError(f'{where} needs user="vmax tau", got {elem.get("user")!r}') from None
        cls = class_of(elem)
        if cls is None or cls not in class_dynamics:
            raise ValueError(f"{where} has class {cls!r}; defaults exist for {sorted(class_dynamics)}")
        dyn = class_dynamics[cls]
        if degrees:
            lo, hi = np.deg2rad(lo), np.deg2rad(hi)
        rows.append((lo, hi, vmax, dyn.a_max, dyn.j_max, tau))
    table = np.array(rows, dtype=float).reshape(len(rows), 6)
    return JointLimits(
        q_min=table[:, 0],
        q_max=table[:, 1],
        v_max=table[:, 2],
        a_max=table[:, 3],
        j_max=table[:, 4],
        names=tuple(joint_names),
        tau_max=table[:, 5],
    )


def stop_speed(distance: np.ndarray, a_max: np.ndarray, j_max: np.ndarray, cycle_s: float) -> np.ndarray:
    """Highest speed from which a joint at zero acceleration, running on for one cycle, can stop
    within `distance` under a_max and j_max.

    The stopping distance from v is at most v^2 / (2 a) + v a / (2 j) (exact when braking reaches
    full deceleration, an over-estimate otherwise); one more cycle at v adds v cycle_s. Solving
    the quadratic for v gives the bound.
    """
    b = a_max / (2.0 * j_max) + cycle_s
    return a_max * (np.sqrt(b * b + 2.0 * np.maximum(distance, 0.0) / a_max) - b)


class RuckigLimiter:
    """Per-cycle jerk-limited reference generation for `dofs` joints with ruckig, state to state.

    Each `step` is one `Ruckig.update` from the state the previous cycle produced (its output
    passed back with `pass_to_input`), so a goal may change in any cycle. ruckig enforces the
    velocity, acceleration and jerk limits and synchronises the joints to arrive together.

    ruckig ignores position limits here, so the range is kept by this class:
    - goals are clamped into [q_min, q_max], and a goal velocity is capped so the joint can still
      stop inside the range from the goal state (`stop_speed`): zero at a bound;
    - ruckig runs on at the goal velocity forever once it reaches a moving goal, so when a moving
      goal is reached and no newer goal follows, the joint brakes to rest instead;
    - each new trajectory's position extrema are checked, because a synchronised or slowed-down
      trajectory can swing further past its goal than braking at the limits would (a time scale
      dropped mid-motion brakes at s^2 a_max). A plan that would leave the range is replanned
      unsynchronised with the full (unscaled) limits: the range outranks a slow-down request.
      What is still left over (e.g. from a `reset` state too fast to stop in range) is reported
      by `excursion`, for the supervisor to refuse or report.

    A time scale slows the motion it plans, not the braking of the motion under way: while a
    joint's state is beyond its scaled limits (a scale dropped mid-motion, a measured state after
    a push), its acceleration and jerk limits stay unscaled, so ruckig brakes it into s v_max at
    the full limits (braking 4 rad/s at s^2 a_max, s^3 j_max takes minutes for s = 0.02, past
    what ruckig can compute), unsynchronised; once its state is within the scaled limits its
    plan is fully scaled, and a plan within the limits keeps it there. Should ruckig still fail, the step is replanned
    unsynchronised at the full limits; if that fails too, `step` raises `LimiterError` naming the
    joint and leaves the state as it was.
    """

    def __init__(self, dofs: int, cycle_s: float, limits: JointLimits) -> None:
        if int(dofs) != dofs or dofs < 1:
            raise ValueError(f"dofs must be a positive integer, got {dofs!r}")
        if limits.dofs != dofs:
            raise ValueError(f"limits are for {limits.dofs} joints, not dofs={dofs}")
        self._dofs = int(dofs)
        self._cycle = positive_scalar("cycle_s", cycle_s)
        self._limits = limits
        self._otg = ruckig.Ruckig(self._dofs, self._cycle)
        self._inp = ruckig.InputParameter(self._dofs)
        self._out = ruckig.OutputParameter(self._dofs)
        self._zeros = [0.0] * self._dofs
        self._inp.target_acceleration = self._zeros
        self._written_limits: tuple[float, bytes] | None = None
        self._request: tuple[bytes, bytes, float, bytes] | None = None
        self._state_v = np.zeros(self._dofs)
        self._state_a = np.zeros(self._dofs)
        self._no_braking = np.zeros(self._dofs, dtype=bool)
        self._fallback = False
        self._coasting = False
        self._arrived_moving = False
        self._resting: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # at rest on the goal
        self._ready = False
        self._settled = False
        self._replanned = False
        self._excursion = np.zeros(self._dofs)
        self._failure, self._failed_joint = "", ""

    @property
    def dofs(self) -> int:
        return self._dofs

    @property
    def cycle_s(self) -> float:
        return self._cycle

    @property
    def limits(self) -> JointLimits:
        return self._limits

    @property
    def is_settled(self) -> bool:
        """True when the last step ended the motion at rest: on the goal, or braked to rest after
        reaching a moving goal that no newer goal followed."""
        return self._settled

    @property
    def replanned(self) -> bool:
        """True when the last step computed a new trajectory (new goal or time scale, or a brake)."""
        return self._replanned

    @property
    def excursion(self) -> np.ndarray:
        """Per joint, how far (rad) the current trajectory goes outside [q_min, q_max]; 0 inside."""
        return self._excursion.copy()

    def reset(self, q: ArrayLike, v: ArrayLike | None = None, a: ArrayLike | None = None) -> None:
        """Start from the state (q, v, a); v and a default to 0. q must lie in the range.

        A v or a beyond the limits is accepted (a measured state may be): ruckig brakes it first.
        """
        n, names = self._dofs, self._limits.names
        q = joint_vector("q", q, n, names)
        v = np.zeros(n) if v is None else joint_vector("v", v, n, names)
        a = np.zeros(n) if a is None else joint_vector("a", a, n, names)
        self._limits.check_in_range("q", q)
        self._otg.reset()
        self._inp.current_position = q.tolist()
        self._inp.current_velocity = v.tolist()
        self._inp.current_acceleration = a.tolist()
        self._state_v, self._state_a = v.copy(), a.copy()
        self._request = None
        self._coasting = self._arrived_moving = False
        self._resting = None
        self._ready = True
        self._settled = False
        self._replanned = False
        self._excursion = np.zeros(n)

    def step(
        self, goal_q: ArrayLike, goal_v: ArrayLike | None = None, time_scale: float = 1.0
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One cycle toward the goal: returns the new reference (q, v, a).

        `time_scale` s in (0, 1] runs with limits s v_max, s^2 a_max, s^3 j_max, and scales goal_v
        by s, so the same motion takes 1/s times as long (for the torque guard to slow it down).
        |goal_v| must not exceed v_max; near a bound it is capped (see the class). The goal's
        acceleration is taken as zero, so a streamed goal on a curved path is followed with a
        lag that grows with the path's acceleration. Bad input raises ValueError and changes
        nothing; a state ruckig cannot plan from raises `LimiterError` and changes nothing.
        """
        if not self._ready:
            raise RuntimeError("RuckigLimiter.step before reset(): the current state is unknown")
        lim, n = self._limits, self._dofs
        s = time_scale_factor(time_scale)
        target = np.minimum(np.maximum(joint_vector("goal_q", goal_q, n, lim.names), lim.q_min), lim.q_max)
        if goal_v is None:
            target_v = np.zeros(n)
        else:
            target_v = joint_vector("goal_v", goal_v, n, lim.names)
            fast = np.abs(target_v) > lim.v_max
            if np.count_nonzero(fast):
                i = int(np.argmax(fast))
                raise ValueError(
                    f"goal_v of {joint_label(i, lim.names)} is {float(target_v[i])!r}, "
                    f"beyond its v_max {float(lim.v_max[i])!r}"
                )
            a_s, j_s = lim.a_max * (s * s), lim.j_max * (s * s * s)
            target_v = np.clip(
                target_v * s,
                -stop_speed(target - lim.q_min, a_s, j_s, self._cycle),
                stop_speed(lim.q_max - target, a_s, j_s, self._cycle),
            )

        # Compared as bytes (exact, and cheaper than np.array_equal every cycle); adding 0.0
        # turns -0.0 into 0.0 so the two zeros are one request.
        braking = self._braking(s)
        request = ((target + 0.0).tobytes(), (target_v + 0.0).tobytes(), s, braking.tobytes())
        if request == self._request and self._resting is not None:
            # At rest on the goal, with the same goal: every next reference is this one.
            self._replanned = False
            q, v, a = self._resting
            return q.copy(), v.copy(), a.copy()
        if request != self._request:
            self._request = request
            self._coasting = False
            self._inp.control_interface = ruckig.ControlInterface.Position
            self._inp.target_position = target.tolist()
            self._inp.target_velocity = target_v.tolist()
            self._set_mode(fallback=False, time_scale=s, braking=braking)
        elif self._arrived_moving:
            # The moving goal was reached and no newer one came: brake to rest where the
            # velocity cap guarantees room, rather than run on at goal_v as ruckig would.
            self._coasting = True
            self._inp.control_interface = ruckig.ControlInterface.Velocity
            self._inp.target_velocity = self._zeros

        result = self._update()
        if result is None and not self._fallback:
            # The input has not been passed on yet, so this replans from the same state.
            self._set_mode(fallback=True, time_scale=1.0, braking=self._no_braking)
            result = self._update()
        if result is None:
            self._request = None  # the next step plans afresh
            raise LimiterError(self._failed_joint, f"ruckig could not plan from the current state ({self._failure})")
        self._replanned = bool(self._out.new_calculation)
        if self._replanned:
            excursion = self._plan_excursion()
            if excursion.any() and not self._fallback:
                self._set_mode(fallback=True, time_scale=1.0, braking=self._no_braking)
                result = self._update()
                if result is None:
                    self._request = None
                    raise LimiterError(
                        self._failed_joint, f"ruckig could not replan within the range ({self._failure})"
                    )
                excursion = self._plan_excursion()
            self._excursion = excursion

        out = self._out
        # ruckig lands on a goal at a bound to within a rounding error either side.
        q = np.minimum(np.maximum(np.fromiter(out.new_position, float, n), lim.q_min), lim.q_max)
        v = np.fromiter(out.new_velocity, float, n)
        a = np.fromiter(out.new_acceleration, float, n)
        out.pass_to_input(self._inp)
        self._state_v, self._state_a = v, a
        finished = result == ruckig.Result.Finished
        moving_goal = bool(np.count_nonzero(target_v) > 0)
        self._arrived_moving = finished and moving_goal and not self._coasting
        self._settled = finished and (self._coasting or not moving_goal)
        at_rest = self._settled and not (moving_goal or np.any(v) or np.any(a)) and np.array_equal(q, target)
        self._resting = (q.copy(), v.copy(), a.copy()) if at_rest else None
        return q, v, a

    def _braking(self, s: float) -> np.ndarray:
        """Per joint, whether its current state is beyond the limits scaled by `s`."""
        if s >= 1.0:
            return self._no_braking
        lim = self._limits
        return (np.abs(self._state_v) > s * lim.v_max) | (np.abs(self._state_a) > (s * s) * lim.a_max)

    def _set_mode(self, fallback: bool, time_scale: float, braking: np.ndarray) -> None:
        self._fallback = fallback
        # Joints braking at the full limits beside joints planned at the scaled ones cannot share
        # one duration (a braking joint stretched to a slowed one's time swings far past its
        # goal): until every joint is within its scaled limits, each arrives on its own.
        together = not fallback and not braking.any()
        self._inp.synchronization = ruckig.Synchronization.Time if together else ruckig.Synchronization.No
        written = (time_scale, braking.tobytes())
        if written != self._written_limits:  # a streamed goal keeps its scale: skip the copies
            lim = self._limits
            s_a = np.where(braking, 1.0, time_scale**2)
            s_j = np.where(braking, 1.0, time_scale**3)
            self._inp.max_velocity = (lim.v_max * time_scale).tolist()
            self._inp.max_acceleration = (lim.a_max * s_a).tolist()
            self._inp.max_jerk = (lim.j_max * s_j).tolist()
            self._written_limits = written

    def _update(self) -> ruckig.Result | None:
        """One ruckig update; None when it cannot plan (why in `_failure`, the joint in `_failed_joint`)."""
        try:
            result = self._otg.update(self._inp, self._out)
        except (ruckig.RuckigError, ValueError) as exc:
            # ValueError: the binding meets a result code its enum lacks (e.g. -101, duration).
            text = " ".join(str(exc).split())
            self._failure = text.split(" input:")[0][:200]
            match = _RUCKIG_DOF.search(text)
            self._failed_joint = "" if match is None else joint_label(int(match.group(1)), self._limits.names)
            return None
        if result not in (ruckig.Result.Working, ruckig.Result.Finished):
            self._failure, self._failed_joint = f"ruckig update: {result.name}", ""
            return None
        return result

    def _plan_excursion(self) -> np.ndarray:
        extrema = self._out.trajectory.position_extrema
        lo = np.fromiter((b.min for b in extrema), float, self._dofs)
        hi = np.fromiter((b.max for b in extrema), float, self._dofs)
        excursion = np.maximum(np.maximum(self._limits.q_min - lo, hi - self._limits.q_max), 0.0)
        excursion[excursion <= _RANGE_TOL] = 0.0
        return excursion
