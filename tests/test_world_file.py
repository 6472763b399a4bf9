"""World files: defaults, every kind of mistake with its clear message, and random worlds."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from sim_worlds import random_world as rw
from sim_worlds.random_world import random_world
from lowlevel.errors import UserError
from sim_worlds.world_file import KNOWN_KEYS, ConfigError, World, load_world, world_from_text

REPO = Path(__file__).resolve().parents[1]


def problems(text: str) -> list[str]:
    with pytest.raises(ConfigError) as err:
        world_from_text(text, "bad.yaml")
    return err.value.problems


def test_shipped_worlds_load():
    for path in (REPO / "sim_worlds" / "worlds").glob("*.yaml"):
        assert isinstance(load_world(path), World)


def test_an_empty_mapping_means_all_defaults():
    w = world_from_text("{}\n")
    assert w.valve is not None and w.valve.type == "wheel" and w.valve.resistance_n == 15.0
    assert w.robot.start.x == 0.0 and w.lighting.scale == 1.0


def test_unknown_key_names_line_column_and_the_keys_expected():
    (p,) = problems("seed: 1\nvalve:\n  radius_m: 0.15\n  colour: [1, 0, 0]\n")
    assert p.startswith("bad.yaml:4:3: valve.colour: unknown key")
    assert "color" in p and "radius_m" in p


def test_wrong_type_is_reported_with_what_was_found():
    (p,) = problems("lighting:\n  scale: bright\n")
    assert p.startswith("bad.yaml:2:10: lighting.scale:") and "valid number" in p and "'bright'" in p


def test_quoted_numbers_are_not_numbers():
    (p,) = problems('valve:\n  resistance_n: "15"\n')
    assert "valve.resistance_n" in p and "'15'" in p


def test_out_of_range_value_says_the_bound():
    (p,) = problems("valve:\n  radius_m: 0.5\n")
    assert p.startswith("bad.yaml:2:13: valve.radius_m:") and "0.2" in p and "0.5" in p


def test_bad_enum_lists_the_choices():
    (p,) = problems("valve:\n  type: gate\n")
    assert "'wheel'" in p and "'lever'" in p and "'gate'" in p


def test_all_problems_come_in_one_pass():
    ps = problems("valve:\n  radius_m: 0.5\n  mount: ceiling\nlighting: {scale: 9}\nrobots: {}\n")
    assert len(ps) == 4
    assert all(re.match(r"bad\.yaml:\d+:\d+: ", p) for p in ps)


def test_unreadable_yaml_points_at_the_syntax_error():
    (p,) = problems("valve:\n  position: [1, 2\n")
    assert p.startswith("bad.yaml:") and "not valid YAML" in p


def test_duplicate_keys_are_errors():
    (p,) = problems("seed: 1\nseed: 2\n")
    assert "duplicate key 'seed'" in p


def test_unknown_distractor_kind_and_missing_key():
    ps = problems("distractors:\n  - {kind: disk}\n  - {kind: cone, position: [1, 1, 1]}\n")
    assert any("distractors.0.position: required key is missing" in p for p in ps)
    assert any("distractors.1" in p and "'cone'" in p for p in ps)


def test_a_missing_file_is_named(tmp_path):
    with pytest.raises(ConfigError) as err:
        load_world(tmp_path / "nope.yaml")
    assert "nope.yaml: no such file" in str(err.value)


def test_yaml_tags_cannot_run_code():
    ps = problems("seed: !!python/object/apply:os.system ['true']\n")
    assert "not valid YAML" in ps[0]


def test_every_world_key_is_documented_in_the_readme():
    readme = (REPO / "README.md").read_text()
    section = readme.split("## World files", 1)[1].split("\n## ", 1)[0]
    for path, keys in KNOWN_KEYS.items():
        for key in keys:
            dotted = ".".join((*path, key))
            documented = (
                f"`{dotted}`" in section
                or f"`{dotted}." in section
                or (path == ("distractors",) and f"`{key}`" in section)
            )
            assert documented, f"world key {dotted} is not in the README"


def test_random_world_is_deterministic_per_seed():
    assert random_world(11) == random_world(11)
    assert random_world(11) != random_world(12)


def test_random_worlds_stay_in_their_documented_ranges():
    kinds = set()
    for seed in range(200):
        w = random_world(seed)
        v = w.valve
        kinds.add(v.type)
        assert rw.VALVE_DISTANCE_M[0] <= v.position[0] <= rw.VALVE_DISTANCE_M[1]
        assert rw.VALVE_LATERAL_M[0] <= v.position[1] <= rw.VALVE_LATERAL_M[1]
        assert rw.VALVE_HEIGHT_M[0] <= v.position[2] <= rw.VALVE_HEIGHT_M[1]
        off = (v.yaw_deg - 180.0 + 180.0) % 360.0 - 180.0
        assert -30.0 <= off <= 30.0
        assert rw.WHEEL_RADIUS_M[0] <= v.radius_m <= rw.WHEEL_RADIUS_M[1]
        assert rw.LEVER_LENGTH_M[0] <= v.handle_length_m <= rw.LEVER_LENGTH_M[1]
        assert rw.LIGHTING_SCALE[0] <= w.lighting.scale <= rw.LIGHTING_SCALE[1]
        assert rw.DISTRACTOR_COUNT[0] <= len(w.distractors) <= rw.DISTRACTOR_COUNT[1]
        for d in w.distractors:
            dist = sum((a - b) ** 2 for a, b in zip(d.position, v.position)) ** 0.5
            assert dist >= rw.DISTRACTOR_CLEARANCE_M
    assert kinds == {"wheel", "lever"}


def test_a_disturbance_is_a_push_at_a_time_or_at_a_nodes_start():
    w = world_from_text(
        "disturbances:\n  - {at_node: turn, force_n: [40, 0, 0]}\n  - {at_s: 12.5, body: Body_Hip, force_n: [0, -30, 0], duration_s: 0.5}\n"
    )
    first, second = w.disturbances
    assert (first.at_node, first.body, first.duration_s) == ("turn", "Body_Torso", 0.2)
    assert (second.at_s, second.body, second.force_n) == (12.5, "Body_Hip", [0.0, -30.0, 0.0])


@pytest.mark.parametrize(
    ("entry", "says"),
    [
        ("{force_n: [40, 0, 0]}", "disturbances.0: give exactly one of at_s"),
        ("{at_s: 1, at_node: turn, force_n: [40, 0, 0]}", "give exactly one of at_s"),
        ("{at_s: 1, body: Body_Tail, force_n: [40, 0, 0]}", "disturbances.0.body: no body 'Body_Tail' on the robot"),
        ("{at_s: 1, force_n: [900, 0, 0]}", "disturbances.0.force_n.0"),
        ("{at_s: 1, force_n: [40, 0]}", "disturbances.0.force_n"),
        ("{at_s: -1, force_n: [40, 0, 0]}", "disturbances.0.at_s"),
        ("{at_s: 1, force_n: [40, 0, 0], duration_s: 0}", "disturbances.0.duration_s"),
        ("{at_s: 1, force_n: [40, 0, 0], push: hard}", "disturbances.0.push"),
    ],
)
def test_a_bad_disturbance_is_named_with_its_line(entry, says):
    found = problems(f"disturbances:\n  - {entry}\n")
    assert any(says in p for p in found), found
    assert all(":2:" in p for p in found), found  # the line of the entry


def test_a_disturbance_at_a_node_the_mission_lacks_is_refused_before_the_run():
    from executive.run_args import check_disturbances, load_checked

    mission, _ = load_checked(REPO / "missions" / "stand.yaml")
    world = world_from_text("disturbances:\n  - {at_node: turn, force_n: [40, 0, 0]}\n")
    with pytest.raises(UserError, match="disturbances.0.at_node: the mission 'stand' has no node 'turn'"):
        check_disturbances(world, mission, "w.yaml")
    check_disturbances(world_from_text("disturbances:\n  - {at_node: stand_still, force_n: [1, 0, 0]}\n"), mission, "w")
