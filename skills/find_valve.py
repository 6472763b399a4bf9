"""find_valve: look for the target valve with a head scan, turning the body in place when the scan comes up empty.

The head visits a boustrophedon grid of neck yaw (NKY) and pitch points, stopping at each long
enough for perception to fuse a few detections (stop-and-look: the camera pose at each frame is
then known best). Hubo2+'s neck pitches through NK1 and NK2 together (their diagonal axes sum to
pitch about y, the roll parts cancel). After a full scan without the valve, the body turns in
place by a step (through the walker) and the scan starts again, until the turn budget is spent.
It succeeds as soon as perception holds a confident estimate and hands it on as `valve`.

It moves the head only through the supervisor and the body only through the walker, and knows
where the valve is only from perception: it must not read the simulator.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from lowlevel.joint_limits import read_joint_limits
from lowlevel.joints import JOINT_SLOTS
from motion.footsteps import Stance
from motion.walking_types import WalkStatus
from perception.tracker import ValveEstimate
from skills.blackboard import BlackboardContract
from skills.params import param
from skills.phases import PhaseMachine
from skills.skill import Skill, SkillStatus
from supervisor.requests import Verdict

HEAD = "head"
HEAD_LEASE_S = 0.5
MOVE_TIMEOUT_S = 4.0  # the neck is fast (18 rad/s): a point not reached by then is blocked
_SQRT2 = math.sqrt(2.0)


def head_joints(yaw_rad: float, pitch_rad: float) -> dict[str, float]:
    """Neck joints that point the head camera at (yaw left-positive, pitch down-positive)."""
    return {"NKY": yaw_rad, "NK1": pitch_rad / _SQRT2, "NK2": pitch_rad / _SQRT2}


def scan_points(
    yaw_limit: float, yaw_step: float, pitch_min: float, pitch_max: float, pitch_step: float
) -> list[tuple[float, float]]:
    """(yaw, pitch) in deg, in visiting order: the row nearest level first, from straight ahead to the left,
    then the other rows back and forth, then the rest of the first row (no point visited twice)."""
    n_yaw = max(1, math.ceil(2.0 * yaw_limit / yaw_step)) + 1
    n_yaw += 1 - n_yaw % 2  # odd: straight ahead is one of them
    yaws = [float(y) for y in np.linspace(-yaw_limit, yaw_limit, n_yaw)] if yaw_limit > 0 else [0.0]
    n_pitch = max(0, math.ceil((pitch_max - pitch_min) / pitch_step)) + 1
    pitches = sorted({float(p) for p in np.linspace(pitch_min, pitch_max, n_pitch)}, key=abs)
    first = pitches[0]
    points = [(y, first) for y in yaws if y >= 0.0]
    leftward = False  # the next row runs right (from +limit down)
    for p in pitches[1:]:
        row = yaws if leftward else yaws[::-1]
        points += [(y, p) for y in row]
        leftward = not leftward
    rest = sorted((y for y in yaws if y < 0.0), key=lambda y: abs(y - points[-1][0]))
    return points + [(y, first) for y in rest]


@dataclass(frozen=True)
class FindValveParams:
    budget: float = param(60.0, "give up after this long", unit="s", min=1.0, max=600.0)
    yaw_limit: float = param(70.0, "head scan's neck yaw either side of straight ahead", unit="deg", min=0.0, max=100.0)
    yaw_step: float = param(
        35.0, "neck yaw between scan points (the camera sees 73 deg across)", unit="deg", min=5.0, max=70.0
    )
    pitch_min: float = param(
        0.0, "highest scan row (pitch down-positive; negative looks up)", unit="deg", min=-40.0, max=40.0
    )
    pitch_max: float = param(25.0, "lowest scan row (pitch down-positive)", unit="deg", min=-40.0, max=40.0)
    pitch_step: float = param(
        25.0, "pitch between scan rows (the camera sees 58 deg high)", unit="deg", min=5.0, max=60.0
    )
    dwell: float = param(
        1.0, "look this long at each scan point (3 detections at 5 Hz need 0.6 s)", unit="s", min=0.4, max=10.0
    )
    speed_scale: float = param(0.5, "neck speed, fraction of the joint limits", min=0.05, max=1.0)
    settle_tolerance: float = param(
        2.0, "the head has reached a scan point when every neck joint is this close", unit="deg", min=0.2, max=10.0
    )
    turn_step: float = param(
        120.0, "body turn in place after an empty head scan (positive: left)", unit="deg", min=-180.0, max=180.0
    )
    max_turn: float = param(
        240.0, "most the body may turn in all; 0 scans with the head only", unit="deg", min=0.0, max=720.0
    )


class Phase(enum.StrEnum):
    """The scan's phases: the head to a scan point, a look there, and after an empty scan a body turn."""

    MOVE = "move"  # the head on its way to the next scan point
    DWELL = "dwell"  # the head still: perception looks
    TURN = "turn"  # the body turns in place, then the scan begins again


