"""The world a mission names, found, read and checked, with errors that name the mission's `world:` line.

A mission's world is a file path (relative to the mission file's folder, else to the working
directory) or an inline mapping. `world_problems` is the check `validate` and `run` share, so
`validate` refuses every world `run` would; `mission_world` is the loaded world. Both only read
and validate (sim_worlds.world_file, no physics); building the scene is the runner's job.
"""

from __future__ import annotations

from pathlib import Path

from executive.mission import WorldRef
from lowlevel.config_files import ConfigError, short_repr
from sim_worlds.world_file import World, load_world, world_from_doc

_LONGEST_SHOWN_PATH = 300


def _exists(path: Path) -> bool:
    try:
        return path.exists() or path.is_symlink()
    except (OSError, ValueError):  # a name too long, or one the system cannot hold: it is not there
        return False


def _shown(path: Path) -> str:
    text = str(path)
    return text if len(text) <= _LONGEST_SHOWN_PATH else short_repr(text)


def world_file(ref: WorldRef) -> Path:
    """Where a world path written in a mission points: beside the mission if there, else as written."""
    path = Path(ref.path)
    if path.is_absolute():
        return path
    beside = ref.mission_dir / path
    return beside if _exists(beside) or not _exists(path) else path


def _checked(ref: WorldRef) -> tuple[World | None, list[str]]:
    try:
        if ref.inline is not None:
            return world_from_doc(ref.inline), []
        return load_world(world_file(ref)), []
    except ConfigError as err:
        if ref.inline is not None:  # its problems already name the mission's lines
            return None, err.problems
        path = world_file(ref)
        if not _exists(path):
            beside = ref.mission_dir / ref.path
            looked = _shown(beside) if beside == path else f"{_shown(beside)} or {_shown(path)}"
            return None, [
                f"{ref.at}: world: the world file {short_repr(ref.path)} does not exist (looked for {looked})"
            ]
        noun = "problem" if len(err.problems) == 1 else "problems"
        return None, [f"{ref.at}: world: the world file {path} has {len(err.problems)} {noun}:", *err.problems]


def world_problems(ref: WorldRef) -> list[str]:
    """Every problem with the mission's world: a missing or bad file named at the mission's line, then its own."""
    return _checked(ref)[1]


def mission_world(ref: WorldRef) -> World:
    """The mission's world, or a ConfigError whose problems start at the mission's `world:` line."""
    world, problems = _checked(ref)
    if world is None:
        raise ConfigError(ref.mission, problems)
    return world
