"""Logs a MuJoCo scene to rerun: every body's primitives once, then each moving body's pose over time.

Entities live under `world/bodies/<body>`; poses go out in batches (`send_columns`) on the `sim_time`
timeline, and only when a body has moved by more than a deadband, so logging a whole run costs
little. It only observes the simulation, never changes it.
"""

from __future__ import annotations

import math
from collections import defaultdict

import mujoco
import numpy as np
import rerun as rr

from sim_worlds.physics import Physics

TIMELINE = "sim_time"
_G = mujoco.mjtGeom


def _wxyz_to_xyzw(q: np.ndarray) -> np.ndarray:
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)


FLOOR_RGBA = [92, 97, 102, 255]  # the checker texture's mean: rerun shows no MuJoCo textures


def _rgba(model: mujoco.MjModel, g: int) -> list[int]:
    if model.geom_matid[g] >= 0 and model.mat_texid[model.geom_matid[g]].max() >= 0:
        return FLOOR_RGBA
    rgba = model.mat_rgba[model.geom_matid[g]] if model.geom_matid[g] >= 0 else model.geom_rgba[g]
    return [int(255 * c) for c in rgba]


def log_static_geometry(rec: rr.RecordingStream, model: mujoco.MjModel, root: str = "world/bodies") -> None:
    """Every geom, as a rerun primitive in its body's frame (planes become large thin boxes)."""
    shapes: dict[int, dict[str, list]] = defaultdict(lambda: defaultdict(list))
    for g in range(model.ngeom):
        b = int(model.geom_bodyid[g])
        t = model.geom_type[g]
        pos, quat = model.geom_pos[g], _wxyz_to_xyzw(model.geom_quat[g])
        size, color = model.geom_size[g], _rgba(model, g)
        s = shapes[b]
        if t == _G.mjGEOM_BOX or t == _G.mjGEOM_PLANE:
            half = [8.0, 8.0, 0.001] if t == _G.mjGEOM_PLANE else size
            s["box_half"].append(half)
            s["box_pos"].append(pos)
            s["box_q"].append(quat)
            s["box_c"].append(color)
        elif t == _G.mjGEOM_CAPSULE:
            rot = model.geom_quat[g]
            axis = np.zeros(3)
            mujoco.mju_rotVecQuat(axis, np.array([0.0, 0.0, 1.0]), rot)
            s["cap_pos"].append(pos - axis * size[1])
            s["cap_len"].append(2 * size[1])
            s["cap_r"].append(size[0])
            s["cap_q"].append(quat)
            s["cap_c"].append(color)
        elif t == _G.mjGEOM_CYLINDER:
            s["cyl_pos"].append(pos)
            s["cyl_len"].append(2 * size[1])
            s["cyl_r"].append(size[0])
            s["cyl_q"].append(quat)
            s["cyl_c"].append(color)
        elif t in (_G.mjGEOM_SPHERE, _G.mjGEOM_ELLIPSOID):
            half = [size[0]] * 3 if t == _G.mjGEOM_SPHERE else size
            s["ell_half"].append(half)
            s["ell_pos"].append(pos)
            s["ell_q"].append(quat)
            s["ell_c"].append(color)
    for b, s in shapes.items():
        path = f"{root}/{model.body(b).name or f'body_{b}'}"
        if s["box_half"]:
            rec.log(
                f"{path}/boxes",
                rr.Boxes3D(
                    half_sizes=s["box_half"],
                    centers=s["box_pos"],
                    quaternions=s["box_q"],
                    colors=s["box_c"],
                    fill_mode="solid",
                ),
                static=True,
            )
        if s["cap_len"]:
            rec.log(
                f"{path}/capsules",
                rr.Capsules3D(
                    lengths=s["cap_len"],
                    radii=s["cap_r"],
                    translations=s["cap_pos"],
                    quaternions=s["cap_q"],
                    colors=s["cap_c"],
                    fill_mode="solid",
                ),
                static=True,
            )
        if s["cyl_len"]:
            rec.log(
                f"{path}/cylinders",
                rr.Cylinders3D(
                    lengths=s["cyl_len"],
                    radii=s["cyl_r"],
                    centers=s["cyl_pos"],
                    quaternions=s["cyl_q"],
                    colors=s["cyl_c"],
                    fill_mode="solid",
                ),
                static=True,
            )
        if s["ell_half"]:
            rec.log(
                f"{path}/spheres",
                rr.Ellipsoids3D(
                    half_sizes=s["ell_half"],
                    centers=s["ell_pos"],
                    quaternions=s["ell_q"],
                    colors=s["ell_c"],
                    fill_mode="solid",
                ),
                static=True,
            )


