"""A skill's blackboard contract: the keys it reads (its goal) and writes (its outputs), with their types.

Each skill class declares one `BlackboardContract`; the skill catalogue ships it, and the registry and
the tree read it from there, so checking a mission needs no skill imported. It declares; it reads and
writes no blackboard itself, and imports nothing of the skills.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType

#: The blackboard keys skills hand on, each with the type a mission declares it as.
KEY_TYPES: Mapping[str, str] = MappingProxyType({"valve": "valve_estimate", "stance": "stance", "grasp": "grasp"})


@dataclass(frozen=True)
class BlackboardContract:
    """How a skill uses the blackboard: the one declaration the registry and the tree read."""

    reads: tuple[str, ...] = ()  # keys that must be written before it runs (passed in its goal)
    optional_reads: tuple[str, ...] = ()  # keys passed in its goal when something wrote them
    writes: tuple[str, ...] = ()  # keys copied from its `outputs` on SUCCESS

    def __post_init__(self) -> None:
        unknown = sorted(k for k in (*self.reads, *self.optional_reads, *self.writes) if k not in KEY_TYPES)
        if unknown:
            raise ValueError(f"blackboard keys {unknown} have no type; the known keys: {', '.join(KEY_TYPES)}")

    @property
    def goal_keys(self) -> tuple[str, ...]:
        return (*self.reads, *self.optional_reads)

    @staticmethod
    def typed(keys: tuple[str, ...]) -> tuple[tuple[str, str], ...]:
        """(key, its blackboard type) for each key."""
        return tuple((k, KEY_TYPES[k]) for k in keys)
