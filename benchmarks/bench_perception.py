"""Valve perception against ground truth: renders head-camera views of random worlds and scores the detector.

For each condition of issue 6 (nominal, lighting 0.3x and 2x, half occluded, distractors, noisy
depth, 0.8 m and 2.5 m range, +-30 deg yaw) it stages views of `sim_worlds.random_world` worlds
with known valve poses and angles, runs `perception.valve_detector` on each frame, and reports
recall, wrong detections, centre error (overall and along the line of sight), normal, size and
angle errors and the detector's time per frame, beside the render time measured in the same run
(benchmarks/RESULTS.md).
False positives are counted on valve-absent worlds with distractors (some in the target's colour)
and on worlds whose only valve has another colour than the one asked for.

The views are staged by `benchmarks.perception_staging` and scored by `benchmarks.perception_scoring`.
The detector runs on one core (OpenCV and BLAS limited to one thread before they load). Ground
truth is read here, from the world and the simulator, and never inside `perception/`.
The mission's side of the bargain: the detector is told the valve's colour and its model's
spoke count, and decides itself whether it sees a wheel or a lever.
Run: `python -m benchmarks.bench_perception [--frames N] [--absent M] [--seed S] [--show-failures]`
(N views per condition, default 40; M valve-absent views, default 120; a few minutes).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
os.environ.setdefault("MUJOCO_GL", "egl")

import argparse  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402

import cv2  # noqa: E402
import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.perception_scoring import Score, score, valve_truth  # noqa: E402
from benchmarks.perception_staging import (  # noqa: E402
    CAMERA_HEIGHT_M,
    CAMERA_OFFSET_X_M,
    Staged,
    absent,
    at_range,
    distractors,
    lighting,
    noisy,
    nominal,
    occluded,
    other_colour,
    yawed,
)
from benchmarks.results import Report, Table  # noqa: E402
from perception.valve_detector import NotFound, ValveDetector  # noqa: E402
from sim_worlds.camera import HeadCamera  # noqa: E402
from sim_worlds.scene import VALVE_BODY, VALVE_JOINT, build_scene  # noqa: E402

VIEWS_PER_WORLD = 2  # a renderer costs ~150 ms to create: render a couple of views per world


@dataclass
class Condition:
    name: str
    make: Callable[[int, np.random.Generator], Staged]
    note: str = ""
    scores: list[Score] = field(default_factory=list)


def _look_at(staged: Staged, angle_rad: float) -> np.ndarray:
    """Where the head points: the valve's middle (for a lever, the middle of its handle)."""
    v = staged.world.valve
    if v is None or v.type == "wheel":
        return staged.aim
    truth = valve_truth(staged.world, angle_rad)
    lateral = np.cross([0.0, 0.0, 1.0], truth.normal)
    handle = math.cos(angle_rad) * lateral - math.sin(angle_rad) * np.array([0.0, 0.0, 1.0])
    return truth.centre + 0.5 * v.handle_length_m * handle


def _visible_valve_pixels(model: mujoco.MjModel, data: mujoco.MjData, renderer: mujoco.Renderer) -> int:
    renderer.update_scene(data, camera="head_camera")
    seg = renderer.render()
    valve_body = model.body(VALVE_BODY).id
    geoms = np.flatnonzero(model.geom_bodyid == valve_body)
    return int((np.isin(seg[:, :, 0], geoms) & (seg[:, :, 1] == int(mujoco.mjtObj.mjOBJ_GEOM))).sum())


