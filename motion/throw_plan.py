"""Planning a throw (thesis 0.7): the pitch as a 200 Hz joint trajectory of the right arm, judged
before anything moves.

The pitch is three pieces, sampled every T_r: from rest at the wind-up pose, a quintic that arrives
on the velocity line at the line's speed; the velocity line (0.5.3, eqs 7 and 26-28), N periods of
the hand moving at V_d, which ends at the release point; and the follow-through, a quintic from the
release state to rest. Two ways to find the line and the poses around it:
- `keyframe` (0.7.4): the wind-up, release and follow-through key poses of a keyframe file; the
  line ends at the release pose's hand, its postures found backwards from that pose by the
  Jacobian-transpose IK, one point each period;
- `srm` (0.7.3): the line found in the sparse reachable map and followed by the Jacobian transpose
  (`motion.velocity_line`, eqs 26-28); the wind-up and follow-through poses are where the line's
  first and last joint velocities, kept for half the connecting piece's time, lead back and on.
The fingers are told to open `open_lead_s` before the line ends (negative: after it, for an arm
whose servos lag its references); the hand then decelerates, and the ball leaves it by physics.

Every sample is judged as the supervisor will judge the streamed reference: joint range and speed,
the stream's acceleration bound, self-collision, balance (COM and ZMP in the support polygon, the
throw's reaction included) and motor torque by inverse dynamics. The pieces around the line are
slowed (longer connecting times) until the torques fit; the line is the throw, so a line the motors
cannot make is refused (`ThrowRefused`) naming the joint, the torque it would need and its limit.
It plans and judges only: it sends nothing and reads no simulator state.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from motion.body_checks import BodyChecks, Stand
from motion.ik import robot_frame_configuration
from motion.jacobian_transpose import JacobianTransposeIK
from motion.keyframes import KeyframeMotion
from motion.srm import SparseReachableMap
from motion.velocity_line import DEFAULT_PERIOD_S, DEFAULT_POINT_TOLERANCE_M, NoVelocityLine, plan_velocity_line
from supervisor.loop import SupervisorConfig
from supervisor.requests import GROUPS
from supervisor.robot_model import RobotModel

Method = Literal["keyframe", "srm"]
ARM = "right_arm"
ARM_JOINTS = GROUPS[ARM]
#: The other arm swings against the throwing one (its shoulder pitch mirrors the right's, about
#: where each stands), as a pitcher's glove arm does: the arms' forward-backward reactions on the
#: body cancel, which keeps the ZMP near the middle of the feet through the wind-up's acceleration
#: and the follow-through's braking.
COUNTER_ARM = "left_arm"
PLAN_JOINTS = ARM_JOINTS + GROUPS[COUNTER_ARM]
_MIRRORED = {"LSP": "RSP"}
HAND_FRAME = "rightGrasp"
#: The key poses a keyframe throw file must name, in this order.
KEY_POSES = ("wind-up", "release", "follow-through")
#: The stream's acceleration bound is the supervisor's; a plan keeps this share of it, so the
#: supervisor never has to clamp (shape) the pitch, which would change the release speed.
STREAM_ACCEL_SHARE = 0.9
#: Joint speeds stay under this share of each motor's maximum, for the same reason.
SPEED_SHARE = 0.95
#: Each slower try lengthens the connecting pieces by this factor, up to MAX_SLOWDOWN.
SLOWDOWN_STEP = 1.25
MAX_SLOWDOWN = 3.0
#: The transpose law converges slowly on a badly conditioned arm: a point a period along a 5 m/s
#: line (25 mm) takes a few hundred steps to the line's 0.05 mm tolerance.
LINE_IK_ITERATIONS = 1000
MAX_OPEN_LEAD_S = 0.2
#: An srm throw's connecting pieces (s): into the line from rest, and from it to rest.
SRM_PIECES_S = (0.4, 0.4)


class ThrowRefused(ValueError):
    """A throw that cannot be made within the robot's limits; the message says which and by how much."""


