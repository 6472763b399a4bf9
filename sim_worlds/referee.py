"""The run's referee: ground-truth balance, self-collision and torque figures, from the simulator.

Every control cycle it reads MuJoCo's state and keeps: the whole-body centre of mass, the centre of
pressure of the floor contacts and the support polygon of the soles that carry load (the figures a
person checks balance with), the margin of the CoP in that polygon (and its series over time, so a
result can say which skill brought it closest to the edge), contacts between two robot bodies
(self-collisions; among them, counted apart too, those of a palm or a finger against the body or
the other hand: a hand never collides with itself in the model), actuators at their force limit
(torque-limit events) and each actuator's peak share of its force limit, and, in a world with a
held ball, the throw: the instant the ball leaves the robot for good, its velocity then, and where
it first touches the floor. It is how a test or a result file judges a run; skills never see it.
It only observes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from sim_worlds.physics import Physics
from sim_worlds.scene import BALL_BODY, FLOOR_GEOM, ROOT_BODY
from supervisor.robot_model import hull_indices, convex_hull, polygon_margin
from supervisor.self_collision import hand_of

_SOLES = ("rightFoot", "leftFoot")
_LOADED_N = 10.0  # a sole carrying less than this is not part of the support polygon
_SATURATED = 0.999  # of the actuator's force range


@dataclass(frozen=True)
class BallRelease:
    """The held ball's flight by ground truth: where and how fast it left the robot, where it landed."""

    time_s: float  # the first cycle with the ball touching nothing of the robot, for good
    position: np.ndarray  # (3,) world
    velocity: np.ndarray  # (3,) world, m/s
    landed_at: np.ndarray | None = None  # (3,) world, its first floor contact after the release

    @property
    def speed_m_s(self) -> float:
        return float(np.linalg.norm(self.velocity))

    @property
    def elevation_deg(self) -> float:
        return math.degrees(math.atan2(float(self.velocity[2]), float(np.linalg.norm(self.velocity[:2]))))

    def direction_deg(self, heading_deg: float = 0.0) -> float:
        """Azimuth of the release velocity from `heading_deg` (the robot's start yaw), left positive."""
        az = math.degrees(math.atan2(float(self.velocity[1]), float(self.velocity[0]))) - heading_deg
        return (az + 180.0) % 360.0 - 180.0

    @property
    def distance_m(self) -> float | None:
        """Horizontal distance from the release point to the first floor contact."""
        if self.landed_at is None:
            return None
        return float(np.linalg.norm(self.landed_at[:2] - self.position[:2]))


@dataclass
class BalanceTruth:
    com: np.ndarray  # (3,) world
    cop: np.ndarray | None  # (2,) world, None when nothing touches the floor
    support_polygon: np.ndarray | None  # (k, 2) world, counter-clockwise
    cop_margin_m: float  # inside the polygon (negative outside), NaN without support


