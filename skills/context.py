"""What a skill may use: the robot model, the run's clock, the channels, perception, walking, odometry.

One `SkillContext` is shared by every skill of a run (the executive's, or a test's), so what one
skill learns (the valve estimate, where the robot stands) is there for the next. Skills read
hubo-state and perception from it and get their own supervisor client from it; nothing in it lets
a skill write hubo-ref or read the simulator. It wires services; it decides nothing.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from lowlevel.messages import HUBO_STATE, read_state
from motion.odometry import Odometry
from motion.stream_player import StreamPlayer
from perception.detections import ValveTarget
from perception.obstacle_map import BodyCapsules
from supervisor.client import SupervisorClient
from supervisor.robot_model import RobotModel

if TYPE_CHECKING:
    from motion.walker import Walker
    from perception.valve_perception import ValvePerception

LogFn = Callable[[str, str], None]  # (level: INFO | WARN | ERROR, message)


def _quiet(level: str, message: str) -> None:
    return None


@dataclass
class SkillContext:
    robot: RobotModel
    clock: Callable[[], float]
    namespace: Any  # the run's channels (MemoryNamespace in lock-step, ShmNamespace in real time)
    target: ValveTarget  # what the mission says to look for (colour, kind): never where it is
    odometry: Odometry
    perception: ValvePerception
    walker: Walker
    log: LogFn = _quiet
    player: StreamPlayer = field(default_factory=StreamPlayer)  # streams fast motions at 200 Hz
    _state_channel: Any = field(default=None, init=False, repr=False)
    _clients: dict[str, SupervisorClient] = field(default_factory=dict, init=False, repr=False)

    def client(self, requester: str) -> SupervisorClient:
        """This requester's supervisor client (one per name, reused)."""
        if requester not in self._clients:
            self._clients[requester] = SupervisorClient.open(requester, self.namespace, self.clock)
        return self._clients[requester]

    def state(self) -> np.ndarray | None:
        """The newest hubo-state, or None before the daemon has published one."""
        if self._state_channel is None:
            self._state_channel = self.namespace.open(HUBO_STATE)
        return read_state(self._state_channel)


def build_context(
    robot: RobotModel, namespace: Any, target: ValveTarget, clock: Callable[[], float], log: LogFn = _quiet
) -> SkillContext:
    """The context with its services (odometry, perception, walker, stream player); the caller
    steps the last three.

    The walker and the stream player are stepped every control cycle (200 Hz) and perception every `perception.period_s`,
    by the lock-step runner or by the executive process's loop in real time.
    """
    from motion.walker import Walker
    from perception.valve_perception import ValvePerception

    odometry = Odometry(robot)
    ctx = SkillContext(
        robot=robot,
        clock=clock,
        namespace=namespace,
        target=target,
        odometry=odometry,
        perception=None,
        walker=None,
        log=log,
    )
    ctx.perception = ValvePerception(namespace, target, camera_pose=lambda: _camera_pose(ctx), body=lambda: _body(ctx))
    ctx.walker = Walker(robot, ctx.client("walker"), odometry, ctx.state)
    return ctx


def _camera_pose(ctx: SkillContext) -> np.ndarray | None:
    state = ctx.state()
    return None if state is None else ctx.odometry.camera_pose(state)


def _body(ctx: SkillContext) -> BodyCapsules | None:
    state = ctx.state()
    return None if state is None else ctx.odometry.body_capsules(state)
