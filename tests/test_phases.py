"""The skills' phase machines: a move the transition table forbids is refused, and every skill's table
names each of its phases and only phases that exist."""

from __future__ import annotations

import enum
import importlib

import pytest

from skills.phases import PhaseError, PhaseMachine

PHASED_SKILLS = ("skills.turn_valve", "skills.grasp", "skills.push_lever_phases", "skills.release", "skills.find_valve")


class Door(enum.StrEnum):
    SHUT = "shut"
    OPEN = "open"
    LOCKED = "locked"


DOOR = {Door.SHUT: (Door.OPEN, Door.LOCKED), Door.OPEN: (Door.SHUT,), Door.LOCKED: (Door.SHUT,)}


def test_a_move_in_the_table_is_made_with_its_time_and_reason():
    door = PhaseMachine(DOOR, Door.SHUT, since_s=1.0)
    door.advance(Door.OPEN, 2.5, "someone knocked")
    assert door.phase is Door.OPEN and door.since_s == 2.5 and door.elapsed(4.0) == 1.5
    assert [(t.source, t.target, t.reason) for t in door.history] == [(Door.SHUT, Door.OPEN, "someone knocked")]


def test_a_move_the_table_forbids_is_refused_and_the_phase_stays():
    door = PhaseMachine(DOOR, Door.OPEN, since_s=1.0)
    with pytest.raises(PhaseError, match="open -> locked is not a transition \\(shut\\)"):
        door.advance(Door.LOCKED, 2.0)
    assert door.phase is Door.OPEN and door.since_s == 1.0 and door.history == []


def test_a_phase_may_begin_again_and_restart_forgets_the_last_run():
    door = PhaseMachine(DOOR, Door.SHUT)
    door.advance(Door.SHUT, 3.0, "again")
    assert door.since_s == 3.0 and len(door.history) == 1
    door.restart(Door.LOCKED, 5.0)
    assert door.phase is Door.LOCKED and door.since_s == 5.0 and door.history == []


def test_a_table_missing_a_phase_is_refused():
    with pytest.raises(PhaseError, match="lacks \\['LOCKED'\\]"):
        PhaseMachine({Door.SHUT: (Door.OPEN,), Door.OPEN: (Door.SHUT,)}, Door.SHUT)


@pytest.mark.parametrize("module", PHASED_SKILLS)
def test_each_skill_s_table_covers_its_phases(module):
    mod = importlib.import_module(module)
    assert set(mod.TRANSITIONS) == set(mod.Phase)
    for source, targets in mod.TRANSITIONS.items():
        assert all(isinstance(t, mod.Phase) for t in targets), source
    PhaseMachine(mod.TRANSITIONS, next(iter(mod.Phase)))
