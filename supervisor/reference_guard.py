"""The reference guard: every reference, and every requested path, against self-collision, balance
and torque, in that order, the first broken guarantee as a refusal naming what and by how much.

It judges, never commands: it changes no group, writes no channel, and must not import MuJoCo.
Between cycles it keeps the walk's recent velocities (its torque window), the figures of its last
check for the status, and what makes the same question cheaper without changing its answer (see
`check_reference`): the last posture found free of self-collision, the gravity map of the posture
held at rest, and the self-distance of the last posture it was computed for.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from lowlevel.joints import HUBO2PLUS_JOINTS
from supervisor.arbitration import Breach
from supervisor.balance import BalanceGuard, BalanceReport
from supervisor.requests import Guarantee, StreamPlan
from supervisor.robot_model import RobotModel
from supervisor.self_collision import SelfCollisionGuard
from supervisor.torque_guard import TorqueGuard, TorqueRefusal


@dataclass(frozen=True)
class Figures:
    """What the last reference check measured, for the supervisor's status (NaN: not judged)."""

    com_margin_m: float = math.nan
    zmp_margin_m: float = math.nan
    zmp_xy: tuple[float, float] = (math.nan, math.nan)
    capture_margin_m: float = math.nan
    max_torque_ratio: float = math.nan
    torque_joint: str = ""


@dataclass(frozen=True)
class Inputs:
    """The cycle's measured state the checks judge a reference in."""

    tilt: tuple[float, float]  # (roll, pitch) of the base from the IMU
    feet: tuple[str, ...]  # feet in contact (foot FT)