def run_world(
    make: Callable[[int, np.random.Generator], Staged], seed: int, views: int
) -> tuple[list[Score], list[float]]:
    """Stage world `seed` of a condition, render `views` views of it, detect and score; also the
    occluded fractions of the valve. Everything random in it follows from `seed`."""
    rng = np.random.default_rng(seed)
    staged = make(seed, rng)
    world = staged.world
    scene = build_scene(world)
    data = mujoco.MjData(scene.model)
    scene.reset(data)
    camera = HeadCamera(scene.model, data, world.sensors, np.random.default_rng(world.seed))
    seg = None
    if staged.occluder is not None:
        seg = mujoco.Renderer(scene.model, camera.intrinsics.height, camera.intrinsics.width)
        seg.enable_segmentation_rendering()
    detector = ValveDetector(staged.target)
    scores, occlusion = [], []
    start = world.robot.start
    cam = np.array([start.x + CAMERA_OFFSET_X_M, start.y, CAMERA_HEIGHT_M])
    for view in range(views):
        angle = 0.0
        if world.valve is not None:
            angle = rng.uniform(0, 2 * math.pi) if world.valve.type == "wheel" else rng.uniform(0, math.pi / 2)
            data.joint(VALVE_JOINT).qpos = angle
        # Point the head at the valve (as a search would), a few degrees off either way.
        look = _look_at(staged, angle) - cam
        yaw = math.atan2(look[1], look[0]) + math.radians(rng.uniform(-4.0, 4.0))
        pitch = math.atan2(-look[2], math.hypot(look[0], look[1])) + math.radians(rng.uniform(-4.0, 4.0))
        data.joint("NKY").qpos = yaw
        data.joint("NK1").qpos = data.joint("NK2").qpos = pitch / math.sqrt(2.0)
        mujoco.mj_forward(scene.model, data)
        t0 = time.perf_counter()
        frame, pose = camera.capture(0.0), camera.pose()  # the simulator's pose: the truth it is judged by
        render_ms = (time.perf_counter() - t0) * 1e3
        # The detector's CPU time on its one thread: what it costs the robot, whatever else the
        # machine runs. The render is the simulator's cost (Mesa may use several threads): wall.
        t0 = time.process_time()
        det = detector.detect(frame, pose)
        detect_ms = (time.process_time() - t0) * 1e3
        if world.valve is None or not staged.valve_is_target:
            found = not isinstance(det, NotFound)
            s = Score(found, False, note=f"{det.kind} detected at {det.centre_world().round(3)}" if found else "")
        else:
            s = score(det, valve_truth(world, angle), pose[:3, 3])
        # A new renderer's first frame also uploads the scene (slower than later ones): kept apart.
        s.detect_ms, s.render_ms, s.first_render, s.seed = detect_ms, render_ms, view == 0, seed
        s.range_m = float(np.linalg.norm(staged.aim - pose[:3, 3]))
        scores.append(s)
        if seg is not None:
            body = scene.model.body(f"distractor_{staged.occluder}").id
            seen = _visible_valve_pixels(scene.model, data, seg)
            saved = scene.model.body_pos[body].copy()
            scene.model.body_pos[body] = [0.0, 0.0, -50.0]  # out of sight, for the unoccluded count
            mujoco.mj_forward(scene.model, data)
            whole = _visible_valve_pixels(scene.model, data, seg)
            scene.model.body_pos[body] = saved
            occlusion.append(1.0 - seen / max(whole, 1))
    camera.close()
    if seg is not None:
        seg.close()
    return scores, occlusion


# ---------------------------------------------------------------------- the table


def _stat(values: list[float], q: float) -> float:
    v = [x for x in values if not math.isnan(x)]
    return float(np.percentile(v, q)) if v else math.nan


def _pair(values: list[float], fmt: str = "{:.1f}") -> str:
    med, p95 = _stat(values, 50), _stat(values, 95)
    return "-" if math.isnan(med) else f"{fmt.format(med)}/{fmt.format(p95)}"


COLUMNS = (
    "condition",
    "kind",
    "n",
    "recall",
    "wrong",
    "centre mm",
    "depth mm",
    "normal deg",
    "size mm",
    "angle deg",
    "detector ms",
)
NOTE = (
    "Errors median/p95 over the frames detected, by ground truth from the world and the simulator; depth = "
    "along the line of sight; size = |radius| or |length| error, median; angle = spoke angle (wheel) or "
    "handle angle (lever); detector ms = its CPU time on one thread, median/p95."
)


