"""IK, SRM and velocity-line figures: our QP IK against the thesis's Jacobian transpose, in one run.

Targets: 200 random reachable right-palm positions (random arm postures within the joint limits,
collision-free by the supervisor's guard, forward kinematics), in the robot frame; every solver
starts from the home posture and must come within 1 mm in at most MAX_ITERATIONS steps:
- QP arm: `WholeBodyIK` (pink tasks, daqp) on the right arm alone (6 DOF, fixed base);
- QP whole body: the same targets with the legs, waist, both arms and head (34 DOF), the feet held
  and the COM kept over the support polygon;
- QP arm, SRM seed: started from the nearest posture in the right arm's 20000-draw map;
- Jacobian transpose: the thesis's equations 10-17 (adaptive k), and with a fixed k;
- DLS: damped least squares (lambda = 0.05, the same step cap), the anchor's second method.
Then: IK time per step with every task on (right hand pose, gaze, feet, COM limit, posture), the
SRM's build, cache-load and query times, stance selection, and velocity lines. Success and
iterations are counts; times are stated against the transpose's own time per iteration measured
here, and absolutely for the machine its RESULTS.md section names.
Run: `python -m benchmarks.bench_ik`.
"""

from __future__ import annotations

import gc
import math
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from benchmarks.results import Report, Table
from lowlevel.joints import HOME_POSTURE
from sim_worlds.scene import ROBOT_MJCF
from motion.ik import WholeBodyIK, robot_frame_configuration
from motion.jacobian_transpose import DEFAULT_MAX_STEP_RAD, JacobianTransposeIK
from motion.srm import build_srm, choose_stance, wheel_rim_path
from motion.velocity_line import NoVelocityLine, plan_velocity_line
from supervisor.requests import GROUPS
from supervisor.robot_model import RobotModel
from supervisor.self_collision import SelfCollisionGuard

TARGETS = 200
TOLERANCE_M = 1e-3
MAX_ITERATIONS = 300
SRM_SAMPLES = 20000
STEP_SAMPLES = 2000
DLS_LAMBDA = 0.05
FIXED_GAIN = 2.0
ARM = GROUPS["right_arm"]


@dataclass
class Row:
    name: str
    converged: np.ndarray
    iterations: np.ndarray
    seconds: np.ndarray

    def cells(self, jt_us_per_iteration: float) -> tuple[str, ...]:
        ok = self.converged
        its, ms = self.iterations[ok], 1e3 * self.seconds[ok]
        per_it = 1e6 * self.seconds.sum() / max(1, self.iterations.sum())
        med = lambda a: f"{np.median(a):.1f}" if len(a) else "-"  # noqa: E731
        p90 = lambda a: f"{np.percentile(a, 90):.1f}" if len(a) else "-"  # noqa: E731
        return (
            self.name,
            f"{100 * ok.mean():.1f} %",
            med(its),
            p90(its),
            med(ms),
            p90(ms),
            f"{per_it:.1f}",
            f"{per_it / jt_us_per_iteration:.1f}",
        )