class ReferenceGuard:
    """Self-collision, balance and torque checks of references and paths, on one RobotModel."""

    def __init__(
        self,
        robot: RobotModel,
        collision: SelfCollisionGuard,
        balance: BalanceGuard,
        torque: TorqueGuard,
        motion_check_step_rad: float,
        period_s: float,
        walk_torque_window_s: float,
        status_every: int,
    ) -> None:
        self.robot, self.collision, self.balance, self.torque = robot, collision, balance, torque
        self.step_rad, self.period_s, self.status_every = motion_check_step_rad, period_s, status_every
        self.checking = Guarantee.NONE  # the guarantee being computed, named if it cannot be
        self.figures = Figures()
        model = robot.model
        # Each Hubo-Ach joint's value goes to one or more model coordinates (a finger's knuckles):
        # the scatter as index arrays, built once, since it runs several times every cycle.
        self._q_dst = np.array([i for j in HUBO2PLUS_JOINTS for i in robot.joints[j].q_indices], dtype=np.intp)
        self._q_src = np.array([k for k, j in enumerate(HUBO2PLUS_JOINTS) for _ in robot.joints[j].q_indices])
        self._v_dst = np.array([i for j in HUBO2PLUS_JOINTS for i in robot.joints[j].v_indices], dtype=np.intp)
        self._v_src = np.array([k for k, j in enumerate(HUBO2PLUS_JOINTS) for _ in robot.joints[j].v_indices])
        self._neutral = robot.neutral()
        self._zero_v = np.zeros(model.nv)
        self._v_history: deque[np.ndarray] = deque(maxlen=max(1, round(walk_torque_window_s / period_s)))
        self._free_joints: bytes | None = None  # the last posture found free of self-collision
        self._rest_key: tuple[bytes, tuple[str, ...]] | None = None  # the posture held at rest, its feet
        self._rest_map: np.ndarray | None = None  # its torque gravity map
        self._rest_cycles = 0  # cycles its balance figures have not been refreshed
        self._distance_key: bytes | None = None
        self._distance = math.nan

    # --- the model's view of a posture -----------------------------------------------------------

    def configuration(self, joints: np.ndarray, tilt: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
        """Pinocchio q for a 38-joint posture, the base tilted as given (yaw 0, at the origin)."""
        q = self._neutral.copy()
        if tilt != (0.0, 0.0):
            q[3:7] = tilt_quaternion(*tilt)
        q[self._q_dst] = np.asarray(joints, dtype=float)[self._q_src]
        return q

    def velocity_vector(self, joints_v: np.ndarray) -> np.ndarray:
        v = self._zero_v.copy()
        v[self._v_dst] = np.asarray(joints_v, dtype=float)[self._v_src]
        return v

    def uncomputable(self, err: Exception) -> Breach:
        """A check that could not be computed breaks its guarantee: named, with the error."""
        name = self.checking.name.lower().replace("_", "-") if self.checking is not Guarantee.NONE else "a"
        return Breach(self.checking, f"the {name} check could not be computed ({type(err).__name__}: {err})")

    # --- self-collision ----------------------------------------------------------------------------

    def _collision_free(self, joints: np.ndarray) -> tuple[str, str] | None:
        """First colliding pair of a posture, or None. Self-collision is a matter of the joints only
        (the base's pose moves every body alike), so postures are checked upright, and a posture
        identical to the last one found free is free."""
        key = np.asarray(joints, dtype=float).tobytes()
        if key == self._free_joints:
            return None
        pair = self.collision.first_collision(self.configuration(joints))
        if pair is None:
            self._free_joints = key
        return pair

    def self_distance(self, joints: np.ndarray) -> float:
        """Smallest self-distance of a posture (status only): computed again when the joints change."""
        key = np.asarray(joints, dtype=float).tobytes()
        if key != self._distance_key:
            self._distance, _ = self.collision.min_distance(self.configuration(joints))
            self._distance_key = key
        return self._distance

    # --- one reference ------------------------------------------------------------------------------

    def check_reference(
        self,
        q_next: np.ndarray,
        v: np.ndarray,
        a: np.ndarray,
        held: np.ndarray,
        inputs: Inputs,
        walk: StreamPlan | None,
        walk_zmp_margin: float,
    ) -> Breach | None:
        """The first guarantee the reference (q_next, v, a) breaks, reached from `held`, as a refusal;
        a check that cannot be computed refuses it too, naming that guarantee.

        Work whose answer cannot change is skipped, never a check: a posture identical to the last
        one found free of self-collision is free (self-collision depends on the joints alone); the
        reference held at rest is judged for torque by its gravity map (exact for any tilt, see
        `TorqueGuard.gravity_map`); and its balance cannot be refused, since a reference is vetoed
        for balance only when it is worse than holding, and at rest it is the held one (its margins
        are refreshed for the status every `status_every` cycles).
        """
        try:
            return self._check_reference(q_next, v, a, held, inputs, walk, walk_zmp_margin)
        except Exception as err:
            return self.uncomputable(err)

    def _check_reference(
        self,
        q_next: np.ndarray,
        v: np.ndarray,
        a: np.ndarray,
        held: np.ndarray,
        inputs: Inputs,
        walk: StreamPlan | None,
        walk_zmp_margin: float,
    ) -> Breach | None:
        self.checking = Guarantee.SELF_COLLISION
        pair = self._collision_free(q_next)
        # A step no joint takes further than the motion check's step has no point between its ends.
        if pair is None and float(np.max(np.abs(np.asarray(q_next) - held))) > self.step_rad:
            hit = self.collision.check_motion(
                self.configuration(held), self.configuration(q_next), self.step_rad, end_checked=True
            )
            pair = None if hit is None else hit[1]
        if pair is not None:
            return Breach(
                Guarantee.SELF_COLLISION,
                f"reference would bring {pair[0]} and {pair[1]} into contact",
                f"{pair[0]}-{pair[1]}",
            )
        self.checking = Guarantee.BALANCE
        # A walk knows which foot it swings: the FT threshold still counts a lifting foot as support.
        feet = walk.support if walk is not None else inputs.feet
        self._v_history.append(np.asarray(v, float))
        if walk is not None and len(self._v_history) == self._v_history.maxlen:
            a = (self._v_history[-1] - self._v_history[0]) / ((len(self._v_history) - 1) * self.period_s)
        at_rest = walk is None and not (np.any(v) or np.any(a)) and np.array_equal(q_next, held)
        if at_rest:
            return self._check_rest(q_next, inputs)
        self._rest_key = None
        q1 = self.configuration(q_next, inputs.tilt)
        vq, aq = self.balance.supported_motion(q1, self.velocity_vector(v), self.velocity_vector(a), feet)
        figures = Figures(zmp_margin_m=walk_zmp_margin)
        if walk is None:
            report = self.balance.check(q1, vq, aq, feet)
            figures = _balance_figures(report)
            refusal = self.balance.refusal(report)
            if refusal is not None and self._worse_than_holding(report, held, inputs):
                self.figures = _with_torque(figures, self.figures.max_torque_ratio, self.figures.torque_joint)
                return Breach(
                    Guarantee.BALANCE, refusal, "support polygon", min(report.com_margin_m, report.zmp_margin_m)
                )
        # A walk's balance was judged on its plan and the measured ZMP as the posture was streamed;
        # the stance margins mean nothing in single support.
        self.checking = Guarantee.TORQUE
        torque = self.torque.torques(q1, vq, aq, feet)
        self.figures = _with_torque(figures, torque.max_ratio, torque.joint)
        if not torque.within_limits:
            return _over_torque(torque.joint, torque.max_ratio, torque.margin)
        return None

    def _check_rest(self, q_next: np.ndarray, inputs: Inputs) -> Breach | None:
        key = (np.asarray(q_next, dtype=float).tobytes(), inputs.feet)
        fresh = key != self._rest_key
        if fresh or self._rest_cycles >= self.status_every:
            report = self.balance.check(
                self.configuration(q_next, inputs.tilt), self._zero_v, self._zero_v, inputs.feet
            )
            self.figures = _balance_figures(report)
            self._rest_cycles = 0
        self._rest_cycles += 1
        self.checking = Guarantee.TORQUE
        if fresh or self._rest_map is None:
            self._rest_map = self.torque.gravity_map(self.configuration(q_next), inputs.feet)
            self._rest_key = key
        rotation = pin.rpy.rpyToMatrix(inputs.tilt[0], inputs.tilt[1], 0.0)
        ratio, joint = self.torque.static_ratio(self._rest_map, rotation)
        self.figures = _with_torque(self.figures, ratio, joint)
        if ratio > self.torque.margin:  # TorqueReport.within_limits
            return _over_torque(joint, ratio, self.torque.margin)
        return None

    def _worse_than_holding(self, report: BalanceReport, held: np.ndarray, inputs: Inputs) -> bool:
        """A reference outside the margins is vetoed only if holding still would be better.

        After a push the robot can be off balance whatever is commanded; vetoing every reference
        then would freeze it and fight the ankle controller. What must never pass is a reference
        that takes it further out than holding the current one does.
        """
        now = self.balance.check(self.configuration(held, inputs.tilt), self._zero_v, self._zero_v, inputs.feet)
        if not now.feet_in_contact:
            return False
        return report.com_margin_m < now.com_margin_m - 1e-4 or report.zmp_margin_m < now.zmp_margin_m - 1e-4

    # --- a requested path ---------------------------------------------------------------------------

    def check_path(self, path: list[np.ndarray], inputs: Inputs, static_balance: bool) -> Breach | None:
        """Self-collision on every posture and between them, static balance and torque at each.

        While a walk streams the legs the static margins fail in every single support: another
        group's motion is then judged by the walk's measured-ZMP check as the walk goes on.
        """
        qs = [self.configuration(p, inputs.tilt) for p in path]
        upright = [self.configuration(p) for p in path]
        zero = self._zero_v
        for k in range(1, len(qs)):
            self.checking = Guarantee.SELF_COLLISION
            pair = self.collision.first_collision(upright[k])
            where = f"at point {k - 1}"
            if pair is None:
                hit = self.collision.check_motion(upright[k - 1], upright[k], self.step_rad, end_checked=True)
                pair, where = (None, "") if hit is None else (hit[1], f"on the way to point {k - 1}")
            if pair is not None:
                depth = self.collision.min_distance(upright[k])[0] if where.startswith("at") else 0.0
                return Breach(
                    Guarantee.SELF_COLLISION,
                    f"{pair[0]} and {pair[1]} would collide {where}",
                    f"{pair[0]}-{pair[1]}",
                    abs(depth),
                )
            self.checking = Guarantee.BALANCE
            report = self.balance.check(qs[k], zero, zero, inputs.feet)
            refusal = self.balance.refusal(report) if static_balance else None
            if refusal is not None:
                return Breach(Guarantee.BALANCE, f"{refusal} at point {k - 1}", "support polygon", report.com_margin_m)
            self.checking = Guarantee.TORQUE
            torque = self.torque.torques(qs[k], zero, zero, inputs.feet)
            if not torque.within_limits:
                return Breach(
                    Guarantee.TORQUE,
                    f"holding point {k - 1} needs {torque.max_ratio:.2f}x {torque.joint}'s allowed torque",
                    torque.joint,
                    torque.max_ratio,
                )
        return None

    def trajectory_time_scale(
        self, held: np.ndarray, times: np.ndarray, path: np.ndarray, inputs: Inputs
    ) -> float | Breach:
        """How much a trajectory must be slowed to keep every motor under its limit, or its refusal."""
        self.checking = Guarantee.TORQUE
        dt = np.diff(np.concatenate([[0.0], times]))
        v = np.diff(np.vstack([held, path]), axis=0) / dt[:, None]
        a = np.diff(np.vstack([np.zeros(len(held)), v]), axis=0) / dt[:, None]
        qs = np.array([self.configuration(p, inputs.tilt) for p in path])
        supported = [
            self.balance.supported_motion(q, self.velocity_vector(x), self.velocity_vector(y), inputs.feet)
            for q, x, y in zip(qs, v, a, strict=True)
        ]
        vs = np.array([s[0] for s in supported])
        as_ = np.array([s[1] for s in supported])
        try:
            return self.torque.time_scale_for(qs, vs, as_, inputs.feet)
        except TorqueRefusal as err:
            return Breach(Guarantee.TORQUE, str(err), err.report.joint, err.report.max_ratio)


def tilt_quaternion(roll: float, pitch: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the base rotation Ry(pitch) Rx(roll), yaw 0 (Pinocchio's rpyToMatrix order)."""
    sr, cr = math.sin(0.5 * roll), math.cos(0.5 * roll)
    sp, cp = math.sin(0.5 * pitch), math.cos(0.5 * pitch)
    return (sr * cp, cr * sp, -sr * sp, cr * cp)


def _balance_figures(report: BalanceReport) -> Figures:
    zmp = report.zmp_xy
    return Figures(
        com_margin_m=report.com_margin_m,
        zmp_margin_m=report.zmp_margin_m,
        zmp_xy=(float(zmp[0]), float(zmp[1])) if zmp is not None else (math.nan, math.nan),
        capture_margin_m=report.capture_margin_m,
    )


def _with_torque(figures: Figures, ratio: float, joint: str) -> Figures:
    return Figures(figures.com_margin_m, figures.zmp_margin_m, figures.zmp_xy, figures.capture_margin_m, ratio, joint)


def _over_torque(joint: str, ratio: float, margin: float) -> Breach:
    return Breach(
        Guarantee.TORQUE, f"{joint} would need {ratio:.2f} of its maximum torque (allowed {margin:.2f})", joint, ratio
    )