TRANSITIONS: dict[Phase, tuple[Phase, ...]] = {
    Phase.MOVE: (Phase.DWELL,),
    Phase.DWELL: (Phase.MOVE, Phase.TURN),
    Phase.TURN: (Phase.MOVE,),
}


class FindValve(Skill):
    name = "find_valve"
    doc = (
        "Scan with the head (neck yaw/pitch grid, stop-and-look), turning the body in place after an empty "
        "scan, until perception holds a confident valve estimate."
    )
    Params = FindValveParams
    blackboard = BlackboardContract(writes=("valve",))

    def __init__(self, ctx, params: Any = None):
        super().__init__(ctx, params)
        self._client = None
        self._owns_head = False
        self._turn_goal: Stance | None = None
        self.phases = PhaseMachine(TRANSITIONS, Phase.MOVE)
        self._handlers = {Phase.MOVE: self._tick_move, Phase.DWELL: self._tick_dwell, Phase.TURN: self._tick_turn}
        self._index = -1  # the scan point the head is at or on its way to
        self._target: dict[str, float] = {}  # the head's joints sent
        self._turned_deg = 0.0
        self._visited = 0
        p = self.params
        if p.pitch_min > p.pitch_max:
            raise ValueError(
                f"{self.name}: pitch_min {p.pitch_min:g} is greater than "
                f"pitch_max {p.pitch_max:g} (pitch is down-positive: min is the highest row)"
            )
        if p.max_turn > 0.0 and p.turn_step == 0.0:
            raise ValueError(f"{self.name}: turn_step must not be 0 when max_turn is {p.max_turn:g}")
        self._points = scan_points(p.yaw_limit, p.yaw_step, p.pitch_min, p.pitch_max, p.pitch_step)
        limits = read_joint_limits(ctx.robot.mjcf_path)
        for yaw, pitch in self._points:
            for joint, value in head_joints(math.radians(yaw), math.radians(pitch)).items():
                lim = limits[joint]
                if not lim.lower <= value <= lim.upper:
                    raise ValueError(
                        f"{self.name}: scan point yaw {yaw:g} deg, pitch {pitch:g} deg needs {joint} = "
                        f"{math.degrees(value):.1f} deg, outside its range "
                        f"{math.degrees(lim.lower):.0f}..{math.degrees(lim.upper):.0f} deg"
                    )

    # ------------------------------------------------------------------ life cycle

    def on_start(self, goal: dict[str, Any]) -> None:
        if goal:
            raise ValueError(f"{self.name}: takes no goal, got {sorted(goal)}")
        self._client = self.ctx.client(self.name)
        self._client.answers()  # answers to an earlier run's requests are not this run's
        self.ctx.perception.enabled = True
        self._index = -1
        self.phases.restart(Phase.MOVE, self.started_s)
        self._target = {}
        self._owns_head = False
        self._turned_deg = 0.0
        self._turn_goal = None
        self._visited = 0
        self._next_point(self.started_s)

    def on_tick(self, now_s: float) -> SkillStatus:
        estimate = self.ctx.perception.estimate(now_s)
        if estimate is not None and self.phases.phase is not Phase.TURN:
            return self._found(now_s, estimate)
        refused = self._refusal()
        if refused:
            self._release_head()
            return self.fail(f"supervisor refused the head scan: {refused}")
        if self.elapsed(now_s) > self.params.budget:
            self._stop_motion()
            return self.fail(self._not_found_reason(now_s))
        if self._owns_head:
            self._client.keepalive(HEAD, HEAD_LEASE_S)
        return self._handlers[self.phases.phase](now_s)

    def on_halt(self) -> None:
        self._stop_motion()

    # ------------------------------------------------------------------ phases

    def _tick_move(self, now_s: float) -> SkillStatus:
        error = self._head_error_deg()
        if error is not None and error <= self.params.settle_tolerance:
            self.phases.advance(Phase.DWELL, now_s, "the head at the scan point")
        elif self.phases.elapsed(now_s) > MOVE_TIMEOUT_S:
            self._release_head()
            yaw, pitch = self._points[self._index]
            return self.fail(
                f"head did not reach scan point yaw {yaw:g} deg, pitch {pitch:g} deg in "
                f"{MOVE_TIMEOUT_S:g} s (off by {error if error is not None else math.nan:.1f} deg)"
            )
        return SkillStatus.RUNNING

    def _tick_dwell(self, now_s: float) -> SkillStatus:
        looked = self.phases.elapsed(now_s)
        # A detection here but no confident estimate yet: the valve is in view, so keep looking
        # (up to twice the dwell) rather than move it out of view.
        seeing = self.ctx.perception.last_update_s >= self.phases.since_s
        if looked < self.params.dwell or (seeing and looked < 2.0 * self.params.dwell):
            return SkillStatus.RUNNING
        self._visited += 1
        if self._index + 1 < len(self._points):
            self._next_point(now_s)
            return SkillStatus.RUNNING
        return self._start_turn(now_s)

    def _start_turn(self, now_s: float) -> SkillStatus:
        step = self.params.turn_step
        if self.params.max_turn <= 0.0 or abs(self._turned_deg + step) > self.params.max_turn + 1e-9:
            self._stop_motion()
            return self.fail(self._not_found_reason(now_s))
        self._point_head(0.0, self._points[0][1])  # face forward for the turn
        here = self.ctx.odometry.stance
        goal = Stance(here.x, here.y, here.yaw + math.radians(step))
        try:
            self.ctx.walker.walk_to(goal)
        except (ValueError, RuntimeError) as err:
            self._stop_motion()
            return self.fail(f"body turn of {step:g} deg could not start: {err}")
        self._turn_goal = goal
        self._turned_deg += step
        self.phases.advance(Phase.TURN, now_s, f"an empty scan: the body turns {step:g} deg")
        return SkillStatus.RUNNING

    def _tick_turn(self, now_s: float) -> SkillStatus:
        walker = self.ctx.walker
        if walker.status is not WalkStatus.STOPPED:
            return SkillStatus.RUNNING
        if walker.error:
            self._stop_motion()
            return self.fail(f"body turn of {self.params.turn_step:g} deg failed: {walker.error}")
        self._turn_goal = None
        estimate = self.ctx.perception.estimate(now_s)
        if estimate is not None:
            return self._found(now_s, estimate)
        self._index = -1
        self._next_point(now_s)
        return SkillStatus.RUNNING

    # ------------------------------------------------------------------ helpers

    def _found(self, now_s: float, estimate: ValveEstimate) -> SkillStatus:
        self.outputs["valve"] = estimate
        self._release_head()  # held where it looks, free for the next skill to take
        head = self._measured_head()
        self.figures.update(
            {
                "found_after_s": round(self.elapsed(now_s), 3),
                "scan_points_visited": self._visited,
                "body_turn_deg": self._turned_deg,
                "centre_sigma_mm": round(estimate.centre_sigma_m * 1e3, 1),
                "detections": estimate.detections,
            }
        )
        if head is not None:
            self.figures["head_yaw_deg"] = round(math.degrees(head["NKY"]), 1)
            self.figures["head_pitch_deg"] = round(math.degrees((head["NK1"] + head["NK2"]) / _SQRT2), 1)
        x, y, z = (float(v) for v in estimate.centre)
        return self.succeed(
            f"{estimate.kind} at ({x:.2f}, {y:.2f}, {z:.2f}) m odometry frame after "
            f"{self.elapsed(now_s):.1f} s ({estimate.detections} detections, "
            f"sigma {estimate.centre_sigma_m * 1e3:.0f} mm)"
            + (f", the body turned {self._turned_deg:g} deg" if self._turned_deg else "")
        )

    def _not_found_reason(self, now_s: float) -> str:
        p = self.params
        return (
            f"valve not found after {self.elapsed(now_s):.1f} s: "
            f"scanned yaw {-p.yaw_limit:g}..{p.yaw_limit:g} deg, "
            f"pitch {p.pitch_min:g}..{p.pitch_max:g} deg ({self._visited} scan points), "
            f"turned {self._turned_deg:g} deg; last look: {self._last_look()}"
        )

    def _last_look(self) -> str:
        det = self.ctx.perception.last_detection
        return "no frame processed" if det is None else getattr(det, "reason", f"{det.kind} not confirmed")

    def _next_point(self, now_s: float) -> None:
        self._index += 1
        yaw, pitch = self._points[self._index]
        self._point_head(yaw, pitch)
        self.phases.advance(Phase.MOVE, now_s, f"scan point {self._index}")

    def _point_head(self, yaw_deg: float, pitch_deg: float) -> None:
        self._target = head_joints(math.radians(yaw_deg), math.radians(pitch_deg))
        self._client.target(HEAD, self._target, self.params.speed_scale, HEAD_LEASE_S)
        self._owns_head = True

    def _refusal(self) -> str:
        for answer in self._client.answers():
            if answer.verdict is Verdict.REFUSED:
                return str(answer)
        return ""

    def _measured_head(self) -> dict[str, float] | None:
        state = self.ctx.state()
        if state is None:
            return None
        return {j: float(state["joint"]["pos"][JOINT_SLOTS[j]]) for j in ("NKY", "NK1", "NK2")}

    def _head_error_deg(self) -> float | None:
        head = self._measured_head()
        if head is None:
            return None
        return max(abs(math.degrees(head[j] - v)) for j, v in self._target.items())

    def _release_head(self) -> None:
        if self._owns_head:
            self._client.cancel(HEAD)
            self._owns_head = False

    def _stop_motion(self) -> None:
        """Halt or give up: the head stops where it is, a body turn in progress is stopped."""
        self._release_head()
        if self._turn_goal is not None:
            self.ctx.walker.stop()
            self._turn_goal = None
