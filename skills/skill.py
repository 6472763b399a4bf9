"""The skill contract: `start(goal)`, `tick(now) -> RUNNING | SUCCESS | FAILURE` (never blocking), `halt()`.

A skill is one closed loop of the valve task (find the valve, approach it, grasp, turn, ...). It is
built with a `SkillContext` (what it may read and whom it may ask to move) and its typed parameters
(a frozen dataclass of `skills.params.param` fields). It reads hubo-state and perception, and moves
the robot only by motion requests to the supervisor. `halt()` must leave the robot safe: motion
stopped, groups released, nothing left half-commanded. A finished skill says why (`reason`) and
what it measured (`figures`); what it hands to the next skill goes in `outputs` (the executive
copies the keys its `blackboard` contract writes to the blackboard, and passes the keys it reads as
its goal). This module holds the contract only: no skill lives here.
"""

from __future__ import annotations

import enum
from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import Any, ClassVar

from lowlevel.messages import FT_LEFT_FOOT, FT_RIGHT_FOOT
from motion.walking_types import WalkStatus
from skills.blackboard import BlackboardContract
from skills.context import SkillContext
from skills.params import Param, make_params, params_of
from supervisor.balance import BalanceConfig

#: How long a skill waits, before it starts, for the robot to stand. A skill that moves the legs
#: waits for a walk under way to stand: a skill halted mid-walk (a selector's higher-priority child
#: succeeding) stops its walk at the end of the step under way, and until the feet are closed the
#: walker owns the legs; it fails if the walk has not stood by then. Every other skill that moves
#: the robot waits, as long at most, for both feet to carry it: the supervisor judges a motion on
#: the feet in contact, and from one foot (a walk given up mid-step, the robot rocking onto the
#: foot just put down) it refuses even a head scan; past the wait it starts anyway and the
#: supervisor's verdict stands.
WALK_STOP_WAIT_S = 5.0
#: A foot carries the robot from this normal force on its FT sensor (the supervisor's own
#: threshold); the robot stands once both have carried it for STAND_SETTLE_S without a break: a
#: robot tipping onto a foot put down rocks back off it within about half a second.
FOOT_CONTACT_N = BalanceConfig().contact_force_n
STAND_SETTLE_S = 1.0


class SkillStatus(enum.Enum):
    """A tick's outcome; the names are py_trees' so the executive maps them one to one."""

    INVALID = "invalid"  # not started, or halted
    RUNNING = "running"
    SUCCESS = "success"
    FAILURE = "failure"


