"""The physics component: a scene's MjData stepped at the runner's base rate, with external pushes.

Everything that touches the robot's body goes through actuator controls written by other
components (the posture hold now, the simulated motor boards later); this module never decides
what the robot does. Pushes (`apply_push`) are for disturbance tests and a world's `disturbances`:
a force on a body for a time. `snapshot`/`restore` carry the bodies' state (MuJoCo's integration
state, less the time) across processes, for a lock-step run resumed from its checkpoint.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from sim_worlds.scene import Scene
from sim_worlds.world_file import Disturbance


@dataclass(frozen=True)
class Push:
    body: str
    force_n: tuple[float, float, float]
    start_s: float
    duration_s: float


#: What a snapshot holds: positions, velocities, actuator activations, warm start, controls, applied
#: forces, mocap; not the time (the runner that restores it has its own clock).
SNAPSHOT_STATE = int(mujoco.mjtState.mjSTATE_INTEGRATION) & ~int(mujoco.mjtState.mjSTATE_TIME)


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

    def snapshot(self) -> list[float]:
        state = np.empty(mujoco.mj_stateSize(self.model, SNAPSHOT_STATE))
        mujoco.mj_getState(self.model, self.data, state, SNAPSHOT_STATE)
        return state.tolist()

    def restore(self, state: list[float]) -> None:
        """Put the bodies where a snapshot of the same scene had them; ValueError if it does not fit."""
        size = mujoco.mj_stateSize(self.model, SNAPSHOT_STATE)
        if len(state) != size:
            raise ValueError(f"a physics snapshot of {len(state)} values; this scene's has {size}")
        mujoco.mj_setState(self.model, self.data, np.asarray(state, dtype=float), SNAPSHOT_STATE)
        mujoco.mj_forward(self.model, self.data)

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


class DisturbanceSchedule:
    """A world's `disturbances` as pushes on the physics: each `at_s` one at that mission time, each
    `at_node` one when that node first starts (the runner that knows the tree says when)."""

    def __init__(self, physics: Physics, disturbances: list[Disturbance], mission_time_s: float = 0.0):
        """`mission_time_s`: the mission time at this runner's time 0 (a resumed run's time spent);
        a push that ended before it is not repeated."""
        self._physics = physics
        self._by_node: dict[str, list[Disturbance]] = {}
        self.applied: list[dict] = []
        for d in disturbances:
            if d.at_node is not None:
                self._by_node.setdefault(d.at_node, []).append(d)
            elif d.at_s + d.duration_s > mission_time_s:
                self._push(d, d.at_s - mission_time_s)

    def node_names(self) -> set[str]:
        return set(self._by_node)

    def forget(self, node: str) -> None:
        """`node` started before this runner did (a resumed run): its pushes were applied then."""
        self._by_node.pop(node, None)

    def node_started(self, node: str, now_s: float) -> None:
        for d in self._by_node.pop(node, []):
            self._push(d, now_s)

    def push_now(self, d: Disturbance, now_s: float) -> None:
        """`d` from `now_s` (a runner that learns the mission time late, in real time)."""
        self._push(d, now_s)

    def _push(self, d: Disturbance, start_s: float) -> None:
        self._physics.apply_push(Push(d.body, tuple(d.force_n), start_s, d.duration_s))
        self.applied.append(
            {"body": d.body, "force_n": list(d.force_n), "start_s": round(start_s, 3), "duration_s": d.duration_s}
        )