@dataclass(frozen=True)
class ThrowRequest:
    """What to throw: by which method, and the release velocity (speed, elevation above the
    horizontal, direction from straight ahead, left positive) in the robot frame."""

    method: Method
    speed_m_s: float
    elevation_deg: float
    direction_deg: float = 0.0
    counter_swing: float = 1.0  # the left shoulder's pitch mirrors this share of the right's
    line_s: float = DEFAULT_PERIOD_S  # t_e of the velocity line
    open_lead_s: float = 0.0  # fingers told to open this long before the line ends (negative: after)

    def __post_init__(self) -> None:
        if self.method not in ("keyframe", "srm"):
            raise ValueError(f"throw method must be keyframe or srm, got {self.method!r}")
        for name in ("speed_m_s", "elevation_deg", "direction_deg", "counter_swing", "line_s", "open_lead_s"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"throw {name} must be finite, got {getattr(self, name)!r}")
        if self.speed_m_s <= 0 or self.line_s <= 0 or not abs(self.open_lead_s) <= MAX_OPEN_LEAD_S:
            raise ValueError(
                f"a throw needs a positive speed and line, and the fingers told to open within {MAX_OPEN_LEAD_S} s "
                f"of the release (got {self.speed_m_s!r} m/s, {self.line_s!r} s, {self.open_lead_s!r} s)"
            )

    @property
    def velocity(self) -> np.ndarray:
        """V_d in the robot frame (m/s)."""
        el, az = math.radians(self.elevation_deg), math.radians(self.direction_deg)
        return self.speed_m_s * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])


@dataclass(frozen=True)
class ThrowPlan:
    """The pitch sampled every `period_s` from the wind-up pose (t = 0, at rest) to the end of the
    follow-through (at rest): both arms' joints (the throwing arm's, then the counter-swinging
    one's), their velocities and accelerations."""

    request: ThrowRequest
    period_s: float
    joint_names: tuple[str, ...]
    positions: np.ndarray  # (n, 12) rad
    velocities: np.ndarray  # (n, 12) rad/s
    accelerations: np.ndarray  # (n, 12) rad/s^2
    release_index: int  # the sample where the line ends: the planned release
    open_index: int  # the first sample with the fingers told to open
    hand_velocity: np.ndarray  # (3,) m/s, the hand's velocity along the line (forward kinematics)
    peak_torque_ratio: float  # of the supervisor's allowed torque, the worst sample
    peak_torque_joint: str
    min_balance_margin_m: float  # the worst COM/ZMP margin in the shrunk support polygon
    slowdown: float  # how much the connecting pieces were lengthened to fit the torques
    stages_s: dict[str, tuple[float, float]] = field(default_factory=dict)

    @property
    def times_s(self) -> np.ndarray:
        return self.period_s * np.arange(len(self.positions))

    @property
    def duration_s(self) -> float:
        return self.period_s * (len(self.positions) - 1)

    def posture(self, index: int) -> dict[str, float]:
        return dict(zip(self.joint_names, map(float, self.positions[index]), strict=True))

    @property
    def windup(self) -> dict[str, float]:
        return self.posture(0)

    @property
    def end(self) -> dict[str, float]:
        return self.posture(len(self.positions) - 1)


def _quintic(
    q0: np.ndarray, v0: np.ndarray, q1: np.ndarray, v1: np.ndarray, duration: float, period: float
) -> np.ndarray:
    """Positions every period after t = 0, up to and including t = duration, of the quintic with
    the given end positions and velocities and zero end accelerations."""
    n = max(1, round(duration / period))
    h = n * period
    tau = (np.arange(1, n + 1) / n)[:, None]
    dp, a, b = q1 - q0, v0 * h, v1 * h
    c3, c4, c5 = 10 * dp - 6 * a - 4 * b, -15 * dp + 8 * a + 7 * b, 6 * dp - 3 * a - 3 * b
    return q0 + a * tau + c3 * tau**3 + c4 * tau**4 + c5 * tau**5


@dataclass(frozen=True)
class _Verdict:
    """A sampled pitch judged: the peak torque share and its joint, the least balance margin, and
    the first problem (None when every sample passes) and whether slower pieces could cure it."""

    peak: float
    joint: str
    least_margin_m: float
    problem: str | None = None
    slowing_helps: bool = False


@dataclass(frozen=True)
class _Line:
    postures: np.ndarray  # (N+1, 6) the arm along the line, in order
    hand: np.ndarray  # (N+1, 3) where the postures put the hand


