"""Skills and perception conditions as registry leaves: the bridge from py_trees to the skill contract.

`SkillBehaviour` runs one `skills.skill.Skill` as a py_trees behaviour: `initialise` starts it with
the blackboard keys it reads as its goal, `update` ticks it on the run's clock, a SUCCESS copies its
outputs to the blackboard keys it writes, and `terminate(INVALID)` (a parent preempting it, a
timeout, a safe stop) halts it, which leaves the robot safe. `register` adds every skill of
`skills/` and the conditions to a registry, described from the shipped skill catalogue: a skill's
module (and Pinocchio, OpenCV with it) is imported only when a tree uses it. It adapts; the
skills decide.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import py_trees
from py_trees.common import Access, Status

from executive.registry import LeafSpec, Registry
from executive.skill_catalogue import CATALOGUE_PATH, REGENERATE, SkillDescription, describe_class, load_catalogue

if TYPE_CHECKING:
    from skills.skill import Skill

#: Blackboard keys the skills hand on, with their declared types (see mission.BLACKBOARD_TYPES).
KEY_TYPES = {"valve": "valve_estimate", "stance": "stance", "grasp": "grasp"}


@dataclass(frozen=True)
class SkillEntry:
    """Where a skill lives and how it uses the blackboard."""

    name: str
    cls: str  # module:Class
    reads: tuple[str, ...] = ()  # keys that must be written before it runs (its goal)
    optional_reads: tuple[str, ...] = ()  # keys passed in its goal when something wrote them
    writes: tuple[str, ...] = ()


SKILLS: tuple[SkillEntry, ...] = (
    SkillEntry("find_valve", "skills.find_valve:FindValve", writes=("valve",)),
    SkillEntry("approach", "skills.approach:Approach", reads=("valve",), writes=("stance",)),
    SkillEntry("grasp", "skills.grasp:Grasp", reads=("valve",), writes=("grasp",)),
    SkillEntry("turn_valve", "skills.turn_valve:TurnValve", reads=("valve",), optional_reads=("grasp",)),
    SkillEntry("push_lever", "skills.turn_lever:PushLever", reads=("valve",)),
    SkillEntry("release", "skills.release:Release", optional_reads=("grasp",)),
    SkillEntry("retreat", "skills.retreat:Retreat"),
    SkillEntry("home", "skills.home:Home"),
    SkillEntry("throw", "skills.throw:Throw"),
    SkillEntry("play_mocap", "skills.play_mocap:PlayMocap"),
)


def skill_class(entry: SkillEntry) -> type[Skill]:
    module, name = entry.cls.split(":")
    return getattr(importlib.import_module(module), name)


class SkillBehaviour(py_trees.behaviour.Behaviour):
    """One skill in the tree; its feedback message is the skill's reason."""

    def __init__(self, name: str, skill: Skill, entry: SkillEntry, clock: Callable[[], float]):
        super().__init__(name)
        self.skill, self.entry, self._clock = skill, entry, clock
        self.leaf_type = entry.name
        self.bb = self.attach_blackboard_client(name=name)
        for key in (*entry.reads, *entry.optional_reads):
            self.bb.register_key(key, access=Access.READ)
        for key in entry.writes:
            self.bb.register_key(key, access=Access.WRITE)

    def initialise(self) -> None:
        goal = {key: self.bb.get(key) for key in (*self.entry.reads, *self.entry.optional_reads) if self.bb.exists(key)}
        self.skill.start(goal)

    def update(self) -> Status:
        # A SkillStatus has py_trees' status names (skills.skill), so the two map by name.
        status = Status[self.skill.tick(self._clock()).name]
        self.feedback_message = self.skill.reason
        if status is Status.SUCCESS:
            for key in self.entry.writes:
                if key in self.skill.outputs:
                    self.bb.set(key, self.skill.outputs[key])
        return status

    def terminate(self, new_status: Status) -> None:
        if new_status is Status.INVALID:
            self.skill.halt()


class ValveKnown(py_trees.behaviour.Behaviour):
    """Condition: perception holds a confident, fresh valve estimate."""

    def __init__(self, name: str, perception, clock: Callable[[], float]):
        super().__init__(name)
        self._perception, self._clock = perception, clock

    def update(self) -> Status:
        known = self._perception.estimate(self._clock()) is not None
        self.feedback_message = "valve in view" if known else "no fresh valve estimate"
        return Status.SUCCESS if known else Status.FAILURE


def _skill_factory(entry: SkillEntry, described: SkillDescription):
    def make(name: str, params: dict, ctx) -> SkillBehaviour:
        cls = skill_class(entry)
        if describe_class(entry.name, cls) != described:
            raise RuntimeError(
                f"{CATALOGUE_PATH} does not describe skill {entry.name} as {entry.cls} is now: run `{REGENERATE}`"
            )
        return SkillBehaviour(name, cls(ctx.services["skills"], params), entry, ctx.clock)

    return make


def _typed(keys: tuple[str, ...]) -> tuple[tuple[str, str], ...]:
    return tuple((k, KEY_TYPES[k]) for k in keys)


def register(registry: Registry) -> None:
    catalogue = load_catalogue()
    for entry in SKILLS:
        described = catalogue.get(entry.name)
        if described is None:
            raise RuntimeError(f"{CATALOGUE_PATH} has no skill {entry.name}: run `{REGENERATE}`")
        registry.register(
            LeafSpec(
                entry.name,
                "skill",
                described.doc,
                _skill_factory(entry, described),
                params=described.params,
                reads=_typed(entry.reads),
                writes=_typed(entry.writes),
            )
        )
    registry.register(
        LeafSpec(
            "valve_known",
            "condition",
            "True while perception holds a confident, fresh valve estimate.",
            lambda name, p, ctx: ValveKnown(name, ctx.services["skills"].perception, ctx.clock),
        )
    )
