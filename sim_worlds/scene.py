"""Builds the MuJoCo scene of a world with `mujoco.MjSpec`: robot, valve, wall or stand, floor, lights, distractors.

The valve is a real hinge: it turns only when the applied torque beats its friction (`frictionloss`
= resistance at the rim or handle end x lever arm) and damping, and the lever stops at 0 and 90 deg.
Nothing here steps the simulation or reads sensors; it only builds models and initial states.

Valve frame: its origin is the valve centre (wheel hub / lever pivot); local +x is the face normal,
pointing out of the face towards whoever turns it. The wheel angle is positive counter-clockwise as
seen from the front (the DRC Finals' direction). The lever's handle points to local +y (the right of
a robot facing it) and its angle is positive pushing the handle down, from 0 (horizontal) to 90 deg.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from lowlevel.joints import HOME_POSTURE, HUBO2PLUS_JOINTS
from sim_worlds.world_file import ROBOT_MJCF, Ball, Box, Disk, HeldBall, Pipe, Ring, Valve, World

VALVE_JOINT = "valve_hinge"
VALVE_BODY = "valve"
ROOT_BODY = "Body_Hip"
FLOOR_GEOM = "floor"
WORLD_CONTYPE, WORLD_CONAFFINITY = 1, 6  # see the collision bits, HAND_CONTACT in robots/hubo2plus_hand.py
STEM_LENGTH_M = 0.12  # valve face to the wall's front face
VALVE_DAMPING = 0.3  # N m s/rad: the packing's viscous part, on top of the friction
RIM_SEGMENTS = 24
BALL_BODY = "ball"
BALL_GEOM = "ball_geom"
BALL_TEE = "ball_tee"
#: A held ball starts centred on the right hand's grasp site with each finger's three knuckles at
#: these angles (rad), where the fingers and thumb close around a 73 mm ball. The hand's boards
#: start limp (no duty) and limp fingers let a ball slip out within about half a second, so the
#: ball also rests on a tee, a thin post with three pegs under it, until the fingers are driven
#: closed and the arm lifts it off.
HELD_BALL_GRIP: dict[str, float] = {"RF1": 0.8, "RF2": 1.1, "RF3": 0.75, "RF4": 0.75, "RF5": 1.0}
TEE_GAP_M = 0.002  # between the ball and the pegs at the start
TEE_PEG_RADIUS_M = 0.005
TEE_POST_RADIUS_M = 0.004


@dataclass(frozen=True)
class Scene:
    """A compiled world: the model and the robot's standing start state."""

    world: World
    model: mujoco.MjModel
    home_qpos: np.ndarray
    actuator_names: tuple[str, ...]

    @property
    def has_valve(self) -> bool:
        return self.world.valve is not None

    def reset(self, data: mujoco.MjData) -> None:
        """Put the robot at its start pose, standing in the home posture, with the controls holding it."""
        mujoco.mj_resetData(self.model, data)
        data.qpos[:] = self.home_qpos
        for i, name in enumerate(self.actuator_names):
            data.ctrl[i] = HOME_POSTURE.get(name, 0.0)
        mujoco.mj_forward(self.model, data)


def yaw_quat(yaw_rad: float) -> list[float]:
    return [math.cos(yaw_rad / 2), 0.0, 0.0, math.sin(yaw_rad / 2)]


def _rgba(rgb: list[float]) -> list[float]:
    return [*rgb, 1.0]


def _world_geom(body: mujoco.MjsBody, **attrs) -> mujoco.MjsGeom:
    g = body.add_geom(**attrs)
    g.contype, g.conaffinity = WORLD_CONTYPE, WORLD_CONAFFINITY
    return g


def _capsule_ring(body: mujoco.MjsBody, radius: float, tube: float, rgba: list[float], name: str) -> None:
    """A torus in the body's y-z plane, as capsules whose ends meet on the circle."""
    for k in range(RIM_SEGMENTS):
        a0, a1 = 2 * math.pi * k / RIM_SEGMENTS, 2 * math.pi * (k + 1) / RIM_SEGMENTS
        p0 = [0.0, radius * math.cos(a0), radius * math.sin(a0)]
        p1 = [0.0, radius * math.cos(a1), radius * math.sin(a1)]
        _world_geom(
            body,
            name=f"{name}_{k}",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[*p0, *p1],
            size=[tube, 0, 0],
            rgba=rgba,
            friction=[1.0, 0.02, 0.001],
        )


