"""The shipped skill catalogue: what missions are checked against without importing the skills."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
from py_trees.common import Status

from executive import skill_leaves
from executive.mission import mission_from_text
from executive.skill_catalogue import CATALOGUE_PATH, REGENERATE, catalogue_text, describe_skills, load_catalogue
from executive.skill_leaves import SKILLS
from executive.tree import BuildContext, build_tree
from executive.validate_cli import default_registry

REPO = Path(__file__).resolve().parents[1]


def test_the_shipped_catalogue_describes_the_skills_as_they_are():
    fresh = describe_skills((e.name, e.cls) for e in SKILLS)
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
    entry = next(e for e in SKILLS if e.name == "home")
    stale = dataclasses.replace(load_catalogue()["home"], params=load_catalogue()["home"].params[:-1])
    make = skill_leaves._skill_factory(entry, stale)
    with pytest.raises(RuntimeError, match=f"does not describe skill home .* run `{REGENERATE}`"):
        make("h", {}, BuildContext(clock=lambda: 0.0))