def random_targets(robot: RobotModel, guard: SelfCollisionGuard, n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q0 = robot_frame_configuration(robot, HOME_POSTURE)
    out = []
    while len(out) < n:
        q = q0.copy()
        for j in ARM:
            q[robot.joints[j].q_indices[0]] = rng.uniform(robot.joints[j].lower, robot.joints[j].upper)
        if guard.first_collision(q) is None:
            robot.forward(q)
            out.append(robot.frame_placement("rightPalm").translation.copy())
    return np.array(out)


def run(name: str, targets: np.ndarray, solve: Callable[[np.ndarray], tuple[bool, int]]) -> Row:
    conv, its, secs = [], [], []
    gc.disable()
    try:
        for x in targets:
            t0 = time.perf_counter()
            ok, n = solve(x)
            secs.append(time.perf_counter() - t0)
            conv.append(ok)
            its.append(n)
    finally:
        gc.enable()
    return Row(name, np.array(conv), np.array(its), np.array(secs))


def dls_solver(robot: RobotModel) -> Callable[[np.ndarray], tuple[bool, int]]:
    """Damped least squares on the arm, clipped to the limits: dq = J^T (J J^T + l^2 I)^-1 e."""
    model, data = robot.model, robot.model.createData()
    fid = model.getFrameId("rightPalm")
    qi = np.array([robot.joints[j].q_indices[0] for j in ARM])
    vi = np.array([robot.joints[j].v_indices[0] for j in ARM])
    lo = np.array([robot.joints[j].lower for j in ARM])
    hi = np.array([robot.joints[j].upper for j in ARM])
    q0 = robot_frame_configuration(robot, HOME_POSTURE)

    def solve(x: np.ndarray) -> tuple[bool, int]:
        q = q0.copy()
        for k in range(MAX_ITERATIONS + 1):
            J = pin.computeFrameJacobian(model, data, q, fid, pin.LOCAL_WORLD_ALIGNED)[:3, vi]
            e = x - data.oMf[fid].translation
            if np.linalg.norm(e) <= TOLERANCE_M:
                return True, k
            if k == MAX_ITERATIONS:
                return False, k
            dq = J.T @ np.linalg.solve(J @ J.T + DLS_LAMBDA**2 * np.eye(3), e)
            biggest = np.max(np.abs(dq))
            if biggest > DEFAULT_MAX_STEP_RAD:
                dq *= DEFAULT_MAX_STEP_RAD / biggest
            q[qi] = np.clip(q[qi] + dq, lo, hi)
        return False, MAX_ITERATIONS

    return solve


def qp_solver(ik: WholeBodyIK, seed_map=None) -> Callable[[np.ndarray], tuple[bool, int]]:
    def solve(x: np.ndarray) -> tuple[bool, int]:
        start = HOME_POSTURE if seed_map is None else {**HOME_POSTURE, **seed_map.nearest(x).joints}
        ik.reset(start)
        ik.set_hand_target("right", x)
        res = ik.reach(tolerance_m=TOLERANCE_M, max_iterations=MAX_ITERATIONS)
        return res.converged, res.iterations

    return solve


def jt_solver(jt: JacobianTransposeIK, q0: np.ndarray) -> Callable[[np.ndarray], tuple[bool, int]]:
    def solve(x: np.ndarray) -> tuple[bool, int]:
        res = jt.reach(q0, x, TOLERANCE_M, MAX_ITERATIONS)
        return res.converged, res.iterations

    return solve


def step_times(ik: WholeBodyIK, samples: int) -> np.ndarray:
    out = np.empty(samples)
    gc.disable()
    try:
        for k in range(samples):
            t0 = time.perf_counter_ns()
            ik.step()
            out[k] = (time.perf_counter_ns() - t0) / 1e6
    finally:
        gc.enable()
    return out


def main() -> None:
    report = Report(
        "bench_ik",
        "IK, the sparse reachable map and velocity lines (`python -m benchmarks.bench_ik`): "
        f"our QP IK against the thesis's Jacobian transpose; Pinocchio {pin.__version__}.",
    )
    robot = RobotModel(ROBOT_MJCF)
    guard = SelfCollisionGuard(robot)
    targets = random_targets(robot, guard, TARGETS, seed=2026)
    q_home = robot_frame_configuration(robot, HOME_POSTURE)

    with tempfile.TemporaryDirectory() as cache:
        t0 = time.perf_counter()
        srm = build_srm(robot, "right_arm", SRM_SAMPLES, seed=0, guard=guard, cache=cache)
        build_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        build_srm(robot, "right_arm", SRM_SAMPLES, seed=0, guard=guard, cache=cache)
        load_s = time.perf_counter() - t0

    rows = [
        run(
            "Jacobian transpose (thesis)",
            targets,
            jt_solver(JacobianTransposeIK(robot, "right_arm", "rightPalm"), q_home),
        ),
        run(
            f"Jacobian transpose, k = {FIXED_GAIN:g}",
            targets,
            jt_solver(JacobianTransposeIK(robot, "right_arm", "rightPalm", gain=FIXED_GAIN), q_home),
        ),
        run(f"DLS, lambda = {DLS_LAMBDA:g}", targets, dls_solver(robot)),
        run("QP arm (ours)", targets, qp_solver(WholeBodyIK(robot, groups=("right_arm",), floating_base=False))),
        run(
            "QP arm, SRM seed (ours)",
            targets,
            qp_solver(WholeBodyIK(robot, groups=("right_arm",), floating_base=False), srm),
        ),
        run("QP whole body (ours)", targets, qp_solver(WholeBodyIK(robot))),
    ]
    jt = rows[0]
    jt_us = 1e6 * jt.seconds.sum() / jt.iterations.sum()
    report.add(
        Table(
            f"{TARGETS} random reachable right-hand targets, from home, to {TOLERANCE_M * 1e3:g} mm",
            ("solver", "success", "median it", "p90 it", "median ms", "p90 ms", "µs/it", "µs/it vs transpose"),
            [r.cells(jt_us) for r in rows],
            f"Targets from random collision-free arm postures; every solver starts from home, at most {MAX_ITERATIONS} "
            "iterations; iterations and times over the successes. The baseline is the thesis's Jacobian transpose "
            "(equations 10-17, adaptive k) in the same run.",
        )
    )

    ik = WholeBodyIK(robot)
    x = targets[0]
    ik.set_hand_target("right", x, np.eye(3))  # a pose: position and orientation
    ik.set_gaze_target(x)
    step_times(ik, 100)
    wb = step_times(ik, STEP_SAMPLES)
    arm_ik = WholeBodyIK(robot, groups=("right_arm",), floating_base=False)
    arm_ik.set_hand_target("right", x)
    step_times(arm_ik, 100)
    arm = step_times(arm_ik, STEP_SAMPLES)
    report.add(
        Table(
            f"IK time per step ({STEP_SAMPLES} steps; goal <= 1 ms)",
            ("IK", "nv", "median ms", "p99 ms", "vs a transpose iteration"),
            [
                (
                    "whole body: hand pose + gaze + feet + COM limit + posture",
                    ik.model.model.nv,
                    f"{np.median(wb):.3f}",
                    f"{np.percentile(wb, 99):.3f}",
                    f"{1e3 * np.median(wb) / jt_us:.1f}",
                ),
                (
                    "right arm: hand position + posture",
                    arm_ik.model.model.nv,
                    f"{np.median(arm):.3f}",
                    f"{np.percentile(arm, 99):.3f}",
                    f"{1e3 * np.median(arm) / jt_us:.1f}",
                ),
            ],
            "One QP step (pink tasks, daqp) with every task on; the baseline is one Jacobian-transpose iteration "
            "measured above.",
        )
    )

    rng = np.random.default_rng(1)
    lo, hi = srm.positions.min(axis=0), srm.positions.max(axis=0)
    queries = rng.uniform(lo, hi, size=(2000, 3))
    t0 = time.perf_counter()
    for p in queries:
        srm.nearest(p, 0.03)
    single_us = 1e6 * (time.perf_counter() - t0) / len(queries)
    many = rng.uniform(lo, hi, size=(100000, 3))
    t0 = time.perf_counter()
    srm.within(many, 0.03)
    batch_us = 1e6 * (time.perf_counter() - t0) / len(many)
    grasp = build_srm(robot, "right_arm", SRM_SAMPLES, seed=0, frame="rightGrasp", guard=guard, use_cache=False)
    rim = wheel_rim_path(np.array([1.4, 0.0, 1.0]), np.array([-1.0, 0.0, 0.0]), 0.19)
    t0 = time.perf_counter()
    stance = choose_stance(rim, np.array([-1.0, 0.0, 0.0]), [grasp])
    stance_s = time.perf_counter() - t0
    report.add(
        Table(
            f"Sparse reachable map (right arm, {SRM_SAMPLES} draws)",
            ("what", "figure"),
            [
                ("kept (collision-free)", f"{len(srm)} of {SRM_SAMPLES} ({100 * len(srm) / SRM_SAMPLES:.1f} %)"),
                ("build", f"{build_s:.2f} s ({1e6 * build_s / SRM_SAMPLES:.0f} µs a draw)"),
                ("load from the cache", f"{1e3 * load_s:.1f} ms ({build_s / load_s:.0f}x faster than building)"),
                ("nearest within d (one query)", f"{single_us:.1f} µs"),
                ("within d (batch of 100000)", f"{batch_us:.2f} µs a point"),
                (
                    "stance for a 0.19 m wheel (36 rim points, margin 3 cm)",
                    f"{1e3 * stance_s:.0f} ms, score {stance.score:.2f}, robust {stance.robust_scores[0]:.2f}/"
                    f"{stance.robust_scores[1]:.2f}",
                ),
            ],
            "Uniform collision-free samples of the right arm, KD-tree queries with d = 3 cm; the baseline of the "
            "cache load is the build measured just before it.",
        )
    )

    lines = []
    for v, te in (
        ((1.0, 0.0, 0.5), 0.1),
        ((2.0, 0.0, 1.0), 0.1),
        ((4.9 * math.cos(math.pi / 3), 0.0, 4.9 * math.sin(math.pi / 3)), 0.05),
    ):
        v_d = np.array(v)
        t0 = time.perf_counter()
        try:
            line = plan_velocity_line(robot, srm, v_d, te, d=0.03, guard=guard, seed=0)
            err = np.max(np.linalg.norm(line.velocities() - v_d, axis=1)) / np.linalg.norm(v_d)
            found = (line.draws, f"{1e3 * (time.perf_counter() - t0):.0f} ms", f"{100 * err:.2f} %")
        except NoVelocityLine as exc:
            found = ("none found", f"{1e3 * (time.perf_counter() - t0):.0f} ms", str(exc).split("(")[-1].rstrip(")"))
        lines.append((f"{np.round(v_d, 2).tolist()} (|V| {np.linalg.norm(v_d):.1f})", f"{te * 1e3:.0f} ms", *found))
    report.add(
        Table(
            "Velocity lines (thesis 0.5.3; T_r = 5 ms, d = 3 cm, the 20000-draw palm map)",
            ("V_d (m/s)", "t_e", "draws", "plan time", "worst velocity error"),
            lines,
            "A straight end-effector line at the velocity V_d for t_e, planned from the map; the figure is the "
            "worst velocity error along it as a fraction of |V_d| (the thesis holds it within 2 %).",
        )
    )
    report.write()


if __name__ == "__main__":
    main()
