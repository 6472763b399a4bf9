"""The shipped skill catalogue: what missions are checked against without importing the skills."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from py_trees.common import Status

from executive import skill_leaves
from executive.mission import mission_from_text
from executive.skill_catalogue import CATALOGUE_PATH, REGENERATE, catalogue_text, describe_skills, load_catalogue
from executive.skill_catalogue import SKILLS
from executive.tree import BuildContext, build_tree
from executive.validate_cli import default_registry
from skills.blackboard import BlackboardContract
from skills.skill import SkillStatus

REPO = Path(__file__).resolve().parents[1]


def test_the_shipped_catalogue_describes_the_skills_as_they_are():
    fresh = describe_skills(SKILLS)
    assert CATALOGUE_PATH.read_text() == catalogue_text(fresh), f"run `{REGENERATE}` to regenerate {CATALOGUE_PATH}"
    assert list(load_catalogue().values()) == fresh


def test_a_skill_leaf_from_the_catalogue_builds_and_runs_the_real_skill(skill_sim):
    sim = skill_sim(world=REPO / "sim_worlds/worlds/valve_wheel.yaml")
    registry = default_registry()
    mission = mission_from_text(
        "schema_version: 1\nname: t\ntree:\n  skill: {home: , params: {groups: head}}\n", registry
    )
    tree = build_tree(mission, registry, BuildContext(clock=lambda: sim.now_s, services={"skills": sim.ctx}))
    for _ in range(200):
        tree.tick_once()
        if tree.status is not Status.RUNNING:
            break
        sim.advance(0.05)
    assert tree.status is Status.SUCCESS, tree.feedback_message


def test_a_skill_whose_description_is_stale_is_refused_when_a_tree_builds_it():
    where = dict(SKILLS)["home"]
    stale = dataclasses.replace(load_catalogue()["home"], params=load_catalogue()["home"].params[:-1])
    make = skill_leaves._skill_factory(where, stale)
    with pytest.raises(RuntimeError, match=f"does not describe skill home .* run `{REGENERATE}`"):
        make("h", {}, BuildContext(clock=lambda: 0.0))


def test_the_registry_s_blackboard_use_is_the_skill_s_own_contract():
    registry = default_registry()
    for name, where in SKILLS:
        contract = skill_leaves.skill_class(where).blackboard
        spec = registry.get(name)
        assert spec.reads == contract.typed(contract.reads), name
        assert spec.writes == contract.typed(contract.writes), name


def test_a_catalogue_whose_blackboard_contract_is_stale_is_refused_when_a_tree_builds_it():
    grasp = load_catalogue()["grasp"]
    stale = dataclasses.replace(grasp, blackboard=dataclasses.replace(grasp.blackboard, writes=()))
    make = skill_leaves._skill_factory(dict(SKILLS)["grasp"], stale)
    with pytest.raises(RuntimeError, match=f"does not describe skill grasp .* run `{REGENERATE}`"):
        make("g", {}, BuildContext(clock=lambda: 0.0))


def test_a_contract_naming_a_key_without_a_type_is_refused():
    with pytest.raises(ValueError, match="blackboard keys \\['lever_angle_deg'\\] have no type"):
        BlackboardContract(writes=("lever_angle_deg",))


def test_every_skill_halts_safely_before_it_ever_started(skill_sim):
    """A tree may halt a leaf it never ticked: each skill's halt then does nothing and leaves it idle."""
    sim = skill_sim(world=REPO / "sim_worlds/worlds/valve_wheel.yaml")
    for name, where in SKILLS:
        skill = skill_leaves.skill_class(where)(sim.ctx, {})
        skill.halt()
        skill.halt()
        assert skill.status is SkillStatus.INVALID and skill.reason == "", name