class Referee:
    name = "referee"

    def __init__(self, physics: Physics):
        m = physics.model
        self._m, self._d = m, physics.data
        self._floor = m.geom(FLOOR_GEOM).id
        self._root = m.body(ROOT_BODY).id
        self._robot = np.array([m.body_rootid[m.geom_bodyid[g]] == self._root for g in range(m.ngeom)])
        self._sole_geoms = {b: [g for g in range(m.ngeom) if m.geom_bodyid[g] == m.body(b).id] for b in _SOLES}
        # Per sole: its box geoms and their bottom corners in each box's frame, so a cycle takes the
        # corners of every box in one array operation.
        self._sole_boxes = {
            b: np.array([g for g in geoms if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX], dtype=np.intp)
            for b, geoms in self._sole_geoms.items()
        }
        signs = np.array([[sx, sy, -1.0] for sx in (-1, 1) for sy in (-1, 1)])
        self._sole_offsets = {b: m.geom_size[g][:, None, :] * signs for b, g in self._sole_boxes.items()}
        self._sole_outline = {b: _outline(m, boxes, self._sole_offsets[b]) for b, boxes in self._sole_boxes.items()}
        # Which geoms a contact is sorted by: a robot body's, the floor, a sole (its name) or the ball.
        self._geom_body = m.geom_bodyid.astype(np.intp)
        # Per geom: the index in _SOLES of the sole it belongs to, or -1.
        sole_index = {m.body(b).id: k for k, b in enumerate(_SOLES)}
        self._geom_sole = np.array([sole_index.get(int(self._geom_body[g]), -1) for g in range(m.ngeom)])
        self._limited = np.array([bool(m.actuator_forcelimited[a]) for a in range(m.nu)])
        self._force = np.zeros(6)
        self.latest: BalanceTruth | None = None
        self.min_cop_margin_m = math.inf
        self._times: list[float] = []  # every cycle with support: when, and the CoP's margin then
        self._margins: list[float] = []
        self._saturated_times: list[float] = []  # every cycle with an actuator at its force limit
        self.self_collision_cycles = 0
        self.self_collision_pairs: dict[str, int] = {}
        self.hand_contact_cycles = 0
        self.torque_limit_cycles = 0
        self.torque_limit_actuators: dict[str, int] = {}
        self.peak_force_ratio = np.zeros(m.nu)
        self.cycles = 0
        has_ball = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, BALL_BODY) >= 0
        self._ball = m.body(BALL_BODY).id if has_ball else None
        self._ball_qvel = int(m.jnt_dofadr[m.body_jntadr[self._ball]]) if has_ball else 0
        self._ball_held = False  # touching the robot in the latest cycle
        self._ball_flight: BallRelease | None = None  # since the last separation, until it lands
        self.ball_release: BallRelease | None = None  # the flight that ended on the floor

    def step(self, now_s: float) -> None:
        m, d = self._m, self._d
        self.cycles += 1
        total, moment, load = 0.0, np.zeros(2), np.zeros(len(_SOLES))
        pairs = set()
        ball_on_robot = ball_on_floor = False
        ncon = d.ncon
        if ncon:
            # Sorted in arrays first: most contacts are the soles' on the floor, and a Python loop
            # over every contact's struct costs more than the figures made of them.
            con = d.contact
            g1, g2 = con.geom1, con.geom2
            robot, body_of = self._robot, self._geom_body
            b1, b2 = body_of[g1], body_of[g2]
            if self._ball is not None:
                ball = (b1 == self._ball) | (b2 == self._ball)
                for i in np.flatnonzero(ball):
                    other = int(g2[i] if b1[i] == self._ball else g1[i])
                    ball_on_robot |= bool(robot[other])
                    ball_on_floor |= other == self._floor
            else:
                ball = np.zeros(ncon, dtype=bool)
            both = robot[g1] & robot[g2] & ~ball
            for i in np.flatnonzero(both):
                pairs.add("-".join(sorted((m.body(int(b1[i])).name, m.body(int(b2[i])).name))))
            floor = self._floor
            on_floor = ~ball & ~both & ((g1 == floor) | (g2 == floor))
            index = np.flatnonzero(on_floor)
            sole = self._geom_sole[np.where(g1[index] == floor, g2[index], g1[index])]
            index, sole = index[sole >= 0], sole[sole >= 0]
            if len(index):
                normal = self._normal_forces(con.efc_address)
                f = normal[index] if normal is not None else np.array([self._contact_force(int(i)) for i in index])
                total = float(f.sum())
                moment = f @ con.pos[index, :2]
                load = np.bincount(sole, weights=f, minlength=len(_SOLES))
        if pairs:
            self.self_collision_cycles += 1
            if any(hand_of(body) for p in pairs for body in p.split("-")):
                self.hand_contact_cycles += 1
            for p in pairs:
                self.self_collision_pairs[p] = self.self_collision_pairs.get(p, 0) + 1
        saturated = self._limited & (np.abs(d.actuator_force) >= _SATURATED * np.abs(m.actuator_forcerange[:, 1]))
        if saturated.any():
            self.torque_limit_cycles += 1
            self._saturated_times.append(now_s)
            for a in np.flatnonzero(saturated):
                name = m.actuator(int(a)).name
                self.torque_limit_actuators[name] = self.torque_limit_actuators.get(name, 0) + 1
        limits = np.abs(m.actuator_forcerange[:, 1])
        ratio = np.where(self._limited, np.abs(d.actuator_force) / np.where(limits > 0, limits, 1.0), 0.0)
        np.maximum(self.peak_force_ratio, ratio, out=self.peak_force_ratio)
        if self._ball is not None:
            self._follow_ball(now_s, ball_on_robot, ball_on_floor)
        com = d.subtree_com[self._root].copy()
        if total < 1.0:
            self.latest = BalanceTruth(com, None, None, math.nan)
            return
        cop = moment / total
        corners = [self._sole_corners(b) for b, fz in zip(_SOLES, load, strict=True) if fz >= _LOADED_N]
        polygon = convex_hull(np.vstack(corners)) if corners else None
        margin = polygon_margin(polygon, cop) if polygon is not None else math.nan
        if math.isfinite(margin):
            self.min_cop_margin_m = min(self.min_cop_margin_m, margin)
            self._times.append(now_s)
            self._margins.append(margin)
        self.latest = BalanceTruth(com, cop, polygon, margin)

    def _normal_forces(self, efc_address: np.ndarray) -> np.ndarray | None:
        """Every contact's normal force, as `mj_contactForce` gives it, in one array: with elliptic
        cones it is the constraint force of the contact's first row (none for a contact without
        rows); None with pyramidal cones, whose normal force takes `mj_contactForce`'s decoding."""
        if self._m.opt.cone != mujoco.mjtCone.mjCONE_ELLIPTIC:
            return None
        return np.where(efc_address >= 0, self._d.efc_force[np.maximum(efc_address, 0)], 0.0)

    def _contact_force(self, i: int) -> float:
        mujoco.mj_contactForce(self._m, self._d, i, self._force)
        return self._force[0]

    def _follow_ball(self, now_s: float, on_robot: bool, on_floor: bool) -> None:
        """A release is the first cycle the ball touches nothing of the robot; a touch before it
        lands again cancels it, so the release kept is that of the flight that ends on the floor."""
        d = self._d
        if on_robot:
            self._ball_flight = None
        elif self._ball_held and self.ball_release is None:
            vel = d.qvel[self._ball_qvel : self._ball_qvel + 3].copy()
            self._ball_flight = BallRelease(now_s, d.xpos[self._ball].copy(), vel)
        if on_floor and self._ball_flight is not None and self.ball_release is None:
            f = self._ball_flight
            self.ball_release = BallRelease(f.time_s, f.position, f.velocity, d.xpos[self._ball].copy())
            self._ball_flight = None
        self._ball_held = on_robot

    def throw_figures(self, heading_deg: float) -> dict[str, object] | None:
        """The throw by ground truth (None in a world without a ball): the release of the flight
        that ended on the floor, directions from `heading_deg` (the robot's start yaw), and the
        actuators' peak share of their force limit over the run."""
        if self._ball is None:
            return None
        peak, joint = self.peak_torque()
        rel = self.ball_release
        figures: dict[str, object] = {"released": rel is not None}
        if rel is not None:
            figures.update(
                release_time_s=round(rel.time_s, 3),
                release_speed_m_s=round(rel.speed_m_s, 3),
                release_elevation_deg=round(rel.elevation_deg, 2),
                release_direction_deg=round(rel.direction_deg(heading_deg), 2),
                release_height_m=round(float(rel.position[2]), 3),
                distance_m=None if rel.distance_m is None else round(rel.distance_m, 3),
            )
        figures.update(peak_torque_ratio=round(peak, 3), peak_torque_joint=joint)
        return figures

    def peak_torque(self) -> tuple[float, str]:
        """The highest share of its force limit any actuator reached, and that actuator's joint."""
        a = int(np.argmax(self.peak_force_ratio))
        return float(self.peak_force_ratio[a]), self._m.actuator(a).name

    def min_cop_margin_between(self, start_s: float, end_s: float) -> float | None:
        """The CoP's least margin (m) from the cycle under way at `start_s` to `end_s` (s), None
        if none had support then."""
        t = np.asarray(self._times)
        lo = max(int(np.searchsorted(t, start_s, "right")) - 1, 0)
        hi = int(np.searchsorted(t, end_s, "right"))
        return float(min(self._margins[lo:hi])) if hi > lo else None

    def torque_limit_cycles_between(self, start_s: float, end_s: float) -> int:
        """The cycles from `start_s` to `end_s` (s, both included) with an actuator at its force limit."""
        t = np.asarray(self._saturated_times)
        return int(np.searchsorted(t, end_s, "right") - np.searchsorted(t, start_s, "left"))

    def _sole_corners(self, body: str) -> np.ndarray:
        """The sole boxes' bottom corners, world x-y."""
        d = self._d
        boxes = self._sole_boxes[body]
        if not len(boxes):
            return d.body(body).xpos[None, :2].copy()
        rot = d.geom_xmat[boxes].reshape(-1, 1, 3, 3)
        corners = d.geom_xpos[boxes][:, None, :] + (rot @ self._sole_offsets[body][..., None])[..., 0]
        return corners[..., :2].reshape(-1, 2)[self._sole_outline[body]]

    def figures(self) -> dict[str, object]:
        return {
            "min_cop_margin_m": round(self.min_cop_margin_m, 4) if math.isfinite(self.min_cop_margin_m) else None,
            "self_collision_cycles": self.self_collision_cycles,
            "self_collision_pairs": dict(sorted(self.self_collision_pairs.items())),
            "hand_contact_cycles": self.hand_contact_cycles,
            "torque_limit_cycles": self.torque_limit_cycles,
            "torque_limit_actuators": dict(sorted(self.torque_limit_actuators.items())),
        }


def _outline(m: mujoco.MjModel, boxes: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Which of a sole's box corners (`offsets`: per box, its bottom corners in the box frame) are
    corners of the sole's outline. When every bottom lies in one plane parallel to the foot's x-y
    plane, the outline's corners are the same in any pose (the projection to the floor is affine),
    so the hull of the soles in contact needs only these; otherwise every corner is kept."""
    every = np.arange(offsets.shape[0] * offsets.shape[1])
    if not len(boxes):
        return every
    rot = np.array([_quat_mat(m.geom_quat[g]) for g in boxes])[:, None]
    local = m.geom_pos[boxes][:, None, :] + (rot @ offsets[..., None])[..., 0]
    z = local[..., 2]
    tilted = np.abs(rot[:, 0, 2, :2]).max() > 1e-9
    if tilted or np.ptp(z) > 1e-9:
        return every
    return np.array(sorted(hull_indices(local[..., :2].reshape(-1, 2))), dtype=np.intp)


def _quat_mat(quat: np.ndarray) -> np.ndarray:
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, quat)
    return mat.reshape(3, 3)