def body_reach(model: mujoco.MjModel, body: int) -> float:
    """How far (m) the body's geometry reaches from the body's origin: 0 for a body without geoms."""
    geoms = np.flatnonzero(model.geom_bodyid == body)
    return float(max((np.linalg.norm(model.geom_pos[g]) + model.geom_rbound[g] for g in geoms), default=0.0))


class BodyPoseLogger:
    """Samples the world pose of every moving body and sends them to rerun in batches.

    A body's pose is kept only when some point of its geometry has moved more than `deadband_m`
    since the last pose kept for it (the origin's displacement plus the turn times the geometry's
    reach): rerun shows the latest pose at any time, so nothing is ever drawn further than the
    deadband from where it is, and a body at rest (a foot on the floor, the valve before the hand
    arrives, a hand's fingers chattering by a millimetre or two) costs nothing. The default is
    under a pixel of the blueprint's 3D view (about 8 mm a pixel at the valve)."""

    name = "rerun_bodies"

    def __init__(
        self,
        physics: Physics,
        rec: rr.RecordingStream,
        root: str = "world/bodies",
        batch: int = 300,
        deadband_m: float = 0.005,
    ):
        if not (math.isfinite(deadband_m) and deadband_m >= 0.0):
            raise ValueError(f"BodyPoseLogger: deadband_m must be a length >= 0 in m, got {deadband_m!r}")
        self._model, self._data, self._rec = physics.model, physics.data, rec
        self._root = root
        self._batch = batch
        self._deadband_m = deadband_m
        m = self._model
        self._moving = [b for b in range(1, m.nbody) if m.body_weldid[b] != 0]
        self._paths = [f"{root}/{m.body(b).name or f'body_{b}'}" for b in self._moving]
        self._reach = np.array([body_reach(m, b) for b in self._moving])
        # the pose last kept per moving body; none yet, so the first step keeps every pose
        self._kept_pos = np.full((len(self._moving), 3), np.inf)
        self._kept_quat = np.zeros((len(self._moving), 4))
        self._steps = 0
        self._times: list[np.ndarray] = []
        self._bodies: list[np.ndarray] = []
        self._pos: list[np.ndarray] = []
        self._quat: list[np.ndarray] = []
        log_static_geometry(rec, m, root)
        for b in range(1, m.nbody):
            if m.body_weldid[b] == 0:  # static bodies: one pose, forever
                rec.log(
                    f"{root}/{m.body(b).name or f'body_{b}'}",
                    rr.Transform3D(translation=physics.data.xpos[b], quaternion=_wxyz_to_xyzw(physics.data.xquat[b])),
                    static=True,
                )

    def step(self, now_s: float) -> None:
        pos = self._data.xpos[self._moving]
        quat = _wxyz_to_xyzw(self._data.xquat[self._moving])
        # q and -q are the same rotation: the angle between two unit quaternions is 2 acos |q1.q2|
        turn = 2.0 * np.arccos(np.minimum(np.abs(np.einsum("ij,ij->i", quat, self._kept_quat)), 1.0))
        moved = np.linalg.norm(pos - self._kept_pos, axis=1) + self._reach * turn > self._deadband_m
        idx = np.flatnonzero(moved)
        if len(idx):
            self._kept_pos[idx], self._kept_quat[idx] = pos[idx], quat[idx]
            self._times.append(np.full(len(idx), now_s))
            self._bodies.append(idx)
            self._pos.append(pos[idx])
            self._quat.append(quat[idx])
        self._steps += 1
        if self._steps >= self._batch:
            self.flush()

    def flush(self) -> None:
        self._steps = 0
        if not self._times:
            return
        bodies = np.concatenate(self._bodies)
        order = np.argsort(bodies, kind="stable")  # by body, each body's samples still in time order
        bodies, times = bodies[order], np.concatenate(self._times)[order]
        pos, quat = np.concatenate(self._pos)[order], np.concatenate(self._quat)[order]
        starts = np.flatnonzero(np.r_[True, bodies[1:] != bodies[:-1]])
        for lo, hi in zip(starts, np.r_[starts[1:], len(bodies)], strict=True):
            rr.send_columns(
                self._paths[bodies[lo]],
                indexes=[rr.TimeColumn(TIMELINE, duration=times[lo:hi])],
                columns=rr.Transform3D.columns(translation=pos[lo:hi], quaternion=quat[lo:hi]),
                recording=self._rec,
            )
        self._times, self._bodies, self._pos, self._quat = [], [], [], []
