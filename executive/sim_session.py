"""A lock-step simulation session: the world, the runner and the components every run has.

It wires onto one `LockstepRunner` the physics at 1 kHz, fall detection and rerun logging, and on
request the low level (boards, buses, hubo-daemon), the supervisor, and what skills need (head
camera, perception, walker). The executive and tests add their own components to the same runner.
It owns no robot behaviour: what the robot does comes from the components added.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

from executive.recording import Recording
from lowlevel.joints import HOME_POSTURE
from sim_worlds.fall_detector import FallDetector, tilt_deg
from sim_worlds.lockstep import (
    ORDER_ACTUATION,
    ORDER_EXECUTIVE,
    ORDER_OBSERVER,
    ORDER_PHYSICS,
    ORDER_SUPERVISOR,
    ComponentFailure,
    LockstepRunner,
)
from sim_worlds.physics import Physics, PostureHold
from sim_worlds.rerun_bodies import BodyPoseLogger
from sim_worlds.robot_stack import PostureReference, SimulatedLowLevel
from sim_worlds.scene import VALVE_JOINT, build_scene
from sim_worlds.world_file import World

if TYPE_CHECKING:
    from perception.valve_detector import ValveTarget
    from skills.context import SkillContext

CONTROL_PERIOD_S = 0.005  # 200 Hz, Hubo-Ach's cycle
LOG_PERIOD_S = 1.0 / 25.0  # poses and metrics in the recording


def valve_target(world: World) -> ValveTarget:
    """What the mission tells perception to look for in this world: the valve's colour, kind and,
    for a wheel, its spoke count.

    The task description an operator gives (as DRC teams gave their fitters the expected radius;
    the DRC valves' drawings were published), never the valve's pose. The spoke count matters on a
    small or low wheel: from the stance the head sees it from above at its neck's pitch limit and
    often only one spoke whole, whose angle is right only modulo the real spoke pitch. A world
    without a valve still gets a target: the default red wheel.
    """
    from perception.valve_detector import ValveTarget

    valve = world.valve
    if valve is None:
        return ValveTarget((0.80, 0.08, 0.06), kind="wheel")
    return ValveTarget(tuple(valve.color), kind=valve.type, spokes=valve.spokes if valve.type == "wheel" else None)


class MetricsLogger:
    """Balance and valve figures as rerun time series."""

    name = "metrics"

    def __init__(self, physics: Physics, recording: Recording):
        self._p, self._rec = physics, recording
        m = physics.model
        self._pelvis, self._torso = m.body("Body_Hip").id, m.body("Body_Torso").id
        self._valve_qpos = m.jnt_qposadr[m.joint(VALVE_JOINT).id] if physics.scene.has_valve else None

    def step(self, now_s: float) -> None:
        d = self._p.data
        self._rec.scalar("metrics/tilt_deg/torso", now_s, tilt_deg(d.xmat[self._torso]))
        self._rec.scalar("metrics/height_m/pelvis", now_s, float(d.xpos[self._pelvis][2]))
        if self._valve_qpos is not None:
            self._rec.scalar("metrics/valve_deg/valve", now_s, math.degrees(d.qpos[self._valve_qpos]))


class SimSession:
    """One world on one simulated clock, with fall detection and (optionally) a recording."""

    def __init__(self, world: World, recording: Recording | None = None, contain_failures: bool = False):
        """`contain_failures`: a component that raises is taken off the schedule and its failure
        kept in `runner.failures` (see `LockstepRunner`), and `close` does the same with a part
        that fails to close; without it (tests of one part) exceptions propagate."""
        self.world = world
        self.scene = build_scene(world)
        self.runner = LockstepRunner(
            base_period_s=float(self.scene.model.opt.timestep), contain_failures=contain_failures
        )
        self.physics = Physics(self.scene)
        self.falls = FallDetector(self.physics)
        self.recording = recording
        self.runner.add(self.physics, self.physics.timestep_s, ORDER_PHYSICS)
        self.runner.add(self.falls, CONTROL_PERIOD_S, ORDER_OBSERVER)
        self._pose_logger: BodyPoseLogger | None = None
        if recording is not None:
            self._pose_logger = BodyPoseLogger(self.physics, recording.stream)
            self.runner.add(self._pose_logger, LOG_PERIOD_S, ORDER_OBSERVER)
            self.runner.add(MetricsLogger(self.physics, recording), LOG_PERIOD_S, ORDER_OBSERVER)

        self.low_level: SimulatedLowLevel | None = None
        self.supervisor = None
        self.camera = None
        self.skills = None

    def hold_home_posture(self) -> None:
        """Hold home by writing the actuators directly (physics tests that need no electronics)."""
        self.runner.add(PostureHold(self.physics, HOME_POSTURE), CONTROL_PERIOD_S, ORDER_ACTUATION)

    def attach_low_level(self, boards_ready: bool = True) -> SimulatedLowLevel:
        """The boards, buses and hubo-daemon; from then on the robot moves only through hubo-ref."""
        self.low_level = SimulatedLowLevel(self.world, self.physics, self.runner, boards_ready=boards_ready)
        return self.low_level

    def attach_supervisor(self, config=None):
        """The supervisor between skills and hubo-ref (the low level too, if not attached yet).

        Returns the Supervisor; clients join with `SupervisorClient.open(name, session.namespace)`.
        """
        from supervisor.loop import Supervisor, SupervisorChannels, SupervisorConfig
        from supervisor.requests import ANSWERS, REQUESTS, STATUS, create_channels
        from supervisor.robot_model import RobotModel
        from sim_worlds.scene import ROBOT_MJCF

        if self.low_level is None:
            self.attach_low_level()
        ns = self.low_level.namespace
        create_channels(ns)
        ll = self.low_level.open_channels()
        channels = SupervisorChannels(ll.ref, ll.state, ns.open(REQUESTS), ns.open(ANSWERS), ns.open(STATUS))
        self.supervisor = Supervisor(RobotModel(ROBOT_MJCF), channels, config or SupervisorConfig())
        self.runner.add(self.supervisor, CONTROL_PERIOD_S, ORDER_SUPERVISOR)
        return self.supervisor

    def attach_skills(self, target: ValveTarget | None = None, log=None) -> SkillContext:
        """Everything a skill needs (the supervisor too, if not attached yet), stepped on this runner.

        The head camera answers frame requests on its channels; perception asks for frames and
        tracks the valve in the odometry frame; the walker streams leg references at 200 Hz. The
        target (what to look for) is the world's valve colour and kind unless given: the mission's
        description of the task, never the valve's pose.
        """
        import numpy as np

        from sim_worlds.camera import CAMERA_FRAME_PERIOD_S, CameraComponent, HeadCamera, create_camera_channels
        from skills.context import build_context

        if self.supervisor is None:
            self.attach_supervisor()
        if target is None:
            target = valve_target(self.world)
        camera = HeadCamera(
            self.physics.model, self.physics.data, self.world.sensors, np.random.default_rng(self.world.seed + 1000)
        )
        frames, requests = create_camera_channels(self.namespace, camera.intrinsics)
        self.camera = CameraComponent(camera, frames, requests)
        self.runner.add(self.camera, CAMERA_FRAME_PERIOD_S, ORDER_OBSERVER)
        ctx = build_context(
            self.supervisor.robot,
            self.namespace,
            target,
            lambda: self.runner.now_s,
            log or (lambda level, message: None),
        )
        self.runner.add(ctx.perception, ctx.perception.period_s, ORDER_EXECUTIVE)
        self.runner.add(ctx.walker, CONTROL_PERIOD_S, ORDER_EXECUTIVE)
        self.runner.add(ctx.player, CONTROL_PERIOD_S, ORDER_EXECUTIVE)
        self.skills = ctx
        return ctx

    @property
    def namespace(self):
        """The in-process channels of this session (hubo-ref, hubo-state, the supervisor's ...)."""
        return self.low_level.namespace

    def command_home_posture(self) -> PostureReference:
        """Write the home posture to hubo-ref every cycle (the supervisor's place, until it exists)."""
        if self.low_level is None:
            self.attach_low_level()
        writer = PostureReference(self.low_level.channels.ref, HOME_POSTURE)
        self.runner.add(writer, CONTROL_PERIOD_S, ORDER_SUPERVISOR)
        return writer

    def valve_angle_deg(self) -> float | None:
        if not self.scene.has_valve:
            return None
        return math.degrees(float(self.physics.data.joint(VALVE_JOINT).qpos[0]))

    def run(self, duration_s: float, progress: Callable[[float], None] | None = None) -> float:
        """Run until `duration_s` or a fall; `progress(now)` is called about once per simulated second."""
        next_report = [1.0]

        def on_tick(now: float) -> None:
            if progress is not None and now >= next_report[0]:
                next_report[0] += 1.0
                progress(now)

        return self.runner.run(duration_s, should_stop=lambda: self.falls.fell, on_tick=on_tick)

    def close(self) -> None:
        """Close the buses, flush the poses and close the recording, each even if one before failed
        (the recording is always closed, so the file is complete); a failure is kept in
        `runner.failures` with `contain_failures`, else the first is raised after all are done."""
        parts = []
        if self.low_level is not None:
            parts.append(("low level", self.low_level.close))
        if self._pose_logger is not None:
            parts.append((self._pose_logger.name, self._pose_logger.flush))
        if self.recording is not None:
            parts.append(("recording", self.recording.close))
        first: Exception | None = None
        for name, close in parts:
            try:
                close()
            except Exception as err:
                if not self.runner.contain_failures:
                    first = first or err
                    continue
                self.runner.failures.append(ComponentFailure.of(name, self.runner.now_s, err))
        if first is not None:
            raise first


def terminal_progress(total_s: float, label: str) -> Callable[[float], None] | None:
    """A one-line progress display on a terminal; nothing when output is not a terminal (CI)."""
    if not sys.stderr.isatty():
        return None
    start = time.monotonic()

    def show(now: float) -> None:
        wall = time.monotonic() - start
        sys.stderr.write(f"\r{label}: {now:5.1f}/{total_s:.1f} s simulated, {now / max(wall, 1e-9):4.1f}x real time")
        sys.stderr.flush()
        if now >= total_s - 1e-9:
            sys.stderr.write("\n")

    return show