class Skill(ABC):
    """Base class: subclasses set `name`, `Params`, `doc`, `blackboard` and implement `on_start`,
    `on_tick`, `on_halt`; every attribute a run uses exists from `__init__`, so `halt` may run in any
    state."""

    name: ClassVar[str]
    doc: ClassVar[str] = ""
    Params: ClassVar[type]
    blackboard: ClassVar[BlackboardContract] = BlackboardContract()

    def __init__(self, ctx: SkillContext, params: Any = None):
        self.ctx = ctx
        if params is None or isinstance(params, Mapping):
            params = make_params(self.Params, dict(params or {}))
        self.params = params
        self.status = SkillStatus.INVALID
        self.reason = ""
        self.outputs: dict[str, Any] = {}
        self.figures: dict[str, float | int | str] = {}
        self.started_s = 0.0
        self._waiting_goal: dict[str, Any] | None = None  # a start put off until the robot stands
        self._both_feet_since: float | None = None  # since when both feet have carried the robot

    @classmethod
    def parameters(cls) -> tuple[Param, ...]:
        return params_of(cls.Params)

    # --- the life cycle the executive and the tests drive -----------------------------------------

    def start(self, goal: Mapping[str, Any] | None = None) -> None:
        """Start; one that moves the robot starts once it stands (WALK_STOP_WAIT_S)."""
        self.status, self.reason = SkillStatus.RUNNING, ""
        self.outputs, self.figures = {}, {}
        self.started_s = self.ctx.clock()
        self._waiting_goal = None
        self._both_feet_since = None
        if self.moves_legs() and self._walking():
            self._waiting_goal = dict(goal or {})
            self.ctx.log("INFO", f"{self.name}: waits for the walk under way to stand before moving the legs")
            return
        if self.stands_first() and not self._standing(self.started_s):
            self._waiting_goal = dict(goal or {})
            self.ctx.log("INFO", f"{self.name}: waits for both feet to carry the robot before moving it")
            return
        self.on_start(dict(goal or {}))

    def tick(self, now_s: float) -> SkillStatus:
        if self.status is SkillStatus.RUNNING:
            self.status = self.on_tick(now_s) if self._waiting_goal is None else self._start_once_standing(now_s)
            if self.status is not SkillStatus.RUNNING:
                self.ctx.log(
                    "INFO" if self.status is SkillStatus.SUCCESS else "WARN",
                    f"{self.name}: {self.status.value}: {self.reason}",
                )
        return self.status

    def halt(self) -> None:
        """Stop now and leave the robot safe; safe to call in any state, more than once."""
        was_running = self.status is SkillStatus.RUNNING
        self._waiting_goal = None
        self.on_halt()
        if was_running:
            self.status = SkillStatus.INVALID
            self.reason = self.reason or "halted"

    def _walking(self) -> bool:
        walker = getattr(self.ctx, "walker", None)
        return walker is not None and walker.status is not WalkStatus.STOPPED

    def _standing(self, now_s: float) -> bool:
        """Whether the robot stands by hubo-state: both feet have carried it since STAND_SETTLE_S
        ago, or it stood at the first look (a robot at rest; not known is taken as standing)."""
        state = self.ctx.state()
        if state is None:
            return True
        fz = state["ft"]["fz"]
        if min(float(fz[FT_RIGHT_FOOT]), float(fz[FT_LEFT_FOOT])) < FOOT_CONTACT_N:
            self._both_feet_since = None
            return False
        if self._both_feet_since is None:
            self._both_feet_since = now_s
            return now_s == self.started_s  # carried by both at the start: at rest
        return now_s - self._both_feet_since >= STAND_SETTLE_S

    def _start_once_standing(self, now_s: float) -> SkillStatus:
        waited = now_s - self.started_s
        if self.moves_legs() and self._walking():
            if waited > WALK_STOP_WAIT_S:
                return self.fail(
                    f"the walk under way did not stand within {WALK_STOP_WAIT_S:g} s; the legs were not free"
                )
            return SkillStatus.RUNNING
        if self.stands_first() and not self._standing(now_s) and waited <= WALK_STOP_WAIT_S:
            return SkillStatus.RUNNING
        goal, self._waiting_goal = self._waiting_goal or {}, None
        self.figures["waited_to_stand_s"] = round(now_s - self.started_s, 3)
        self.started_s = now_s  # the skill's own time (its budget, its timeouts) starts here
        self.on_start(goal)
        return SkillStatus.RUNNING

    # --- for subclasses -----------------------------------------------------------------------------

    def moves_legs(self) -> bool:
        """Whether the skill asks the supervisor for the legs itself (not through the walker)."""
        return False

    def stands_first(self) -> bool:
        """Whether the skill's motions are judged by the supervisor on the feet the robot stands
        on, so that it starts once both carry it: every skill that moves the robot other than by
        walking (a walking skill says no)."""
        return True

    def succeed(self, reason: str) -> SkillStatus:
        self.reason = reason
        return SkillStatus.SUCCESS

    def fail(self, reason: str) -> SkillStatus:
        self.reason = reason
        return SkillStatus.FAILURE

    def elapsed(self, now_s: float) -> float:
        return now_s - self.started_s

    @abstractmethod
    def on_start(self, goal: dict[str, Any]) -> None: ...

    @abstractmethod
    def on_tick(self, now_s: float) -> SkillStatus: ...

    @abstractmethod
    def on_halt(self) -> None: ...
