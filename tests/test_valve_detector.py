"""The valve detector on rendered head-camera frames with known valve poses (fixed seeds).

Every condition of issue 6 has a test with error bounds: nominal, lighting 0.3x and 2x, half
occluded, distractors, noisy depth, 0.8 m and 2.5 m, +-30 deg yaw; and the frames where the only
right answer is "not found" (no valve, only distractors, only a valve of another colour).
Ground truth comes from the world file and the valve joint, here and never inside perception/.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import mujoco
import numpy as np
import pytest

from lowlevel.camera_frame import CameraFrame
from perception.geometry import wrap_angle
from perception.valve_detector import LeverDetection, NotFound, ValveDetector, ValveTarget, WheelDetection, hue_band_deg
from sim_worlds.camera import HeadCamera
from sim_worlds.scene import VALVE_BODY, VALVE_JOINT, build_scene
from sim_worlds.world_file import World

os.environ.setdefault("MUJOCO_GL", "egl")

RED, GREEN, ORANGE, BLUE = [0.80, 0.08, 0.06], [0.10, 0.65, 0.20], [0.95, 0.55, 0.05], [0.10, 0.30, 0.80]
CAMERA_X_M, CAMERA_Z_M = 0.09, 1.19
VALVE_AT = np.array([2.0, 0.1, 1.0])


@dataclass(frozen=True)
class Truth:
    kind: str
    centre: np.ndarray
    normal: np.ndarray
    size: float
    angle: float
    spokes: int


@dataclass(frozen=True)
class View:
    frame: CameraFrame
    pose: np.ndarray  # T_world_camera, the simulator's: here the detector is judged in the world frame
    truth: Truth | None
    hidden: float  # fraction of the valve's pixels hidden by distractors


def _valve(kind: str = "wheel", color: list[float] = RED, yaw_deg: float = 180.0, **extra) -> dict:
    return {
        "type": kind,
        "position": list(VALVE_AT),
        "yaw_deg": yaw_deg,
        "color": color,
        "radius_m": 0.17,
        "handle_length_m": 0.33,
        **extra,
    }


def _truth(world: World, angle: float) -> Truth:
    v = world.valve
    yaw = math.radians(v.yaw_deg)
    size = v.radius_m if v.type == "wheel" else v.handle_length_m
    return Truth(v.type, np.array(v.position), np.array([math.cos(yaw), math.sin(yaw), 0.0]), size, angle, v.spokes)


def _handle_middle(world: World, angle: float) -> np.ndarray:
    t = _truth(world, angle)
    lateral = np.cross([0.0, 0.0, 1.0], t.normal)
    return t.centre + 0.5 * t.size * (math.cos(angle) * lateral - math.sin(angle) * np.array([0, 0, 1.0]))


def stage(
    valve: dict | None,
    *,
    range_m: float = 1.5,
    bearing_deg: float = 8.0,
    light: float = 1.0,
    sensors: dict | None = None,
    distractors: list[dict] = (),
    angle: float = 0.4,
    seed: int = 0,
    measure_hidden: bool = False,
) -> View:
    """One head-camera frame of a world: the robot stands so that its camera is `range_m` from
    the valve (or where it would be), the head turned to look at it."""
    doc: dict = {"seed": seed, "valve": valve, "lighting": {"scale": light}, "distractors": list(distractors)}
    if sensors:
        doc["sensors"] = sensors
    probe = World.model_validate(doc, strict=False)
    look = VALVE_AT if probe.valve is None or probe.valve.type == "wheel" else _handle_middle(probe, angle)
    horizontal = math.sqrt(range_m**2 - (VALVE_AT[2] - CAMERA_Z_M) ** 2)
    b = math.radians(bearing_deg)
    doc["robot"] = {
        "start": {
            "x": float(VALVE_AT[0] - horizontal * math.cos(b) - CAMERA_X_M),
            "y": float(VALVE_AT[1] - horizontal * math.sin(b)),
            "yaw_deg": 0.0,
        }
    }
    world = World.model_validate(doc, strict=False)
    scene = build_scene(world)
    data = mujoco.MjData(scene.model)
    scene.reset(data)
    if world.valve is not None:
        data.joint(VALVE_JOINT).qpos = angle
    camera_at = np.array([world.robot.start.x + CAMERA_X_M, world.robot.start.y, CAMERA_Z_M])
    d = look - camera_at
    data.joint("NKY").qpos = math.atan2(d[1], d[0])
    data.joint("NK1").qpos = data.joint("NK2").qpos = math.atan2(-d[2], math.hypot(d[0], d[1])) / math.sqrt(2)
    mujoco.mj_forward(scene.model, data)
    camera = HeadCamera(scene.model, data, world.sensors, np.random.default_rng(seed))
    frame, pose = camera.capture(1.0), camera.pose()
    camera.close()
    hidden = 0.0
    if measure_hidden:
        hidden = _hidden_fraction(scene.model, data)
    return View(frame, pose, _truth(world, angle) if world.valve is not None else None, hidden)


def _hidden_fraction(model: mujoco.MjModel, data: mujoco.MjData) -> float:
    """Share of the valve's pixels that the distractors hide (segmentation with and without them)."""
    r = mujoco.Renderer(model, 480, 640)
    r.enable_segmentation_rendering()
    geoms = np.flatnonzero(model.geom_bodyid == model.body(VALVE_BODY).id)

    def valve_pixels() -> int:
        r.update_scene(data, camera="head_camera")
        seg = r.render()
        return int((np.isin(seg[:, :, 0], geoms) & (seg[:, :, 1] == int(mujoco.mjtObj.mjOBJ_GEOM))).sum())

    seen = valve_pixels()
    bodies = [b for b in range(model.nbody) if model.body(b).name.startswith("distractor_")]
    saved = model.body_pos[bodies].copy()
    model.body_pos[bodies] = [0.0, 0.0, -50.0]
    mujoco.mj_forward(model, data)
    whole = valve_pixels()
    model.body_pos[bodies] = saved
    mujoco.mj_forward(model, data)
    r.close()
    return 1.0 - seen / whole


