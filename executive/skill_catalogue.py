"""The skills' descriptions (doc line, typed parameters, blackboard contract) as shipped data, read
without importing the skills.

Importing a skill loads Pinocchio, OpenCV and SciPy, which checking a mission (`hubo-drc validate`,
`nodes`, `schema`) does not need. `CATALOGUE_PATH` holds what `describe_skills` reads from the
skill classes; a test checks that the shipped file equals a fresh one, and
`python -m executive.skill_catalogue` writes it again after a skill's parameters or its
`blackboard` contract change (`SKILLS` names each skill's class). The tree
builder imports the class itself and checks it against its description. It describes skills; it
builds none.
"""

from __future__ import annotations

import dataclasses
import importlib
import json
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from skills.blackboard import BlackboardContract
from skills.params import REQUIRED, Param

CATALOGUE_PATH = Path(__file__).with_name("skill_catalogue.json")
REGENERATE = "python -m executive.skill_catalogue"

#: Each skill a mission may name, and its class as module:Class.
SKILLS: tuple[tuple[str, str], ...] = (
    ("find_valve", "skills.find_valve:FindValve"),
    ("approach", "skills.approach:Approach"),
    ("grasp", "skills.grasp:Grasp"),
    ("turn_valve", "skills.turn_valve:TurnValve"),
    ("push_lever", "skills.push_lever:PushLever"),
    ("release", "skills.release:Release"),
    ("retreat", "skills.retreat:Retreat"),
    ("home", "skills.home:Home"),
    ("throw", "skills.throw:Throw"),
    ("play_mocap", "skills.play_mocap:PlayMocap"),
)


@dataclass(frozen=True)
class SkillDescription:
    """What a mission author and the mission loader need to know of one skill."""

    name: str
    doc: str
    params: tuple[Param, ...]
    blackboard: BlackboardContract


def describe_class(name: str, cls: Any) -> SkillDescription:
    """The description of skill class `cls` (imported), registered as `name`."""
    doc = cls.doc or (cls.__doc__ or "").strip().split("\n")[0]
    return SkillDescription(name, doc, cls.parameters(), cls.blackboard)


def describe_skills(entries: Iterable[tuple[str, str]]) -> list[SkillDescription]:
    """Each (name, "module:Class") imported and described, in the order given."""
    out = []
    for name, where in entries:
        module, cls_name = where.split(":")
        out.append(describe_class(name, getattr(importlib.import_module(module), cls_name)))
    return out


def _param_json(p: Param) -> dict[str, Any]:
    data = dataclasses.asdict(p)
    data["choices"] = list(p.choices)
    if p.required:
        del data["default"]
    return data


def catalogue_text(descriptions: Iterable[SkillDescription]) -> str:
    skills = {
        d.name: {
            "doc": d.doc,
            "params": [_param_json(p) for p in d.params],
            "blackboard": {k: list(v) for k, v in dataclasses.asdict(d.blackboard).items()},
        }
        for d in descriptions
    }
    return json.dumps({"generated_by": REGENERATE, "skills": skills}, indent=2) + "\n"


def load_catalogue(path: Path = CATALOGUE_PATH) -> dict[str, SkillDescription]:
    """The shipped descriptions by skill name."""
    data = json.loads(path.read_text())
    out = {}
    for name, skill in data["skills"].items():
        params = tuple(
            Param(**{**p, "choices": tuple(p["choices"]), "default": p.get("default", REQUIRED)})
            for p in skill["params"]
        )
        contract = BlackboardContract(**{k: tuple(v) for k, v in skill["blackboard"].items()})
        out[name] = SkillDescription(name, skill["doc"], params, contract)
    return out


def main() -> None:
    CATALOGUE_PATH.write_text(catalogue_text(describe_skills(SKILLS)))
    print(f"wrote {CATALOGUE_PATH}")


if __name__ == "__main__":
    main()
