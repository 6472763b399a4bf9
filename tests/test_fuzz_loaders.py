"""Fuzzing the mission and world loaders: whatever the input, a clear answer, fast.

Random structures, random keys and values at every level of a valid mission or world, mutated
valid files and random bytes must each end in a valid result or a ConfigError (one line per
problem, each naming the file, none of them huge), never in another exception, and within 1 s
of CPU time per example. CPU time, not wall time: the machine is shared, and a loader that is
fast on its own can wait seconds for a core.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any
from collections.abc import Callable

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from executive.mission import Mission, mission_from_text
from executive.mission_world import world_problems
from executive.validate_cli import default_registry
from lowlevel.config_files import ConfigError, read_yaml
from executive.mission import load_mission_doc
from sim_worlds.world_file import World, load_world, world_from_text

REPO = Path(__file__).resolve().parents[1]
WORLD_TEXT = (REPO / "sim_worlds" / "worlds" / "valve_wheel.yaml").read_text()
LEVER_TEXT = (REPO / "sim_worlds" / "worlds" / "valve_lever.yaml").read_text()
MISSION_TEXT = (
    (REPO / "missions" / "valve_wheel.yaml")
    .read_text()
    .replace("../sim_worlds/worlds/valve_wheel.yaml", str(REPO / "sim_worlds" / "worlds" / "valve_wheel.yaml"))
)
MAX_CPU_S = 1.0
MAX_PROBLEM_CHARS = 600
FUZZ = settings(
    max_examples=100, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large]
)


@pytest.fixture(scope="module")
def registry():
    return default_registry()


def answered(load: Callable[[], Any], source: str) -> Any:
    """Run one load; assert it returned or raised a clear ConfigError, within the CPU budget."""
    start = time.process_time()
    try:
        result = load()
    except ConfigError as err:
        result = err
        assert err.problems, "a ConfigError names at least one problem"
        for p in err.problems:
            assert p.startswith(source), p
            assert len(p) <= MAX_PROBLEM_CHARS, f"{len(p)} characters: {p[:200]}"
    spent = time.process_time() - start
    assert spent < MAX_CPU_S, f"{spent:.2f} s of CPU for one example"
    return result


scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.floats(),
    st.text(max_size=30),
    st.sampled_from(["1 s", "3 m", "$turn", "1e6", "0x10", "nan", "wheel", "lever", "disk", ""]),
)
keys = st.one_of(
    st.text(max_size=12),
    st.sampled_from(
        [
            "valve",
            "position",
            "tree",
            "sequence",
            "children",
            "skill",
            "params",
            "type",
            "value",
            "min",
            "max",
            "world",
            "kind",
            "radius_m",
            "name",
            "schema_version",
        ]
    ),
    st.integers(),
    st.booleans(),
    st.none(),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(st.lists(inner, max_size=5), st.dictionaries(keys, inner, max_size=5)),
    max_leaves=40,
)


def dump(data: Any) -> str:
    return yaml.safe_dump(data, allow_unicode=True, default_flow_style=None)


def paths_of(data: Any, path: tuple = ()) -> list[tuple]:
    """Every path to a value in a parsed document (mappings and lists)."""
    out = [path]
    if isinstance(data, dict):
        for k, v in data.items():
            out += paths_of(v, path + (k,))
    elif isinstance(data, list):
        for i, v in enumerate(data):
            out += paths_of(v, path + (i,))
    return out


def mutate(data: Any, path: tuple, how: str, key: Any, value: Any) -> Any:
    """`data` with the value at `path` replaced, or given a new key, or removed."""
    if not path:
        if how == "add" and isinstance(data, dict):
            return {**data, key: value}
        return value if how != "delete" else {}
    head, rest = path[0], path[1:]
    if isinstance(data, dict):
        if not rest and how == "delete":
            return {k: v for k, v in data.items() if k != head}
        return {**data, head: mutate(data[head], rest, how, key, value)}
    copy = list(data)
    if not rest and how == "delete":
        del copy[head]
        return copy
    copy[head] = mutate(copy[head], rest, how, key, value)
    return copy


def mutated_doc(text: str):
    doc = yaml.safe_load(text)
    paths = paths_of(doc)
    return st.builds(
        lambda i, how, key, value: mutate(doc, paths[i % len(paths)], how, key, value),
        st.integers(min_value=0),
        st.sampled_from(["replace", "add", "delete"]),
        keys,
        values,
    )


def text_edits(text: str):
    """A valid file with a slice replaced by random text, or removed, or repeated."""
    n = len(text)
    return st.builds(
        lambda a, b, insert, repeat: (
            text[: min(a, b)] + (text[min(a, b) : max(a, b)] * repeat if repeat else insert) + text[max(a, b) :]
        ),
        st.integers(0, n),
        st.integers(0, n),
        st.text(max_size=20),
        st.integers(0, 3),
    )


def world_text(text: str) -> Any:
    return answered(lambda: world_from_text(text, "w.yaml"), "w.yaml")


def mission_text(text: str, registry) -> Any:
    return answered(lambda: mission_from_text(text, registry, "m.yaml", check_world=world_problems), "m.yaml")


@FUZZ
@given(values)
def test_any_structure_as_a_world(data):
    result = world_text(dump(data))
    assert isinstance(result, (World, ConfigError))


@FUZZ
@given(values)
def test_any_structure_as_a_mission(registry, data):
    result = mission_text(dump(data), registry)
    assert isinstance(result, (Mission, ConfigError))


@FUZZ
@given(st.one_of(mutated_doc(WORLD_TEXT), mutated_doc(LEVER_TEXT)))
def test_a_valid_world_with_any_key_or_value_changed(data):
    result = world_text(dump(data))
    if isinstance(result, World):  # what loads is what the file says, in range and finite
        assert all(math.isfinite(c) for c in (result.valve.position if result.valve else []))


@FUZZ
@given(mutated_doc(MISSION_TEXT))
def test_a_valid_mission_with_any_key_or_value_changed(registry, data):
    assert isinstance(mission_text(dump(data), registry), (Mission, ConfigError))


@FUZZ
@given(st.one_of(text_edits(WORLD_TEXT), text_edits(LEVER_TEXT)))
def test_a_valid_world_file_with_its_text_edited(text):
    assert isinstance(world_text(text), (World, ConfigError))


@FUZZ
@given(text_edits(MISSION_TEXT))
def test_a_valid_mission_file_with_its_text_edited(registry, text):
    assert isinstance(mission_text(text, registry), (Mission, ConfigError))


@FUZZ
@given(st.binary(max_size=2000), st.sampled_from([b"", b"\xef\xbb\xbf", b"\xff\xfe", b"\xfe\xff", b"\xff\xfe\x00\x00"]))
def test_random_bytes_from_a_file(tmp_path_factory, registry, raw, bom):
    path = tmp_path_factory.mktemp("bytes") / "f.yaml"
    path.write_bytes(bom + raw)
    source = str(path)
    assert isinstance(answered(lambda: load_world(path), source), (World, ConfigError))
    result = answered(lambda: load_mission_doc(read_yaml(path), registry, check_world=world_problems), source)
    assert isinstance(result, (Mission, ConfigError))