@dataclass(frozen=True)
class Errors:
    centre_mm: float
    depth_mm: float
    normal_deg: float
    size_mm: float
    angle_deg: float


def errors(det: WheelDetection | LeverDetection, view: View) -> Errors:
    t = view.truth
    centre = det.centre_world()
    err = centre - t.centre
    ray = centre - view.pose[:3, 3]
    ray /= np.linalg.norm(ray)
    normal = math.degrees(math.acos(float(np.clip(det.normal_world() @ t.normal, -1, 1))))
    if isinstance(det, WheelDetection):
        size, angle = det.radius_m - t.size, wrap_angle(det.spoke_angle_rad - t.angle, 2 * math.pi / t.spokes)
    else:
        size, angle = det.length_m - t.size, wrap_angle(det.angle_rad - t.angle)
    return Errors(
        float(np.linalg.norm(err)) * 1e3,
        abs(float(err @ ray)) * 1e3,
        normal,
        abs(size) * 1e3,
        abs(math.degrees(float(angle))),
    )


def detect(view: View, color: list[float] = RED, **target) -> WheelDetection | LeverDetection | NotFound:
    target.setdefault("spokes", 3)
    return ValveDetector(ValveTarget(tuple(color), **target)).detect(view.frame, view.pose)


def assert_found(
    view: View, det, kind: str, centre_mm: float, normal_deg: float, size_mm: float, angle_deg: float
) -> Errors:
    assert not isinstance(det, NotFound), det.reason
    assert det.kind == kind and det.confidence >= 0.5
    e = errors(det, view)
    assert e.centre_mm <= centre_mm, e
    assert e.normal_deg <= normal_deg, e
    assert e.size_mm <= size_mm, e
    assert e.angle_deg <= angle_deg, e
    return e


