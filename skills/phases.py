"""A skill's phases as an explicit state machine: an Enum of phases, a transition table, one `advance`.

A skill that goes through phases (look -> plan -> turn -> ...) names them in an `enum.StrEnum`
(the value is the phase's name in reasons and logs), declares in one table which phase may follow
which, and moves only by `advance(to, now_s, why)`, which checks the move against the table and
keeps when the phase began and why. Which handler ticks in which phase is the skill's own dispatch
table, built once. A move the table does not allow is a bug in the skill, so it raises
`PhaseError` rather than move. This module holds the machine only: it knows no skill, sends no
request and reads no state.
"""

from __future__ import annotations

import enum
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Generic, TypeVar

P = TypeVar("P", bound=enum.Enum)


class PhaseError(RuntimeError):
    """A skill asked for a phase change its transition table does not allow."""


@dataclass(frozen=True)
class Transition(Generic[P]):
    """One phase change: from where, to where, when and why."""

    source: P
    target: P
    at_s: float
    reason: str


@dataclass
class PhaseMachine(Generic[P]):
    """The current phase, when it began, and the moves made; `transitions[p]` lists where `p` may go."""

    transitions: Mapping[P, Iterable[P]]
    phase: P
    since_s: float = 0.0
    history: list[Transition[P]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.transitions = {p: frozenset(to) for p, to in self.transitions.items()}
        phases = set(type(self.phase))
        missing = phases - set(self.transitions)
        if missing:
            raise PhaseError(f"transition table of {type(self.phase).__name__} lacks {sorted(p.name for p in missing)}")

    def restart(self, phase: P, now_s: float) -> None:
        """Begin a new run in `phase`, forgetting the last run's moves."""
        self.phase, self.since_s = phase, now_s
        self.history = []

    def advance(self, to: P, now_s: float, reason: str = "") -> None:
        """Move to phase `to` (a phase may always begin again); a move the table forbids raises PhaseError."""
        if to is not self.phase and to not in self.transitions[self.phase]:
            allowed = ", ".join(sorted(p.value for p in self.transitions[self.phase])) or "nothing"
            raise PhaseError(f"{type(to).__name__}: {self.phase.value} -> {to.value} is not a transition ({allowed})")
        self.history.append(Transition(self.phase, to, now_s, reason))
        self.phase, self.since_s = to, now_s

    def elapsed(self, now_s: float) -> float:
        """Time in the current phase."""
        return now_s - self.since_s

    def is_in(self, *phases: P) -> bool:
        return self.phase in phases