def _row(name: str, kind: str, scores: list[Score]) -> tuple[str, ...]:
    n = len(scores)
    found = [s for s in scores if s.found]
    recall = 100.0 * len(found) / n if n else math.nan
    return (
        name,
        kind,
        str(n),
        f"{recall:.1f} %",
        str(sum(s.wrong for s in scores)),
        _pair([s.centre_mm for s in found]),
        _pair([s.depth_mm for s in found]),
        _pair([s.normal_deg for s in found], "{:.2f}"),
        f"{_stat([s.size_mm for s in found], 50):.1f}",
        _pair([s.angle_deg for s in found], "{:.2f}"),
        _pair([s.detect_ms for s in scores]),
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=40, help="views per condition (default 40)")
    parser.add_argument("--absent", type=int, default=120, help="valve-absent views (default 120)")
    parser.add_argument("--seed", type=int, default=1000, help="first random-world seed")
    parser.add_argument(
        "--show-failures", action="store_true", help="list the frames missed, wrong, or with errors above the goals"
    )
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    report = Report(
        "bench_perception",
        "Valve perception against ground truth (`python -m benchmarks.bench_perception`): "
        "head-camera views of random worlds, rendered and detected; MuJoCo "
        f"{mujoco.__version__}, OpenCV {cv2.__version__}, the detector on one thread and told the "
        "valve's colour and spoke count.",
    )
    conditions = [
        Condition("nominal 1-2 m", nominal),
        Condition("lighting 0.3x", lighting(0.3)),
        Condition("lighting 2x", lighting(2.0)),
        Condition("half occluded", occluded, "wheels only"),
        Condition("distractors", distractors, "3-5, ~half in the target colour"),
        Condition("noisy depth+colour", noisy, "depth 4 mm at 1 m (x z^2), colour sd 6"),
        Condition("near 0.8 m", at_range(0.8)),
        Condition("far 2.5 m", at_range(2.5)),
        Condition("yaw +-30 deg", yawed),
    ]
    false_sets = [
        Condition("valve absent", absent, "distractors, ~half in the target colour"),
        Condition("other-colour valve", other_colour, "only valve has another hue"),
    ]
    occlusion: list[float] = []
    wall0 = time.perf_counter()
    for ci, cond in enumerate(conditions + false_sets):
        count = args.absent if cond is false_sets[0] else args.frames
        seed = args.seed + 100_000 * (ci + 1)
        while len(cond.scores) < count:
            scores, occ = run_world(cond.make, seed, min(VIEWS_PER_WORLD, count - len(cond.scores)))
            cond.scores.extend(scores)
            occlusion.extend(occ)
            seed += 1
    wall = time.perf_counter() - wall0

    all_scores = []
    rows = []
    for cond in conditions:
        all_scores.extend(cond.scores)
        for kind in ("wheel", "lever"):
            subset = [s for s in cond.scores if s.kind == kind]
            if subset:
                rows.append(_row(cond.name, kind, subset))
    occluded_note = ""
    if occlusion:
        occluded_note = (
            f" Half occluded: a box hides a mean {np.mean(occlusion):.0%} (max {np.max(occlusion):.0%}) "
            "of the wheel's pixels."
        )
    report.add(
        Table(
            f"Detection per condition ({args.frames} views each, seeds from {args.seed})",
            COLUMNS,
            rows,
            NOTE + occluded_note,
        )
    )
    report.add(
        Table(
            "False positives",
            ("set", "frames", "false positives", "what is in view"),
            [(cond.name, len(cond.scores), sum(s.found for s in cond.scores), cond.note) for cond in false_sets],
            "Any detection counts as false: valve-absent worlds with distractors where the valve would be, and worlds "
            "whose only valve has another hue than the one asked for.",
        )
    )
    render = [s.render_ms for s in all_scores if not s.first_render]
    first = [s.render_ms for s in all_scores if s.first_render]
    detect = [s.detect_ms for s in all_scores]
    report.add(
        Table(
            "Time per 640x480 frame",
            ("what", "median / p95 ms", "vs render"),
            [
                ("detector, CPU time on one thread", _pair(detect), f"{np.median(detect) / np.median(render):.2f}"),
                ("render RGB + depth + noise (baseline), wall", _pair(render), "1.00"),
                (
                    "a new renderer's first frame, wall",
                    f"{_stat(first, 50):.0f}",
                    f"{_stat(first, 50) / np.median(render):.2f}",
                ),
            ],
            "The baseline is the simulator's render of the same frames in the same run (Mesa may use several "
            "threads; wall time).",
        )
    )
    if args.show_failures:
        print("\nfailures:")
        for cond in conditions:
            for s in cond.scores:
                if not s.found or s.centre_mm > 10.0 or s.angle_deg > 2.0 or s.normal_deg > 1.0:
                    print(
                        f"  {cond.name:22s} seed {s.seed} {s.kind}: "
                        + (
                            s.note
                            if not s.found
                            else f"centre {s.centre_mm:.1f} mm, normal {s.normal_deg:.2f} deg, angle {s.angle_deg:.2f} deg"
                        )
                    )
        for cond in false_sets:
            for s in cond.scores:
                if s.found:
                    print(f"  {cond.name:22s} seed {s.seed}: {s.note}")

    not_occluded = [s for c in conditions if c.make is not occluded for s in c.scores]
    at_1_2 = [s for s in not_occluded if s.found and 1.0 <= s.range_m <= 2.0]
    occ_scores = next(c for c in conditions if c.make is occluded).scores
    checks = [
        ("recall >= 99 % (all but occluded)", 100.0 * np.mean([s.found for s in not_occluded]), 99.0, ">="),
        ("recall >= 95 % half occluded", 100.0 * np.mean([s.found for s in occ_scores]), 95.0, ">="),
        (
            f"false positives in {len(false_sets[0].scores)} valve-absent frames",
            sum(s.found for s in false_sets[0].scores),
            0,
            "<=",
        ),
        ("wrong detections with the valve in view", sum(s.wrong for c in conditions for s in c.scores), 0, "<="),
    ]
    for label in ("wheel", "lever"):
        subset = [s for s in at_1_2 if s.kind == label]
        checks += [
            (f"{label} centre error median, mm", _stat([s.centre_mm for s in subset], 50), 5.0, "<="),
            (f"{label} centre error p95, mm", _stat([s.centre_mm for s in subset], 95), 10.0, "<="),
            (f"{label} normal error median, deg", _stat([s.normal_deg for s in subset], 50), 1.0, "<="),
            (f"{label} angle error median, deg", _stat([s.angle_deg for s in subset], 50), 2.0, "<="),
            (f"{label} angle error p95, deg", _stat([s.angle_deg for s in subset], 95), 2.0, "<="),
        ]
    checks += [
        ("detector CPU ms per frame, median", _stat(detect, 50), 15.0, "<="),
        ("detector CPU ms per frame, p95", _stat(detect, 95), 15.0, "<="),
    ]
    goals = []
    for label, value, goal, op in checks:
        ok = value >= goal if op == ">=" else value <= goal
        goals.append((label, f"{value:.2f}", f"{op} {goal:g}", "met" if ok else "NOT MET"))
    frames = len(all_scores) + sum(len(c.scores) for c in false_sets)
    report.add(
        Table(
            "Goals",
            ("goal", "reached", "target", "verdict"),
            goals,
            f"Accuracy over every condition's frames at 1-2 m but the occluded ones; {frames} frames in {wall:.0f} s.",
        )
    )
    report.write()


if __name__ == "__main__":
    main()