class ThrowPlanner:
    """Plans and judges throws for one robot standing as `stand` says (the legs and the rest held)."""

    def __init__(self, robot: RobotModel, checks: BodyChecks | None = None, period_s: float = DEFAULT_PERIOD_S):
        self.robot = robot
        self.checks = checks if checks is not None else BodyChecks(robot)
        self.period_s = period_s
        self.stream_accel = STREAM_ACCEL_SHARE * SupervisorConfig().stream_accel_max_rad_s2
        info = [robot.joints[j] for j in PLAN_JOINTS]
        self._lower = np.array([j.lower for j in info])
        self._upper = np.array([j.upper for j in info])
        self._vmax = SPEED_SHARE * np.array([j.vmax for j in info])
        self._v_idx = np.array([j.v_indices[0] for j in info])
        self._ik = JacobianTransposeIK(robot, ARM_JOINTS, HAND_FRAME)

    # --- the line ----------------------------------------------------------------------------------

    def _keyframe_line(self, request: ThrowRequest, stand: Stand, release: Mapping[str, float]) -> _Line:
        """The line ending at the release pose's hand, solved backwards one period at a time."""
        q = robot_frame_configuration(self.robot, {**stand.posture, **release})
        q_idx = np.array([self.robot.joints[j].q_indices[0] for j in ARM_JOINTS])
        end = self._ik.position(q)
        steps = round(request.line_s / self.period_s)
        postures, hands = [q[q_idx].copy()], [end]
        for k in range(1, steps + 1):
            target = end - k * self.period_s * request.velocity
            result = self._ik.reach(q, target, DEFAULT_POINT_TOLERANCE_M, LINE_IK_ITERATIONS)
            if not result.converged:
                raise ThrowRefused(
                    f"the velocity line at {request.speed_m_s:g} m/s leaves the arm's reach "
                    f"{k * self.period_s:.3f} s before the release pose (the IK misses by "
                    f"{result.position_error_m * 1000:.1f} mm)"
                )
            q = result.q
            postures.append(q[q_idx].copy())
            hands.append(self._ik.position(q))
        return _Line(np.array(postures[::-1]), np.array(hands[::-1]))

    def _srm_line(self, request: ThrowRequest, srm: SparseReachableMap, seed: int) -> _Line:
        if tuple(srm.joint_names) != ARM_JOINTS:
            raise ValueError(f"the throw's map must be the {ARM} chain's, got {srm.chain}")
        try:
            line = plan_velocity_line(
                self.robot, srm, request.velocity, request.line_s, seed=seed, guard=self.checks.guard
            )
        except NoVelocityLine as err:
            raise ThrowRefused(str(err)) from None
        return _Line(line.postures, line.reached)

    # --- the pitch ---------------------------------------------------------------------------------

    def plan(
        self,
        request: ThrowRequest,
        stand: Stand,
        keyframes: KeyframeMotion | None = None,
        srm: SparseReachableMap | None = None,
        seed: int = 0,
        max_draws: int = 60,
    ) -> ThrowPlan:
        """The pitch for `request`, from its wind-up pose; ThrowRefused if no slowing of the
        pieces around the line keeps every sample within the supervisor's guarantees (srm: for
        none of `max_draws` lines drawn from the map, the thesis's redraw of L_d(0))."""
        if request.method == "keyframe":
            if keyframes is None:
                raise ValueError("a keyframe throw needs its keyframe file")
            poses, times = self._key_poses(keyframes)
            line = self._keyframe_line(request, stand, poses["release"])
            windup = np.array([poses["wind-up"][j] for j in ARM_JOINTS])
            follow = np.array([poses["follow-through"][j] for j in ARM_JOINTS])
            durations = (times["release"] - times["wind-up"], times["follow-through"] - times["release"])
            return self._fit(request, stand, line, windup, follow, durations)
        if srm is None:
            raise ValueError("an srm throw needs the right arm's sparse reachable map")
        reasons: dict[str, int] = {}
        for draw in range(max_draws):
            try:
                line = self._srm_line(request, srm, seed + draw)
                return self._fit(request, stand, line, None, None, SRM_PIECES_S)
            except ThrowRefused as err:
                why = str(err).split(" at t = ")[0].split(" would ")[0]
                reasons[why] = reasons.get(why, 0) + 1
        summary = ", ".join(f"{n}x {why}" for why, n in sorted(reasons.items(), key=lambda kv: -kv[1])[:4])
        raise ThrowRefused(
            f"no throw at {request.speed_m_s:g} m/s from {max_draws} lines drawn from the map (what stopped them: {summary})"
        )

    def _fit(
        self,
        request: ThrowRequest,
        stand: Stand,
        line: _Line,
        windup: np.ndarray | None,
        follow: np.ndarray | None,
        durations: tuple[float, float],
    ) -> ThrowPlan:
        """The pitch through `line`, its connecting pieces slowed until every sample passes."""
        dq = np.diff(line.postures, axis=0) / self.period_s
        vmax = self._vmax[: len(ARM_JOINTS)]
        if np.any(np.abs(dq) > vmax):
            k, j = np.unravel_index(int(np.argmax(np.abs(dq) / vmax)), dq.shape)
            raise ThrowRefused(
                f"the velocity line at {request.speed_m_s:g} m/s needs {ARM_JOINTS[j]} at "
                f"{abs(dq[k, j]):.2f} rad/s, over its {vmax[j] / SPEED_SHARE:.2f} rad/s"
            )
        hand_v = (line.hand[-1] - line.hand[0]) / request.line_s
        pitch_s, follow_s = durations
        worst: tuple[float, str] | None = None
        slowdown = 1.0
        while slowdown <= MAX_SLOWDOWN + 1e-9:
            plan, verdict = self._assemble(
                request, stand, line, windup, follow, pitch_s * slowdown, follow_s * slowdown, hand_v, slowdown
            )
            if verdict.problem is None:
                return plan
            if not verdict.slowing_helps:
                raise ThrowRefused(verdict.problem)
            if worst is None or verdict.peak < worst[0]:
                worst = (verdict.peak, verdict.problem)
            slowdown *= SLOWDOWN_STEP
        assert worst is not None
        raise ThrowRefused(f"{worst[1]}, even with the wind-up and follow-through slowed {MAX_SLOWDOWN:g}x")

    def _key_poses(self, motion: KeyframeMotion) -> tuple[dict[str, dict[str, float]], dict[str, float]]:
        if motion.groups != (ARM,) or len(motion.poses) != len(KEY_POSES):
            raise ValueError(
                f"{motion.source}: a throw's keyframes move {ARM} only, through {len(KEY_POSES)} key poses "
                f"({', '.join(KEY_POSES)})"
            )
        missing = [
            f"{name} lacks {j}"
            for name, p in zip(KEY_POSES, motion.poses, strict=True)
            for j in ARM_JOINTS
            if j not in p
        ]
        if missing:
            raise ValueError(
                f"{motion.source}: every key pose of a throw names all six arm joints ({'; '.join(missing)})"
            )
        return dict(zip(KEY_POSES, motion.poses, strict=True)), dict(
            zip(KEY_POSES, map(float, motion.times_s), strict=True)
        )

    def _assemble(
        self,
        request: ThrowRequest,
        stand: Stand,
        line: _Line,
        windup: np.ndarray | None,
        follow: np.ndarray | None,
        pitch_s: float,
        follow_s: float,
        hand_v: np.ndarray,
        slowdown: float,
    ) -> tuple[ThrowPlan, _Verdict]:
        T = self.period_s
        v_first = (line.postures[1] - line.postures[0]) / T
        v_last = (line.postures[-1] - line.postures[-2]) / T
        # srm: the poses a connecting quintic reaches with mean speed half the end speed (its
        # monotone bound), so each joint runs one way into and out of the line.
        q_w = windup if windup is not None else line.postures[0] - v_first * pitch_s / 2
        q_f = follow if follow is not None else line.postures[-1] + v_last * follow_s / 2
        a_pos = _quintic(q_w, np.zeros(6), line.postures[0], v_first, pitch_s, T)
        f_pos = _quintic(line.postures[-1], v_last, q_f, np.zeros(6), follow_s, T)
        right = np.vstack([q_w[None], a_pos, line.postures[1:], f_pos])
        left = np.tile([stand.posture.get(j, 0.0) for j in GROUPS[COUNTER_ARM]], (len(right), 1))
        for joint, mirror in _MIRRORED.items():
            col, src = GROUPS[COUNTER_ARM].index(joint), ARM_JOINTS.index(mirror)
            left[:, col] -= request.counter_swing * (right[:, src] - stand.posture.get(mirror, 0.0))
        positions = np.hstack([right, left])
        # The stream's velocity is the difference of consecutive references, and so its acceleration.
        velocities = np.vstack([np.zeros((1, len(PLAN_JOINTS))), np.diff(positions, axis=0) / T])
        accelerations = np.vstack([np.zeros((1, len(PLAN_JOINTS))), np.diff(velocities, axis=0) / T])
        release = len(a_pos) + len(line.postures) - 1
        n_line = len(line.postures) - 1
        verdict = self._judge(positions, velocities, accelerations, stand)
        stages = {
            "wind-up": (0.0, 0.0),
            "pitch": (0.0, (release - n_line) * T),
            "release": ((release - n_line) * T, release * T),
            "follow-through": (release * T, (len(positions) - 1) * T),
        }
        plan = ThrowPlan(
            request,
            T,
            PLAN_JOINTS,
            positions,
            velocities,
            accelerations,
            release,
            release - round(request.open_lead_s / T),
            hand_v,
            verdict.peak,
            verdict.joint,
            verdict.least_margin_m,
            slowdown,
            stages,
        )
        return plan, verdict

    def _judge(
        self, positions: np.ndarray, velocities: np.ndarray, accelerations: np.ndarray, stand: Stand
    ) -> _Verdict:
        """Every sample as the supervisor will judge the streamed reference it becomes."""
        over = np.maximum(positions - self._upper, self._lower - positions)
        if np.any(over > 0):
            k, j = np.unravel_index(int(np.argmax(over)), over.shape)
            return _Verdict(
                math.inf,
                PLAN_JOINTS[j],
                math.nan,
                f"{PLAN_JOINTS[j]} would reach {positions[k, j]:.3f} rad at t = {k * self.period_s:.2f} s, "
                f"outside [{self._lower[j]:.3f}, {self._upper[j]:.3f}] rad",
            )
        fast = np.abs(velocities) / self._vmax
        if np.any(fast > 1.0):
            k, j = np.unravel_index(int(np.argmax(fast)), fast.shape)
            return _Verdict(
                math.inf,
                PLAN_JOINTS[j],
                math.nan,
                f"{PLAN_JOINTS[j]} would need {abs(velocities[k, j]):.2f} rad/s at t = {k * self.period_s:.2f} s",
                True,
            )
        accel = np.abs(accelerations) / self.stream_accel
        if np.any(accel > 1.0):
            k, j = np.unravel_index(int(np.argmax(accel)), accel.shape)
            return _Verdict(
                math.inf,
                PLAN_JOINTS[j],
                math.nan,
                f"{PLAN_JOINTS[j]} would need {abs(accelerations[k, j]):.1f} rad/s^2 at t = {k * self.period_s:.2f} s, "
                f"over the {self.stream_accel:.0f} rad/s^2 a streamed reference may change by",
                True,
            )
        checks = self.checks
        torque, balance = checks.torque, checks.balance
        peak, peak_joint, least = 0.0, "", math.inf
        previous = None
        for k in range(len(positions)):
            posture = dict(zip(PLAN_JOINTS, map(float, positions[k]), strict=True))
            q = checks.configuration(stand, posture)
            if previous is not None:
                hit = checks.guard.check_motion(previous, q)
                if hit is not None:
                    a, b = hit[1]
                    return _Verdict(
                        math.inf, "", math.nan, f"{a} and {b} would collide at t = {k * self.period_s:.2f} s"
                    )
            previous = q
            v = np.zeros(self.robot.model.nv)
            a = np.zeros(self.robot.model.nv)
            v[self._v_idx], a[self._v_idx] = velocities[k], accelerations[k]
            vq, aq = balance.supported_motion(q, v, a, stand.feet)
            report = balance.check(q, vq, aq, stand.feet)
            refusal = balance.refusal(report)
            if refusal is not None:
                return _Verdict(peak, peak_joint, least, f"balance at t = {k * self.period_s:.2f} s: {refusal}", True)
            least = min(least, report.com_margin_m, report.zmp_margin_m)
            tau = torque.torques(q, vq, aq, stand.feet)
            share = tau.max_ratio / tau.margin
            if share > peak:
                peak, peak_joint = share, tau.joint
            if not tau.within_limits:
                rating = self.robot.joints[tau.joint].tau_max
                return _Verdict(
                    share,
                    tau.joint,
                    least,
                    f"{tau.joint} would need {abs(tau.torques[tau.joint]):.1f} N m at t = {k * self.period_s:.2f} s "
                    f"against its {tau.margin * rating:.1f} N m allowed ({tau.margin:.0%} of {rating:g} N m)",
                    True,
                )
        return _Verdict(peak, peak_joint, least)
