"""pytest plugin: `skill_sim`, a lock-step robot in a world, to test one skill at a time in seconds.

`skill_sim(world=PATH | seed=N | text=YAML)` builds the world, the whole stack (physics, boards,
CAN buses, hubo-daemon, supervisor, head camera, perception, walker) on one simulated clock, lets
it settle, and returns a `SkillSim`; `SkillSim.run(skill, goal)` ticks the skill at the executive's
rate until it ends, the robot falls or the timeout passes (then the skill is halted). `truth` is
the referee's view of the simulator (valve angle, where the robot really stands): for assertions
only, never for a skill. Installed as a pytest11 entry point, so a user's own repository gets the
fixture by installing hubo-drc. It runs skills; it judges nothing itself.
"""

from __future__ import annotations

import os

# Before anything imports mujoco (plugins load before conftest files): render headless on the CPU.
os.environ.setdefault("MUJOCO_GL", "egl")

import math  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from executive.sim_session import SimSession
from sim_worlds.lockstep import ORDER_EXECUTIVE
from sim_worlds.random_world import random_world
from sim_worlds.scene import VALVE_JOINT
from sim_worlds.world_file import World, load_world, world_from_text
from motion.footsteps import Footstep, FootstepLimits, Stance, stance_of
from skills.skill import Skill, SkillStatus
from supervisor.answer_log import AnswerLog
from supervisor.requests import Verdict

DEFAULT_TICK_HZ = 20.0
SETTLE_S = 1.0  # the daemon holds the measured posture for its first 0.8 s; the supervisor takes over after
_FEET = {"right": "rightFoot", "left": "leftFoot"}


def true_stance(data, limits: FootstepLimits = FootstepLimits()) -> Stance:
    """Where the robot really stands (world frame): the stance between its feet in MuJoCo's `data`."""
    feet = {}
    for side, body in _FEET.items():
        b = data.body(body)
        feet[side] = Footstep(side, float(b.xpos[0]), float(b.xpos[1]), math.atan2(b.xmat[3], b.xmat[0]))
    return stance_of(feet["right"], feet["left"], limits)


@dataclass
class SkillRun:
    """How one skill run ended, and what happened on the way."""

    skill: str
    status: SkillStatus
    reason: str
    sim_time_s: float
    wall_time_s: float
    fell: bool
    fall_reason: str = ""
    outputs: dict[str, Any] = field(default_factory=dict)
    figures: dict[str, Any] = field(default_factory=dict)
    refusals: list[str] = field(default_factory=list)  # the supervisor's refusals and vetoes meanwhile
    max_torque_ratio: float = 0.0

    @property
    def succeeded(self) -> bool:
        return self.status is SkillStatus.SUCCESS and not self.fell


class Truth:
    """The simulator's ground truth, for tests and result files; skills never see it."""

    def __init__(self, session: SimSession):
        self._s = session
        self._start = self.stance()

    def stance(self) -> Stance:
        """Where the robot really stands (world frame)."""
        return true_stance(self._s.physics.data)

    def odom_to_world(self, stance: Stance) -> Stance:
        """A stance in the robot's odometry frame (its start stance is the origin) in the world."""
        return self._start.compose(stance.x, stance.y, stance.yaw)

    def valve_angle_deg(self) -> float | None:
        return self._s.valve_angle_deg()

    def valve_position(self) -> np.ndarray | None:
        if not self._s.scene.has_valve:
            return None
        return self._s.physics.data.body(int(self._s.physics.model.joint(VALVE_JOINT).bodyid[0])).xpos.copy()


class _Ticker:
    name = "skill"

    def __init__(self, skill: Skill):
        self.skill = skill

    def step(self, now_s: float) -> None:
        self.skill.tick(now_s)


class SkillSim:
    """One world and the whole lock-step stack, ready for skills."""

    def __init__(self, world: World, settle_s: float = SETTLE_S):
        self.world = world
        self.session = SimSession(world)
        self.ctx = self.session.attach_skills()
        self.supervisor = self.session.supervisor
        self.session.run(settle_s)
        self.truth = Truth(self.session)

    @property
    def now_s(self) -> float:
        return self.session.runner.now_s

    def advance(self, duration_s: float) -> None:
        """Let the robot be (held by the supervisor) for a while."""
        self.session.run(duration_s)

    def run(
        self,
        skill: Skill,
        goal: Mapping[str, Any] | None = None,
        timeout_s: float = 60.0,
        tick_hz: float = DEFAULT_TICK_HZ,
    ) -> SkillRun:
        """Start `skill` with `goal` and tick it until it ends, the robot falls or `timeout_s` passes."""
        sup = self.supervisor
        answers = AnswerLog(self.session.namespace)
        refusals: list[str] = []
        vetoes0, last_veto0 = sup.stats.vetoed_references, sup.stats.last_veto
        t0, wall0 = self.now_s, time.monotonic()
        max_torque = 0.0
        skill.start(goal)
        ticker = _Ticker(skill)
        self.session.runner.add(ticker, 1.0 / tick_hz, ORDER_EXECUTIVE + 1)
        runner, falls = self.session.runner, self.session.falls
        try:
            while skill.status is SkillStatus.RUNNING and not falls.fell and runner.now_s - t0 < timeout_s:
                runner.step_once()
                refusals += [str(a) for a in answers.new() if a.verdict is Verdict.REFUSED]
                max_torque = max(max_torque, float(sup.status["max_torque_ratio"]))
        finally:
            self.session.runner.remove(ticker)
        status, reason = skill.status, skill.reason
        if status is SkillStatus.RUNNING:
            skill.halt()
            status, reason = SkillStatus.FAILURE, f"still running after {timeout_s:g} s (halted)"
        fall = falls.fall
        if sup.stats.vetoed_references > vetoes0:
            refusals.append(
                f"{sup.stats.vetoed_references - vetoes0} vetoed references, last: {sup.stats.last_veto or last_veto0}"
            )
        return SkillRun(
            skill.name,
            status,
            reason,
            self.now_s - t0,
            time.monotonic() - wall0,
            fall is not None,
            fall.reason if fall else "",
            dict(skill.outputs),
            dict(skill.figures),
            refusals,
            max_torque,
        )

    def close(self) -> None:
        self.session.close()


def _world(world: str | Path | World | None, seed: int | None, text: str | None) -> World:
    if isinstance(world, World):
        return world
    if text is not None:
        return world_from_text(text)
    if world is not None:
        w = load_world(world)
        return w if seed is None else w.model_copy(update={"seed": seed})
    if seed is not None:
        return random_world(seed)
    raise ValueError("skill_sim needs world=, seed= or text=")


@pytest.fixture
def skill_sim() -> Iterator[Callable[..., SkillSim]]:
    """A factory: `skill_sim(world=PATH | seed=N | text=YAML, settle_s=1.0)` -> SkillSim (closed after the test)."""
    made: list[SkillSim] = []

    def make(
        world: str | Path | World | None = None,
        *,
        seed: int | None = None,
        text: str | None = None,
        settle_s: float = SETTLE_S,
    ) -> SkillSim:
        sim = SkillSim(_world(world, seed, text), settle_s)
        made.append(sim)
        return sim

    yield make
    for sim in made:
        sim.close()
