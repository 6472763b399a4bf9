"""The physics component: a scene's MjData stepped at the runner's base rate, with external pushes.

Everything that touches the robot's body goes through actuator controls written by other
components (the posture hold now, the simulated motor boards later); this module never decides
what the robot does. Pushes (`apply_push`) are for disturbance tests: a force on a body for a time.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from sim_worlds.scene import Scene


@dataclass(frozen=True)
class Push:
    body: str
    force_n: tuple[float, float, float]
    start_s: float
    duration_s: float


class Physics:
    """Owns the MjData of a scene; `step` advances it by one model timestep."""

    name = "physics"

    def __init__(self, scene: Scene):
        self.scene = scene
        self.model = scene.model
        self.data = mujoco.MjData(scene.model)
        scene.reset(self.data)
        self._pushes: list[tuple[int, Push]] = []

    @property
    def timestep_s(self) -> float:
        return float(self.model.opt.timestep)

    def apply_push(self, push: Push) -> None:
        self._pushes.append((self.model.body(push.body).id, push))

    def step(self, now_s: float) -> None:
        self.data.xfrc_applied[:] = 0.0
        for body_id, p in self._pushes:
            if p.start_s <= now_s < p.start_s + p.duration_s:
                self.data.xfrc_applied[body_id, :3] = np.asarray(p.force_n)
        mujoco.mj_step(self.model, self.data)


class PostureHold:
    """Holds a joint posture by writing the position actuators' targets directly.

    This stands in for the whole low-level stack until hubo-daemon and the boards drive the
    actuators over the simulated bus.
    """

    name = "posture_hold"

    def __init__(self, physics: Physics, posture: dict[str, float]):
        self._data = physics.data
        names = physics.scene.actuator_names
        self._ctrl = np.array([posture.get(n, 0.0) for n in names])

    def step(self, now_s: float) -> None:
        self._data.ctrl[: len(self._ctrl)] = self._ctrl
