"""A campaign's worlds: which ones (`--seeds A-B` or `--worlds DIR`), the faults laid on them, their missions.

Every world is built and validated here, before anything runs, so a bad seed range, world file,
faults file or mission is a `UserError` naming what and where, and no world starts. A world
with no MISSION gets the shipped mission for its valve type. It chooses and describes worlds; it
must not run them.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import BaseModel
from pydantic_core import to_jsonable_python

from lowlevel.config_files import read_yaml
from lowlevel.errors import UserError
from sim_worlds.random_world import random_world
from sim_worlds.world_file import KNOWN_KEYS, World, load_world, world_from_doc

REPO = Path(__file__).resolve().parents[1]
SHIPPED_MISSIONS = {"wheel": REPO / "missions" / "valve_wheel.yaml", "lever": REPO / "missions" / "valve_lever.yaml"}
HELD_OUT_SEEDS = range(1000, 1200)  # random_world seeds kept for reporting: never run them for tuning
#: World file keys that describe the scene; every other key is a fault or a disturbance (sensors,
#: bus, ...) that `--faults` lays on every world.
SCENE_KEYS = ("name", "seed", "valve", "robot", "lighting", "distractors")
FAULT_KEYS = tuple(k for k in World.model_fields if k not in SCENE_KEYS)
_SEEDS = re.compile(r"^\s*(\d+)\s*(?:-\s*(\d+)\s*)?$")


@dataclass(frozen=True)
class CampaignWorld:
    """One world of a campaign: its id (its directory in OUT), where it came from and what it is."""

    id: str
    source: str
    world: World
    mission: Path

    @property
    def valve(self) -> str | None:
        return self.world.valve.type if self.world.valve is not None else None

    def features(self) -> dict[str, Any]:
        """What the report plots OK and failed worlds against."""
        v, start = self.world.valve, self.world.robot.start
        if v is None:
            return {"valve": None, "lighting": self.world.lighting.scale}
        dx, dy = v.position[0] - start.x, v.position[1] - start.y
        facing = start.yaw_deg + 180.0  # the yaw of a face looking back along the robot's start heading
        return {
            "valve": v.type,
            "distance_m": round(math.hypot(dx, dy), 3),
            "height_m": round(v.position[2], 3),
            "face_yaw_deg": round((v.yaw_deg - facing + 180.0) % 360.0 - 180.0, 2),
            "lighting": round(self.world.lighting.scale, 3),
            "resistance_n": round(v.resistance_n, 2),
        }


@dataclass(frozen=True)
class Faults:
    """The fault and disturbance sections of a world file, laid on every world of a campaign."""

    source: str
    sections: dict[str, Any]  # key -> the fields the file sets (validated values), or the whole value

    def apply(self, world: World) -> World:
        """The world with each fault field the file sets replaced; the fields it leaves out stay the world's."""
        update = {}
        for key, value in self.sections.items():
            current = getattr(world, key)
            update[key] = current.model_copy(update=value) if isinstance(current, BaseModel) else value
        return world.model_copy(update=update)

    def digest(self) -> str:
        # a section may hold models (the disturbances): digested as their JSON
        return hashlib.sha256(json.dumps(to_jsonable_python(self.sections), sort_keys=True).encode()).hexdigest()[:12]


def parse_seeds(text: str) -> range:
    """`A-B` (inclusive) or `A` as a range of random_world seeds."""
    m = _SEEDS.match(text)
    if m is None:
        raise UserError(f"--seeds: expected A-B or A (e.g. 0-9), got {text!r}")
    first, last = int(m.group(1)), int(m.group(2) if m.group(2) is not None else m.group(1))
    if last < first:
        raise UserError(f"--seeds {text}: the last seed {last} is below the first {first}")
    if last > 2**32 - 1:
        raise UserError(f"--seeds {text}: seeds go up to {2**32 - 1}")
    return range(first, last + 1)


def load_faults(path: Path) -> Faults:
    """The fault keys of a world file; a scene key in it is a mistake (it would change every world)."""
    doc = read_yaml(path)
    checked = world_from_doc(doc)  # every value checked, with file:line:col on a mistake
    scene = [k for k in doc.data if k in SCENE_KEYS]
    if scene:
        raise UserError(
            f"{doc.where((scene[0],), key=True)}: {scene[0]}: a faults file sets only fault and "
            f"disturbance keys ({', '.join(FAULT_KEYS)}), not the scene"
        )
    sections: dict[str, Any] = {}
    for key, written in doc.data.items():
        value = getattr(checked, key)
        if isinstance(value, BaseModel):
            if not isinstance(written, dict) or not written:
                raise UserError(f"{doc.where((key,))}: {key}: expected a mapping of {', '.join(KNOWN_KEYS[(key,)])}")
            sections[key] = {f: getattr(value, f) for f in written}
        else:
            sections[key] = value
    if not sections:
        raise UserError(f"{path}: sets no fault or disturbance key (expected some of: {', '.join(FAULT_KEYS)})")
    return Faults(str(path), sections)


def mission_for(world: World, source: str, mission: Path | None) -> Path:
    if mission is not None:
        return mission.resolve()
    if world.valve is None:
        raise UserError(f"{source}: the world has no valve, so no shipped mission fits it; give a MISSION")
    return SHIPPED_MISSIONS[world.valve.type]


def seed_worlds(seeds: range, mission: Path | None, faults: Faults | None) -> list[CampaignWorld]:
    out = []
    for seed in seeds:
        world = random_world(seed)
        world = faults.apply(world) if faults else world
        source = f"random_world({seed})"
        out.append(CampaignWorld(f"seed{seed}", source, world, mission_for(world, source, mission)))
    return out


def dir_worlds(directory: Path, mission: Path | None, faults: Faults | None) -> list[CampaignWorld]:
    """Every `*.yaml` / `*.yml` world file in `directory`, by name."""
    if not directory.is_dir():
        raise UserError(f"--worlds {directory}: no such directory")
    files = sorted(p for p in directory.iterdir() if p.suffix in (".yaml", ".yml") and p.is_file())
    if not files:
        raise UserError(f"--worlds {directory}: no world files (*.yaml) in it")
    stems = [p.stem for p in files]
    twins = sorted({s for s in stems if stems.count(s) > 1})
    if twins:
        raise UserError(f"--worlds {directory}: two files for world {twins[0]!r} (.yaml and .yml)")
    out = []
    for path in files:
        world = load_world(path)
        world = faults.apply(world) if faults else world
        out.append(CampaignWorld(path.stem, str(path), world, mission_for(world, str(path), mission)))
    return out


def touches_held_out(worlds: list[CampaignWorld]) -> bool:
    return any(w.source.startswith("random_world(") and w.world.seed in HELD_OUT_SEEDS for w in worlds)