def _add_valve(spec: mujoco.MjSpec, valve: Valve) -> None:
    yaw = math.radians(valve.yaw_deg)
    centre = np.array(valve.position, dtype=float)
    rgba = _rgba(valve.color)
    metal = [0.45, 0.45, 0.48, 1.0]

    # The mount: the stem from the valve back into a wall or onto a stand (static world geometry).
    mount = spec.worldbody.add_body(name="valve_mount", pos=list(centre), quat=yaw_quat(yaw))
    _world_geom(
        mount,
        name="valve_stem",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        fromto=[-STEM_LENGTH_M, 0, 0, -0.02, 0, 0],
        size=[0.02, 0, 0],
        rgba=metal,
    )
    if valve.mount == "wall":
        _world_geom(
            mount,
            name="wall",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[-STEM_LENGTH_M - 0.05, 0, 1.1 - centre[2]],
            size=[0.05, 1.5, 1.1],
            rgba=[0.82, 0.80, 0.76, 1.0],
        )
    else:
        _world_geom(
            mount,
            name="stand_plate",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[-STEM_LENGTH_M - 0.02, 0, 0],
            size=[0.02, 0.12, 0.12],
            rgba=metal,
        )
        _world_geom(
            mount,
            name="stand_post",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[-STEM_LENGTH_M - 0.06, 0, -centre[2] / 2],
            size=[0.04, 0.04, centre[2] / 2],
            rgba=metal,
        )
        _world_geom(
            mount,
            name="stand_foot",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[-STEM_LENGTH_M - 0.06, 0, -centre[2] + 0.01],
            size=[0.25, 0.25, 0.01],
            rgba=metal,
        )

    body = mount.add_body(name=VALVE_BODY, pos=[0, 0, 0])
    if valve.type == "wheel":
        r, tube = valve.radius_m, valve.rim_tube_radius_m
        _capsule_ring(body, r, tube, rgba, "valve_rim")
        for k in range(valve.spokes):
            a = 2 * math.pi * k / valve.spokes + math.pi / 2
            _world_geom(
                body,
                name=f"valve_spoke_{k}",
                type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                fromto=[0, 0, 0, 0, r * math.cos(a), r * math.sin(a)],
                size=[tube * 0.7, 0, 0],
                rgba=rgba,
            )
        _world_geom(
            body,
            name="valve_hub",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            fromto=[-0.02, 0, 0, 0.02, 0, 0],
            size=[0.035, 0, 0],
            rgba=rgba,
        )
        mass = 2.0 * math.pi * r * math.pi * tube**2 * 7800 * 0.5 + 0.3  # hollow steel rim + hub
        inertia_axis = mass * r * r
        body.mass, body.ipos = mass, [0, 0, 0]
        body.inertia = [inertia_axis, inertia_axis / 2, inertia_axis / 2]
        lever_arm, axis, limits = r, [1, 0, 0], None
    else:
        length = valve.handle_length_m
        _world_geom(
            body,
            name="valve_hub",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            fromto=[-0.02, 0, 0, 0.03, 0, 0],
            size=[0.03, 0, 0],
            rgba=metal,
        )
        _world_geom(
            body,
            name="valve_handle",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            pos=[0.03, length / 2, 0],
            size=[0.012, length / 2, 0.015],
            rgba=rgba,
            friction=[1.0, 0.02, 0.001],
        )
        _world_geom(
            body,
            name="valve_grip",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[0.03, length * 0.6, 0, 0.03, length, 0],
            size=[0.02, 0, 0],
            rgba=rgba,
        )
        mass = 0.9
        body.mass, body.ipos = mass, [0.03, length / 2, 0]
        body.inertia = [mass * length**2 / 12, 1e-3, mass * length**2 / 12]
        lever_arm, axis, limits = length, [-1, 0, 0], [0.0, math.pi / 2]
    joint = body.add_joint(
        name=VALVE_JOINT,
        type=mujoco.mjtJoint.mjJNT_HINGE,
        axis=axis,
        frictionloss=valve.resistance_n * lever_arm,
        damping=VALVE_DAMPING,
        armature=0.02,
    )
    if limits is None:
        joint.limited = mujoco.mjtLimited.mjLIMITED_FALSE  # the robot file's default limits joints
    else:
        joint.range = limits
        joint.limited = mujoco.mjtLimited.mjLIMITED_TRUE
        joint.solref_limit = [0.005, 1.0]
    # Stiffer friction constraint than the default, so a torque below the resistance does not creep.
    joint.solref_friction = [0.002, 1.0]
    joint.solimp_friction = [0.998, 0.999, 0.001, 0.5, 2.0]
    spec.add_sensor(
        name="valve_angle",
        type=mujoco.mjtSensor.mjSENS_JOINTPOS,
        objtype=mujoco.mjtObj.mjOBJ_JOINT,
        objname=VALVE_JOINT,
    )