# Bounds: about the benchmark's 95th percentiles at 1-2 m (the goals are 5 mm median and
# 10 mm p95, 1 deg, 2 deg), so that losing a correction (the tube's pi/4 shift is 11 mm) fails.
WHEEL = {"centre_mm": 2.5, "normal_deg": 0.5, "size_mm": 2.5, "angle_deg": 1.0}
LEVER = {"centre_mm": 6.0, "normal_deg": 1.5, "size_mm": 7.0, "angle_deg": 1.5}


@pytest.mark.parametrize("kind, angle", [("wheel", 0.0), ("wheel", 1.3), ("lever", 0.0), ("lever", 0.9)])
def test_nominal(kind, angle):
    view = stage(_valve(kind), angle=angle, seed=11)
    assert_found(view, detect(view), kind, **(WHEEL if kind == "wheel" else LEVER))


@pytest.mark.parametrize("light", [0.3, 2.0])
@pytest.mark.parametrize("kind", ["wheel", "lever"])
def test_lighting(kind, light):
    view = stage(_valve(kind, color=ORANGE), light=light, angle=0.7, seed=12)
    assert_found(view, detect(view, ORANGE), kind, **(WHEEL if kind == "wheel" else LEVER))


def test_orange_under_strong_light_is_still_orange_and_not_yellow():
    """Over-exposure clips orange towards yellow; the target's hue band follows it, and only then."""
    lo, hi = hue_band_deg(tuple(ORANGE), (0.25, 3.0))
    assert lo == pytest.approx(33.2, abs=0.5) and hi == pytest.approx(60.0, abs=0.5)
    red_lo, red_hi = hue_band_deg(tuple(RED), (0.25, 3.0))
    assert red_hi - red_lo < 3.0


@pytest.mark.parametrize("side", ["left", "top", "right"])
def test_half_occluded_wheel(side):
    """A box between camera and wheel, its edge on the line of sight to the centre, hides half."""
    camera = np.array([VALVE_AT[0] - math.sqrt(1.5**2 - (VALVE_AT[2] - CAMERA_Z_M) ** 2), VALVE_AT[1], CAMERA_Z_M])
    edge = VALVE_AT + (camera - VALVE_AT) * (0.25 / (VALVE_AT[0] - camera[0]))
    offset = {"left": [0, 0.25, 0], "right": [0, -0.25, 0], "top": [0, 0, 0.25]}[side]
    size = [0.04, 0.5, 0.6] if side != "top" else [0.04, 0.6, 0.5]
    box = {"kind": "box", "position": list(edge + np.array(offset)), "size_m": size, "color": BLUE}
    view = stage(_valve("wheel"), bearing_deg=0.0, distractors=[box], angle=0.9, seed=13, measure_hidden=True)
    assert 0.4 <= view.hidden <= 0.6
    assert_found(view, detect(view), "wheel", centre_mm=4.0, normal_deg=1.0, size_mm=3.0, angle_deg=2.0)


def _around(kind: str, offset: list[float], color: list[float], **extra) -> dict:
    return {"kind": kind, "position": list(VALVE_AT + np.array(offset)), "color": color, **extra}


def test_distractors_of_the_same_colour_beside_the_wheel():
    distractors = [
        _around("ring", [0.0, 0.55, 0.1], RED, radius_m=0.16),
        _around("disk", [0.0, -0.55, 0.2], RED, radius_m=0.15),
        _around("ball", [0.0, 0.45, -0.35], RED, radius_m=0.1),
        _around("pipe", [0.03, -0.1, -0.3], RED, radius_m=0.03, length_m=1.0),
        _around("box", [0.0, -0.5, -0.35], RED, size_m=[0.2, 0.2, 0.2]),
        _around("disk", [0.0, 0.0, 0.5], BLUE, radius_m=0.2),
    ]
    view = stage(_valve("wheel"), distractors=distractors, angle=2.0, seed=14)
    assert_found(view, detect(view), "wheel", **WHEEL)


