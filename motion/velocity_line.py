"""The thesis's end-effector velocity line (0.5.3-0.5.4, eqs 3-17; 0.7.3, eqs 26-28): what a throw needs.

The hand must move at a chosen velocity V_d for t_e = N T_r (T_r the command period). The line is
L_d(n) = n T_r V_d + L_d(0), n = 0..N (eq. 7), with L_d(0) a random point of the sparse reachable
map (eq. 9/26), whose posture is known (eq. 15). Every point must lie within d of the map
(eq. 28); if one does not, a new L_d(0) is drawn. Then the postures are found point by point with
the Jacobian-transpose IK (eqs 16-17/27), each started from the previous point's posture; here
each point is iterated to a tolerance, because one transpose step does not land on it and the
velocity is the difference of consecutive points. A line is also redrawn when a posture leaves
the joint limits, moves a joint faster than its limit, or collides (0.7.3: "each pose in the
trajectory is checked against the collision model").

What it must not do: play the line. It returns timed postures; the caller sends them as a
TRAJECTORY through the supervisor (after a setup motion to the first posture, thesis 0.5.5).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from motion.jacobian_transpose import JacobianTransposeIK
from motion.srm import SparseReachableMap
from supervisor.robot_model import RobotModel
from supervisor.self_collision import SelfCollisionGuard

DEFAULT_PERIOD_S = 0.005  # T_r: Hubo-Ach's 200 Hz command period
#: Per-point IK tolerance: the velocity between points is (x_{n+1} - x_n) / T_r, so a point error
#: e moves it by up to 2 e / T_r; 0.05 mm keeps a 1 m/s line at 200 Hz within 2 %.
DEFAULT_POINT_TOLERANCE_M = 5e-5


class NoVelocityLine(RuntimeError):
    """No start point drawn from the map gave a line that is reachable, collision-free and within limits."""


@dataclass(frozen=True)
class VelocityLine:
    """A solved line: the commanded points, the postures that reach them and how they were found."""

    times_s: np.ndarray  # (N+1,) n T_r
    points: np.ndarray  # (N+1, 3) L_d(n), robot frame
    postures: np.ndarray  # (N+1, k) the chain's joints, rad
    joint_names: tuple[str, ...]
    reached: np.ndarray  # (N+1, 3) where the postures put the end-effector (forward kinematics)
    velocity_m_s: np.ndarray  # V_d
    start_index: int  # the SRM sample that gave L_d(0)
    draws: int  # how many L_d(0) were drawn

    def velocities(self) -> np.ndarray:
        """End-effector velocity over each period, from the postures (m/s, (N, 3))."""
        return np.diff(self.reached, axis=0) / np.diff(self.times_s)[:, None]

    def trajectory(self, start_time_s: float = 0.0) -> tuple[list[float], list[dict[str, float]]]:
        """(times, postures by name) for `SupervisorClient.trajectory`, the line starting at start_time_s."""
        times = [start_time_s + float(t) for t in self.times_s]
        return times, [dict(zip(self.joint_names, map(float, row))) for row in self.postures]


def plan_velocity_line(
    robot: RobotModel,
    srm: SparseReachableMap,
    velocity_m_s: np.ndarray,
    duration_s: float,
    *,
    period_s: float = DEFAULT_PERIOD_S,
    d: float = 0.02,
    seed: int = 0,
    max_draws: int = 200,
    tolerance_m: float = DEFAULT_POINT_TOLERANCE_M,
    max_iterations: int = 100,
    guard: SelfCollisionGuard | None = None,
) -> VelocityLine:
    """A line at `velocity_m_s` (robot frame) for `duration_s` (a whole number of periods) in the map."""
    v_d = np.asarray(velocity_m_s, dtype=float)
    if v_d.shape != (3,) or not np.all(np.isfinite(v_d)) or np.linalg.norm(v_d) == 0:
        raise ValueError(f"V_d must be a finite, non-zero 3-vector (m/s), got {np.asarray(velocity_m_s).tolist()}")
    if not (period_s > 0 and math.isfinite(period_s)):
        raise ValueError(f"T_r must be a positive period, got {period_s!r}")
    if not (duration_s > 0 and math.isfinite(duration_s)):
        raise ValueError(f"t_e must be a positive duration, got {duration_s!r}")
    steps = round(duration_s / period_s)
    if steps < 1 or abs(steps * period_s - duration_s) > 1e-9 * max(1.0, duration_s):
        raise ValueError(f"t_e = {duration_s} s is not a whole multiple of T_r = {period_s} s")
    if not (d > 0 and math.isfinite(d)) or max_draws < 1:
        raise ValueError("d must be a positive distance and max_draws at least 1")
    guard = guard or SelfCollisionGuard(robot)
    ik = JacobianTransposeIK(robot, srm.joint_names, srm.frame)
    vmax = np.array([robot.joints[j].vmax for j in srm.joint_names])
    q_idx = np.array([robot.joints[j].q_indices[0] for j in srm.joint_names])
    times = period_s * np.arange(steps + 1)
    offsets = times[:, None] * v_d[None, :]  # eq. 7 without L_d(0)
    rng = np.random.default_rng(seed)
    rejected = {"off the map": 0, "IK did not converge": 0, "too fast for a joint": 0, "self-collision": 0}

    for draw in range(1, max_draws + 1):
        start = int(rng.integers(len(srm)))
        points = srm.positions[start] + offsets
        if not srm.within(points[1:], d).all():  # eq. 28 for every later point
            rejected["off the map"] += 1
            continue
        q = srm.configuration(start)
        postures, reached = [q[q_idx].copy()], [ik.position(q)]
        for x_g in points[1:]:
            result = ik.reach(q, x_g, tolerance_m, max_iterations)
            reason = None
            if not result.converged:
                reason = "IK did not converge"
            elif np.any(np.abs(result.q[q_idx] - q[q_idx]) > vmax * period_s):
                reason = "too fast for a joint"
            elif guard.first_collision(result.q) is not None:
                reason = "self-collision"
            if reason is not None:
                rejected[reason] += 1
                break
            q = result.q
            postures.append(q[q_idx].copy())
            reached.append(ik.position(q))
        else:
            return VelocityLine(times, points, np.array(postures), srm.joint_names, np.array(reached), v_d, start, draw)
    why = ", ".join(f"{n} {reason}" for reason, n in rejected.items() if n)
    raise NoVelocityLine(
        f"no line at {v_d.tolist()} m/s for {duration_s} s within d = {d} m of the "
        f"{srm.chain} map in {max_draws} draws ({why})"
    )
