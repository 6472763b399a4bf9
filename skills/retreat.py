"""`retreat`: step back from where the robot stands and stand still (after the valve is turned).

It asks the walker for a stance `distance` behind the present one (odometry frame, same heading)
and succeeds when the walk has stopped there; a refused or failed walk fails it with the reason.
It moves only through the walker and reads nothing of the simulator.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from motion.footsteps import Stance
from motion.walking_types import WalkStatus
from skills.params import param
from skills.skill import Skill, SkillStatus


@dataclass(frozen=True)
class RetreatParams:
    distance: float = param(0.3, "how far to step back", unit="m", min=0.05, max=1.0)
    budget: float = param(30.0, "fail when not stopped within this time", unit="s", min=1.0, max=300.0)


class Retreat(Skill):
    name = "retreat"
    doc = "Step straight back a distance and stand."
    Params = RetreatParams

    def __init__(self, ctx, params: Any = None):
        super().__init__(ctx, params)
        self._from = Stance(0.0, 0.0, 0.0)  # where the step back began
        self._target = Stance(0.0, 0.0, 0.0)

    def stands_first(self) -> bool:
        return False  # it moves the robot by walking, which the supervisor judges by the walk's own plan

    def on_start(self, goal: dict[str, Any]) -> None:
        if goal:
            raise ValueError(f"retreat takes no goal keys, got {sorted(goal)}")
        walker = self.ctx.walker
        if walker.status is not WalkStatus.STOPPED:
            raise RuntimeError("retreat: the walker is still walking; stop it first")
        self._from = self.ctx.odometry.stance
        self._target = self._from.compose(-self.params.distance, 0.0)
        walker.walk_to(self._target)

    def on_tick(self, now_s: float) -> SkillStatus:
        walker = self.ctx.walker
        if walker.error:
            return self.fail(f"walk failed: {walker.error}")
        if now_s - self.started_s > self.params.budget:
            walker.stop()
            return self.fail(f"still walking after the {self.params.budget:g} s budget")
        if walker.status is not WalkStatus.STOPPED:
            return SkillStatus.RUNNING
        here = self.ctx.odometry.stance
        back = self._from.relative(here)[0]
        self.figures["stepped_back_m"] = round(-back, 3)
        return self.succeed(f"stepped back {-back:.2f} m and standing")

    def on_halt(self) -> None:
        if self.ctx.walker.status is not WalkStatus.STOPPED:
            self.ctx.walker.stop()