def test_distractors_of_the_same_colour_beside_the_lever():
    distractors = [
        _around("pipe", [0.02, 0.0, -0.25], RED, radius_m=0.025, length_m=0.45),
        _around("ring", [0.0, -0.6, 0.0], RED, radius_m=0.12),
    ]
    view = stage(_valve("lever"), distractors=distractors, angle=0.3, seed=15)
    assert_found(view, detect(view), "lever", **LEVER)


@pytest.mark.parametrize("kind", ["wheel", "lever"])
def test_noisy_depth_and_colour(kind):
    view = stage(_valve(kind), sensors={"depth_noise_m_at_1m": 0.004, "color_noise": 6.0}, angle=0.5, seed=16)
    bounds = (
        {"centre_mm": 4.0, "normal_deg": 1.0, "size_mm": 4.0, "angle_deg": 1.0}
        if kind == "wheel"
        else {"centre_mm": 10.0, "normal_deg": 4.0, "size_mm": 10.0, "angle_deg": 2.0}
    )
    assert_found(view, detect(view), kind, **bounds)


@pytest.mark.parametrize("range_m", [0.8, 2.5])
@pytest.mark.parametrize("kind", ["wheel", "lever"])
def test_near_and_far(kind, range_m):
    view = stage(_valve(kind), range_m=range_m, angle=0.6, seed=17)
    assert_found(view, detect(view), kind, **(WHEEL if kind == "wheel" else LEVER))


@pytest.mark.parametrize("yaw_off", [30.0, -30.0])
@pytest.mark.parametrize("kind", ["wheel", "lever"])
def test_yawed_30_deg(kind, yaw_off):
    view = stage(_valve(kind, yaw_deg=(180.0 - yaw_off + 180.0) % 360.0 - 180.0), bearing_deg=0.0, angle=0.8, seed=18)
    e = assert_found(view, detect(view), kind, **(WHEEL if kind == "wheel" else LEVER))
    assert e.depth_mm <= (2.0 if kind == "wheel" else 4.0)


def test_a_lever_on_a_stand_is_found_close_up_from_far_off_its_face():
    """Walking up to a lever from well off its face, the stand's plate shows nearly edge-on: a
    sliver of the mount's window, most of it in the band left out around the stem. From about
    1 m at 57 deg off the face normal (the lever's face turned 21 deg, the robot coming from the
    side it is turned away from), on a 5 x 5 grid of stances 3 cm apart, the head on the pivot,
    the lever is found in at least 23 of the 25 views, its face normal within 4 deg (8 of them
    were lost when the mount's pixels were read on a coarse grid only, and a walk along such a
    path lost the lever for good)."""
    yaw = math.radians(-159.0)
    valve = _valve("lever", yaw_deg=-159.0, mount="stand", position=[2.15, -0.37, 1.15], handle_length_m=0.34)
    start = {"x": 1.286, "y": 0.264, "yaw_deg": 21.4}
    world = World.model_validate({"seed": 1, "valve": valve, "robot": {"start": start}}, strict=False)
    scene = build_scene(world)
    data = mujoco.MjData(scene.model)
    camera = HeadCamera(scene.model, data, world.sensors, np.random.default_rng(5))
    detector = ValveDetector(ValveTarget(tuple(RED), kind="lever"))
    truth = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    heading = math.radians(start["yaw_deg"])
    normal_errors, lost = [], []
    for dx in np.linspace(-0.06, 0.06, 5):
        for dy in np.linspace(-0.06, 0.06, 5):
            scene.reset(data)
            data.joint("root").qpos[:2] += (dx, dy)  # the robot's free joint: x, y first
            camera_at = data.joint("root").qpos[:2] + CAMERA_X_M * np.array([math.cos(heading), math.sin(heading)])
            d = np.array(valve["position"]) - np.array([*camera_at, CAMERA_Z_M])
            data.joint("NKY").qpos = math.atan2(d[1], d[0]) - heading
            data.joint("NK1").qpos = data.joint("NK2").qpos = math.atan2(-d[2], math.hypot(d[0], d[1])) / math.sqrt(2)
            mujoco.mj_forward(scene.model, data)
            det = detector.detect(camera.capture(1.0), camera.pose())
            if isinstance(det, NotFound):
                lost.append((round(dx, 2), round(dy, 2), det.reason))
            else:
                normal_errors.append(math.degrees(math.acos(min(1.0, float(det.normal_world() @ truth)))))
    camera.close()
    assert len(lost) <= 2, lost
    assert max(normal_errors) <= 4.0, sorted(normal_errors)


