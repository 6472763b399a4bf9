"""Fall detection from the simulator's ground truth: the referee that reports whether the robot fell.

A fall is declared, once, at the first of:
- the pelvis (Body_Hip origin) lower than `min_pelvis_height_m` (0.55 m; it stands at ~0.82 m and
  the deepest whole-body push for a lever lowers it by ~0.15 m);
- the torso or the pelvis tilted more than `max_tilt_deg` (35 deg) from upright;
- any robot geometry other than the soles touching the floor (a knee, hand or hip on the ground).
It only observes: it never changes the simulation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from sim_worlds.physics import Physics
from sim_worlds.scene import FLOOR_GEOM, ROOT_BODY


@dataclass(frozen=True)
class FallThresholds:
    min_pelvis_height_m: float = 0.55
    max_tilt_deg: float = 35.0


@dataclass(frozen=True)
class Fall:
    time_s: float
    reason: str


def tilt_deg(xmat: np.ndarray) -> float:
    """Angle between a body's z axis and the world's vertical."""
    return math.degrees(math.acos(max(-1.0, min(1.0, float(xmat.reshape(3, 3)[2, 2])))))


class FallDetector:
    name = "fall_detector"

    def __init__(self, physics: Physics, thresholds: FallThresholds = FallThresholds()):
        self._model, self._data = physics.model, physics.data
        self.thresholds = thresholds
        self.fall: Fall | None = None
        root = self._model.body(ROOT_BODY).id
        self._pelvis = root
        self._torso = self._model.body("Body_Torso").id
        self._floor = self._model.geom(FLOOR_GEOM).id
        robot_bodies = {b for b in range(self._model.nbody) if self._model.body_rootid[b] == root}
        soles = {self._model.body("rightFoot").id, self._model.body("leftFoot").id}
        self._non_sole = np.array(
            [
                self._model.geom_bodyid[g] in robot_bodies and self._model.geom_bodyid[g] not in soles
                for g in range(self._model.ngeom)
            ]
        )
        self.max_tilt_seen_deg = 0.0
        self.min_pelvis_height_seen_m = math.inf

    @property
    def fell(self) -> bool:
        return self.fall is not None

    def step(self, now_s: float) -> None:
        if self.fall is not None:
            return
        d = self._data
        height = float(d.xpos[self._pelvis][2])
        tilt = max(tilt_deg(d.xmat[self._pelvis]), tilt_deg(d.xmat[self._torso]))
        self.max_tilt_seen_deg = max(self.max_tilt_seen_deg, tilt)
        self.min_pelvis_height_seen_m = min(self.min_pelvis_height_seen_m, height)
        t = self.thresholds
        if height < t.min_pelvis_height_m:
            self.fall = Fall(now_s, f"pelvis height {height:.3f} m below {t.min_pelvis_height_m} m")
        elif tilt > t.max_tilt_deg:
            self.fall = Fall(now_s, f"torso tilt {tilt:.1f} deg above {t.max_tilt_deg} deg")
        elif d.ncon:
            g1, g2 = d.contact.geom1[: d.ncon], d.contact.geom2[: d.ncon]
            other = np.concatenate([g2[g1 == self._floor], g1[g2 == self._floor]])
            touching = other[self._non_sole[other]]
            if touching.size:
                body = mujoco.mj_id2name(self._model, mujoco.mjtObj.mjOBJ_BODY, self._model.geom_bodyid[touching[0]])
                self.fall = Fall(now_s, f"{body} touched the floor")
