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

from skills.blackboard import BlackboardContract
from skills.context import SkillContext
from skills.params import Param, make_params, params_of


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

    @classmethod
    def parameters(cls) -> tuple[Param, ...]:
        return params_of(cls.Params)

    # --- the life cycle the executive and the tests drive -----------------------------------------

    def start(self, goal: Mapping[str, Any] | None = None) -> None:
        self.status, self.reason = SkillStatus.RUNNING, ""
        self.outputs, self.figures = {}, {}
        self.started_s = self.ctx.clock()
        self.on_start(dict(goal or {}))

    def tick(self, now_s: float) -> SkillStatus:
        if self.status is SkillStatus.RUNNING:
            self.status = self.on_tick(now_s)
            if self.status is not SkillStatus.RUNNING:
                self.ctx.log(
                    "INFO" if self.status is SkillStatus.SUCCESS else "WARN",
                    f"{self.name}: {self.status.value}: {self.reason}",
                )
        return self.status

    def halt(self) -> None:
        """Stop now and leave the robot safe; safe to call in any state, more than once."""
        was_running = self.status is SkillStatus.RUNNING
        self.on_halt()
        if was_running:
            self.status = SkillStatus.INVALID
            self.reason = self.reason or "halted"

    # --- for subclasses -----------------------------------------------------------------------------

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
