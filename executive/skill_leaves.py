"""Skills and perception conditions as registry leaves: the bridge from py_trees to the skill contract.

`SkillBehaviour` runs one `skills.skill.Skill` as a py_trees behaviour: `initialise` starts it with
the blackboard keys its contract (`Skill.blackboard`) reads as its goal, `update` ticks it on the
run's clock, a SUCCESS copies its outputs to the keys the contract writes, and `terminate(INVALID)`
(a parent preempting it, a timeout, a safe stop) halts it, which leaves the robot safe. `register`
adds every skill of the catalogue and the conditions to a registry, described (parameters and
contract) from the shipped skill catalogue: a skill's module (and Pinocchio, OpenCV with it) is
imported only when a tree uses it. It adapts; the skills decide.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import TYPE_CHECKING

import py_trees
from py_trees.common import Access, Status

from executive.registry import LeafSpec, Registry
from executive.skill_catalogue import (
    CATALOGUE_PATH,
    REGENERATE,
    SKILLS,
    SkillDescription,
    describe_class,
    load_catalogue,
)
from skills.blackboard import BlackboardContract

if TYPE_CHECKING:
    from skills.skill import Skill

__all__ = ["SKILLS", "SkillBehaviour", "ValveKnown", "register", "skill_class"]


def skill_class(where: str) -> type[Skill]:
    """The skill class at "module:Class"."""
    module, name = where.split(":")
    return getattr(importlib.import_module(module), name)


class SkillBehaviour(py_trees.behaviour.Behaviour):
    """One skill in the tree; its feedback message is the skill's reason."""

    def __init__(self, name: str, skill: Skill, leaf_type: str, clock: Callable[[], float]):
        super().__init__(name)
        self.skill, self._clock = skill, clock
        self.contract: BlackboardContract = skill.blackboard
        self.leaf_type = leaf_type
        self.bb = self.attach_blackboard_client(name=name)
        for key in self.contract.goal_keys:
            self.bb.register_key(key, access=Access.READ)
        for key in self.contract.writes:
            self.bb.register_key(key, access=Access.WRITE)

    def initialise(self) -> None:
        goal = {key: self.bb.get(key) for key in self.contract.goal_keys if self.bb.exists(key)}
        self.skill.start(goal)

    def update(self) -> Status:
        # A SkillStatus has py_trees' status names (skills.skill), so the two map by name.
        status = Status[self.skill.tick(self._clock()).name]
        self.feedback_message = self.skill.reason
        if status is Status.SUCCESS:
            for key in self.contract.writes:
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


def _skill_factory(where: str, described: SkillDescription):
    def make(name: str, params: dict, ctx) -> SkillBehaviour:
        cls = skill_class(where)
        if describe_class(described.name, cls) != described:
            raise RuntimeError(
                f"{CATALOGUE_PATH} does not describe skill {described.name} as {where} is now: run `{REGENERATE}`"
            )
        return SkillBehaviour(name, cls(ctx.services["skills"], params), described.name, ctx.clock)

    return make


def register(registry: Registry) -> None:
    catalogue = load_catalogue()
    for skill, where in SKILLS:
        described = catalogue.get(skill)
        if described is None:
            raise RuntimeError(f"{CATALOGUE_PATH} has no skill {skill}: run `{REGENERATE}`")
        contract = described.blackboard
        registry.register(
            LeafSpec(
                skill,
                "skill",
                described.doc,
                _skill_factory(where, described),
                params=described.params,
                reads=contract.typed(contract.reads),
                writes=contract.typed(contract.writes),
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