def test_no_valve_in_view_is_not_found_with_a_reason():
    distractors = [
        _around("disk", [0.0, 0.0, 0.0], BLUE, radius_m=0.15),
        _around("pipe", [0.0, 0.4, -0.3], [0.55, 0.55, 0.58], length_m=1.0),
    ]
    det = detect(stage(None, distractors=distractors, seed=19))
    assert isinstance(det, NotFound) and det.reason == "no pixels of the target colour"


@pytest.mark.parametrize(
    "name, distractor",
    [
        ("red disk", _around("disk", [0.0, 0.0, 0.0], RED, radius_m=0.17)),
        ("red ball", _around("ball", [0.0, 0.0, 0.0], RED, radius_m=0.12)),
        ("red horizontal pipe", _around("pipe", [0.0, 0.0, 0.0], RED, radius_m=0.02, length_m=0.45)),
        ("red vertical pipe", _around("pipe", [0.0, 0.0, 0.0], RED, radius_m=0.03, length_m=0.6, vertical=True)),
        ("red ring, no spokes", _around("ring", [0.0, 0.0, 0.0], RED, radius_m=0.17)),
        ("red box", _around("box", [0.0, 0.0, 0.0], RED, size_m=[0.1, 0.3, 0.1])),
        ("green ring", _around("ring", [0.0, 0.0, 0.0], GREEN, radius_m=0.17)),
        ("blue disk", _around("disk", [0.0, 0.0, 0.0], BLUE, radius_m=0.17)),
    ],
)
def test_distractors_alone_are_not_a_valve(name, distractor):
    det = detect(stage(None, distractors=[distractor], seed=20))
    assert isinstance(det, NotFound), f"{name}: {det}"
    assert det.reason != "no pixels of the target colour" or "red" not in name


def test_a_valve_of_another_colour_is_not_the_valve_asked_for():
    view = stage(_valve("wheel", color=GREEN), seed=21)
    assert isinstance(detect(view, RED), NotFound)
    assert_found(view, detect(view, GREEN), "wheel", **WHEEL)


def _decoy_wheel(offset: list[float], color: list[float]) -> list[dict]:
    """A second, four-spoke handwheel built from distractors: a ring, a cross of thin pipes, a hub."""
    return [
        _around("ring", offset, color, radius_m=0.15),
        _around("pipe", offset, color, radius_m=0.01, length_m=0.3),
        _around("pipe", offset, color, radius_m=0.01, length_m=0.3, vertical=True),
        _around("ball", offset, color, radius_m=0.03),
    ]


def test_of_two_valves_the_colour_asked_for_is_found():
    view = stage(_valve("wheel", color=RED), distractors=_decoy_wheel([0.0, 0.6, 0.0], GREEN), angle=0.2, seed=22)
    red = detect(view, RED)
    assert_found(view, red, "wheel", **WHEEL)
    green = detect(view, GREEN, spokes=4)
    assert isinstance(green, WheelDetection)
    assert np.linalg.norm(green.centre_world() - (VALVE_AT + [0.0, 0.6, 0.0])) < 0.02
    assert isinstance(detect(view, ORANGE), NotFound)