def _add_distractor(spec: mujoco.MjSpec, index: int, d) -> None:
    yaw = math.radians(d.yaw_deg)
    body = spec.worldbody.add_body(name=f"distractor_{index}", pos=list(d.position), quat=yaw_quat(yaw))
    rgba = _rgba(d.color)
    name = f"distractor_{index}_geom"
    if isinstance(d, Disk):
        _world_geom(
            body,
            name=name,
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            fromto=[-d.thickness_m / 2, 0, 0, d.thickness_m / 2, 0, 0],
            size=[d.radius_m, 0, 0],
            rgba=rgba,
        )
    elif isinstance(d, Ring):
        _capsule_ring(body, d.radius_m, d.tube_radius_m, rgba, name)
    elif isinstance(d, Pipe):
        end = [0, 0, d.length_m / 2] if d.vertical else [0, d.length_m / 2, 0]
        _world_geom(
            body,
            name=name,
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            fromto=[-e for e in end] + end,
            size=[d.radius_m, 0, 0],
            rgba=rgba,
        )
    elif isinstance(d, Ball):
        _world_geom(body, name=name, type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[d.radius_m, 0, 0], rgba=rgba)
    elif isinstance(d, Box):
        _world_geom(body, name=name, type=mujoco.mjtGeom.mjGEOM_BOX, size=[s / 2 for s in d.size_m], rgba=rgba)
    else:  # pragma: no cover - the schema's union is closed
        raise TypeError(f"unknown distractor {d!r}")


def _add_environment(spec: mujoco.MjSpec, world: World) -> None:
    tex = spec.add_texture(
        name="floor_checker",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        width=256,
        height=256,
        rgb1=[0.32, 0.34, 0.36],
        rgb2=[0.40, 0.42, 0.44],
    )
    mat = spec.add_material(name="floor_mat", texrepeat=[8, 8], reflectance=0.0)
    mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = tex.name
    floor = _world_geom(
        spec.worldbody,
        name=FLOOR_GEOM,
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[8, 8, 0.1],
        material="floor_mat",
        friction=[1.0, 0.02, 0.001],
    )
    floor.pos = [0, 0, 0]
    s = world.lighting.scale
    spec.visual.headlight.ambient = [0.25 * s] * 3
    spec.visual.headlight.diffuse = [0.35 * s] * 3
    spec.visual.headlight.specular = [0.05] * 3
    spec.worldbody.add_light(
        name="sun",
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        pos=[0, 0, 4],
        dir=[0.3, 0.2, -1.0],
        diffuse=[0.6 * s] * 3,
        specular=[0.1] * 3,
        castshadow=False,
    )
    # Off-screen buffer for the 640x480 head camera; no shadows or multisampling on a CPU renderer.
    spec.visual.global_.offwidth, spec.visual.global_.offheight = 640, 480
    spec.visual.quality.shadowsize = 0
    spec.visual.quality.offsamples = 0


