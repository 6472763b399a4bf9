"""`result.json`: the machine-readable outcome of a run.

The keys `outcome`, `fell`, `sim_time_s` and `wall_time_s` are a contract: later layers add keys,
never rename these. This module only shapes and writes the result; it decides nothing.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Literal

Outcome = Literal["success", "failure", "aborted"]


@dataclass
class RunResult:
    outcome: Outcome
    reason: str
    fell: bool
    sim_time_s: float
    wall_time_s: float
    mission: str
    world: str
    seed: int
    fall: dict[str, Any] | None = None
    realtime_factor: float = 0.0
    valve_angle_deg: float | None = None
    max_tilt_deg: float = 0.0
    min_pelvis_height_m: float = 0.0
    recording: str | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        d = asdict(self)
        d.update(d.pop("extra"))
        return d

    def write(self, path: Path) -> None:
        path.write_text(json.dumps(self.to_json(), indent=2, default=_plain) + "\n")


def _plain(value: Any) -> Any:
    """numpy scalars and arrays (in a skill's figures) as JSON numbers and lists; anything else
    JSON has no form for as its text, so an odd figure never costs the run its result."""
    if hasattr(value, "tolist"):
        return value.tolist()
    return str(value)