@pytest.mark.parametrize("spokes", [4, 5])
def test_spoke_count_is_found_when_not_given(spokes):
    view = stage(_valve("wheel", spokes=spokes), angle=0.3, seed=23)
    det = detect(view, spokes=None)
    assert isinstance(det, WheelDetection) and det.spoke_count == spokes
    assert errors(det, view).angle_deg <= 1.0


def test_kind_asked_for_is_respected_and_zero_depth_reads_as_no_return():
    view = stage(_valve("lever"), angle=0.4, seed=24)
    assert isinstance(detect(view, kind="wheel"), NotFound)
    f = view.frame
    zeroed = CameraFrame(f.time_s, f.seq, f.rgb, np.nan_to_num(f.depth_m, nan=0.0), f.intrinsics)
    det = ValveDetector(ValveTarget(tuple(RED), kind="lever")).detect(zeroed, view.pose)
    assert_found(view, det, "lever", **LEVER)
    assert det.seq == f.seq and det.time_s == f.time_s


def test_target_colour_must_be_a_colour():
    with pytest.raises(ValueError, match="grey"):
        ValveTarget((0.5, 0.5, 0.5))
    with pytest.raises(ValueError, match="spokes"):
        ValveTarget(tuple(RED), spokes=1)


# ---------------------------------------------------------------------- the fits underneath


def test_inverse_depth_plane_is_unbiased_where_3d_least_squares_tilts():
    """An oblique wall, depth noise ~ z^2 along the lines of sight: 1/z least squares stays on the
    plane's normal; total least squares in 3D (noise assumed isotropic) leans towards the view."""
    from perception.geometry import plane_inverse_depth, plane_lstsq

    rng = np.random.default_rng(30)
    n_true = np.array([math.sin(math.radians(25)), 0.0, -math.cos(math.radians(25))])
    uv = rng.uniform(-0.06, 0.06, (4000, 2))
    rays = np.column_stack([uv, np.ones(len(uv))])
    z = (-1.9 / (rays @ n_true)) * rays[:, 2]  # the plane n . p = -1.9 m
    z_noisy = z + 0.004 * z * z * rng.standard_normal(len(z))
    points = rays * z_noisy[:, None]
    tls, _ = plane_lstsq(points)
    inv, d = plane_inverse_depth(points)
    inv_deg, tls_deg = (math.degrees(math.acos(min(abs(n @ n_true), 1.0))) for n in (inv, tls))
    assert inv_deg < 0.25 and tls_deg > 0.6 and tls_deg > 3 * inv_deg, (inv_deg, tls_deg)
    assert abs(abs(d) - 1.9) < 0.005


def test_ring_ransac_finds_a_ring_outnumbered_by_a_bar_across_it():
    from perception.geometry import fit_ring_ransac

    rng = np.random.default_rng(31)
    theta = rng.uniform(0, 2 * math.pi, 400)
    ring = np.column_stack([0.17 * np.cos(theta), 0.17 * np.sin(theta), np.zeros(400)]) + [0.1, 0.0, 1.6]
    ring += rng.normal(0, 0.004, ring.shape)
    bar = np.column_stack(
        [rng.uniform(-0.4, 0.6, 1600), rng.uniform(-0.2, -0.14, 1600), rng.uniform(-0.01, 0.01, 1600)]
    )
    bar += [0.0, 0.0, 1.6]
    points = np.vstack([ring, bar])
    fit = fit_ring_ransac(
        points,
        0.02,
        0.018,
        (0.07, 0.23),
        rng,
        np.array([0.0, 0.0, 1.0]),
        facing_points_per_m=400 / (2 * math.pi * 0.17),
    )
    assert fit is not None
    assert np.linalg.norm(fit.centre - [0.1, 0.0, 1.6]) < 0.01 and abs(fit.radius - 0.17) < 0.01
    assert abs(abs(fit.normal[2]) - 1.0) < 0.01
