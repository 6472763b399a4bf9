"""The walker: runs the walking pattern generator every 5 ms and streams its legs through the supervisor.

`Walker` owns one `WalkingController` per walk. `walk_to(stance)` (odometry frame) starts a walk
from where odometry says the robot stands, or retargets the walk under way; `stop()` finishes the
step under way and stands. Every cycle (`step`, at 200 Hz after the supervisor) it streams the 12
leg joints with the walk's plan (planned ZMP, planned support polygon, the pelvis tilt it means to
hold) as a STREAM request on the legs group, and moves odometry by the controller's dead reckoning.
A walk starts from the measured posture, which sits below the reference by the servos' sag; the
gap to the reference being sent (the supervisor's status says it) is faded out over the start hold, while the
controller fades its own sag correction in, so the legs' reference does not jump.
When the walk ends it releases the legs (CANCEL) so other skills may use them. If the supervisor
refuses the stream, the walk stops where it is and `error` says why.

It never writes hubo-ref and never reads the simulator: the supervisor decides whether each posture
is sent, and where the robot stands is the feet's dead reckoning.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pinocchio as pin

from motion.footsteps import SIDES, Stance, wrap_angle
from motion.leg_ik import FOOT_FRAMES
from lowlevel.joints import JOINT_SLOTS
from motion.odometry import Odometry
from motion.swing import min_jerk
from motion.walking import WalkingController
from motion.walking_types import WalkingConfig, WalkingOutput, WalkStatus
from supervisor.client import SupervisorClient
from supervisor.requests import StreamPlan, Verdict
from supervisor.robot_model import RobotModel

GROUP = "legs"


class Walker:
    """Walks the robot to stances in the odometry frame; `step(now)` every control cycle."""

    name = "walker"

    def __init__(
        self,
        robot: RobotModel,
        client: SupervisorClient,
        odometry: Odometry,
        state: Callable[[], np.ndarray | None],
        config: WalkingConfig = WalkingConfig(),
    ):
        self.robot, self.client, self.odometry, self._state = robot, client, odometry, state
        self.config = config
        self._controller: WalkingController | None = None
        self._now: float | None = None
        self._started_s = 0.0
        self._start_gap: dict[str, float] = {}  # reference sent minus the walk's first posture, faded out
        self.last: WalkingOutput | None = None
        self.error = ""
        self.shaped = 0  # SHAPED answers to the streams of the walk under way (joint limits clamped)
        self.walks = 0  # walks started

    # --- what skills see -----------------------------------------------------------------------------

    @property
    def status(self) -> WalkStatus:
        return WalkStatus.STOPPED if self._controller is None else self._controller.status

    @property
    def target(self) -> Stance | None:
        """The stance the walk under way goes to, None when stopped."""
        return None if self._controller is None else self._controller.target

    @property
    def step_index(self) -> int:
        """The step under way (0-based), -1 when none is."""
        return -1 if self.last is None or self._controller is None else self.last.step_index

    def walk_to(self, stance: Stance) -> None:
        """Walk to `stance` (odometry frame): start from standing, or re-plan the walk under way.

        ValueError (and nothing changes) for a target that is not a Stance or cannot be planned;
        RuntimeError before the first `step` (no measured state to start from).
        """
        if not isinstance(stance, Stance):
            raise ValueError(f"walker: walk_to needs a Stance (odometry frame), got {stance!r}")
        if self._controller is not None:
            self._controller.retarget(stance)
            return
        state = self._state()
        if self._now is None or state is None:
            raise RuntimeError("walker: walk_to before the first step (no hubo-state to start from)")
        controller = WalkingController(self.robot, self.config, initial_stance=self.odometry.stance)
        first = controller.step(self._now, state)  # reads the measured posture: the walk starts from it
        controller.start(stance)
        # The supervisor's own reference (before its ankle offsets, which it adds to the stream too).
        status = self.client.status()
        sent = state["joint"]["ref"] if status is None else status["reference"]
        self._start_gap = {j: float(sent[JOINT_SLOTS[j]]) - v for j, v in first.joints.items()}
        self._started_s = self._now
        self._controller, self.error, self.shaped = controller, "", 0
        self.walks += 1
        self.client.answers()  # answers to an earlier walk's requests are not this one's

    def stop(self) -> None:
        """Finish the step under way, close the feet and stand (then the legs are released)."""
        if self._controller is not None:
            self._controller.stop()

    # --- the cycle -----------------------------------------------------------------------------------

    def step(self, now_s: float) -> None:
        self._now = now_s
        controller = self._controller
        if controller is None:
            return
        answers = self.client.answers()
        self.shaped += sum(a.verdict is Verdict.SHAPED for a in answers)
        refusal = next((a for a in answers if a.verdict is Verdict.REFUSED), None)
        if refusal is not None:
            self._end(f"the supervisor refused the walk: {refusal}")
            return
        state = self._state()
        if state is None:
            return
        try:
            out = controller.step(now_s, state)
        except ValueError as err:
            self._end(f"walking failed: {err}")
            return
        self.last = out
        self.odometry.set_stance(controller.stance(), controller.planted_foot())
        if out.status is WalkStatus.STOPPED:
            self._end("")
            return
        roll, pitch, _ = pin.rpy.matrixToRpy(out.pelvis.rotation)
        plan = StreamPlan(
            out.planned_zmp,
            out.support_polygon,
            (float(roll), float(pitch)),
            tuple(FOOT_FRAMES[side] for side in SIDES if side in out.support),
        )
        fade = 1.0 - min_jerk((now_s - self._started_s) / max(self.config.start_hold_s, self.config.dt_s))
        joints = {j: v + fade * self._start_gap.get(j, 0.0) for j, v in out.joints.items()}
        self.client.stream(GROUP, joints, plan)

    def _end(self, error: str) -> None:
        """Release the legs: the supervisor holds them where they are."""
        self.error = error
        self._controller = None
        self.client.cancel(GROUP)


def stance_error(a: Stance, b: Stance) -> tuple[float, float]:
    """(distance m, |yaw difference| deg) between two stances."""
    return math.hypot(a.x - b.x, a.y - b.y), math.degrees(abs(wrap_angle(a.yaw - b.yaw)))