def build_scene(world: World) -> Scene:
    """Compile the world into a MuJoCo model with the robot standing at its start pose."""
    spec = mujoco.MjSpec.from_file(str(ROBOT_MJCF))
    spec.modelname = world.name
    start = world.robot.start
    root = spec.body(ROOT_BODY)
    root.pos = [start.x, start.y, root.pos[2]]
    root.quat = yaw_quat(math.radians(start.yaw_deg))
    _add_environment(spec, world)
    if world.valve is not None:
        _add_valve(spec, world.valve)
    for i, d in enumerate(world.distractors):
        _add_distractor(spec, i, d)
    model = spec.compile()
    if world.ball is None:
        return Scene(world, model, _standing_qpos(model), tuple(HUBO2PLUS_JOINTS))
    # The ball goes where the gripping hand is once the robot stands, so the model is built twice.
    _add_held_ball(spec, world.ball, _grasp_point(model))
    model = spec.compile()
    return Scene(world, model, _standing_qpos(model), tuple(HUBO2PLUS_JOINTS))


def _grasp_point(model: mujoco.MjModel) -> list[float]:
    data = mujoco.MjData(model)
    data.qpos[:] = _standing_qpos(model)
    mujoco.mj_kinematics(model, data)
    return data.site("rightGrasp").xpos.tolist()


def _add_held_ball(spec: mujoco.MjSpec, ball: HeldBall, at: list[float]) -> None:
    """A free ball (a solid sphere's inertia) that collides with the floor, the world and both hands,
    and the tee under it (static world geometry)."""
    peg_ring = 0.3 * ball.radius_m  # the pegs touch the ball just off its lowest point
    top = at[2] - math.sqrt((ball.radius_m + TEE_PEG_RADIUS_M) ** 2 - peg_ring**2) - TEE_GAP_M
    tee = spec.worldbody.add_body(name=BALL_TEE, pos=[at[0], at[1], 0.0])
    grey = [0.45, 0.45, 0.48, 1.0]
    _world_geom(
        tee, type=mujoco.mjtGeom.mjGEOM_CYLINDER, fromto=[0, 0, 0, 0, 0, top], size=[TEE_POST_RADIUS_M, 0, 0], rgba=grey
    )
    for k in range(3):
        a = 2 * math.pi * k / 3
        _world_geom(
            tee,
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            pos=[peg_ring * math.cos(a), peg_ring * math.sin(a), top],
            size=[TEE_PEG_RADIUS_M, 0, 0],
            rgba=grey,
        )
        _world_geom(
            tee,
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[0, 0, top, peg_ring * math.cos(a), peg_ring * math.sin(a), top],
            size=[0.003, 0, 0],
            rgba=grey,
        )
    body = spec.worldbody.add_body(name=BALL_BODY, pos=at)
    body.add_freejoint(name="ball_free")
    body.mass = ball.mass_kg
    inertia = 0.4 * ball.mass_kg * ball.radius_m**2
    body.inertia = [inertia] * 3
    body.explicitinertial = True
    body.add_geom(
        name=BALL_GEOM,
        type=mujoco.mjtGeom.mjGEOM_SPHERE,
        size=[ball.radius_m, 0, 0],
        rgba=_rgba(ball.color),
        friction=[ball.friction, 0.005, 0.0001],
        contype=WORLD_CONTYPE,
        conaffinity=WORLD_CONTYPE | WORLD_CONAFFINITY | 8,
    )


def _standing_qpos(model: mujoco.MjModel) -> np.ndarray:
    """qpos with the home posture and the pelvis lowered until the soles rest on the floor."""
    data = mujoco.MjData(model)
    for name, value in HOME_POSTURE.items():
        data.joint(name).qpos = value
    if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, BALL_BODY) >= 0:
        for finger, value in HELD_BALL_GRIP.items():
            for knuckle in (1, 2, 3):
                data.joint(f"{finger}_k{knuckle}").qpos = value
    mujoco.mj_kinematics(model, data)
    sole_bottom = min(data.body(foot).xpos[2] for foot in ("rightFoot", "leftFoot"))
    data.qpos[2] -= sole_bottom
    return data.qpos.copy()
