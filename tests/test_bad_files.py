"""Bad mission and world files as people really produce them: each refused with one clear line, fast.

Hangs and crashes (alias bombs, devices, FIFOs, huge or binary files, deep nesting), values that
were accepted though wrong (a missing world file, nan, objects inside the robot at its start,
an empty world path, `schema_version: true`) and unclear messages (min above max, YAML 1.2
floats, huge values echoed whole), through the loaders and through `hubo-drc validate`.
"""

from __future__ import annotations

import os
import re
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest

from executive.cli import main
from executive.mission import mission_from_text
from executive.mission_world import world_problems
from executive.validate_cli import default_registry
from lowlevel.config_files import MAX_DEPTH, MAX_FILE_BYTES, MAX_VALUES, ConfigError, read_yaml
from sim_worlds import start_clearance as sc
from sim_worlds.scene import build_scene
from sim_worlds.world_file import World, load_world, world_from_text

REPO = Path(__file__).resolve().parents[1]
WHEEL_WORLD = REPO / "sim_worlds" / "worlds" / "valve_wheel.yaml"


@pytest.fixture(scope="module")
def registry():
    return default_registry()


def world_problems_of(text: str) -> list[str]:
    with pytest.raises(ConfigError) as err:
        world_from_text(text, "w.yaml")
    return err.value.problems


def mission_problems(text: str, registry, source: str = "m.yaml") -> list[str]:
    with pytest.raises(ConfigError) as err:
        mission_from_text(text, registry, source, check_world=world_problems)
    return err.value.problems


def mission(tree: str = "{action: succeed}", **top: str) -> str:
    lines = {"schema_version": "1", "name": "t", **top, "tree": tree}
    return "".join(f"{k}: {v}\n" for k, v in lines.items())


def validate(path: Path, capsys) -> tuple[int, str]:
    code = main(["validate", str(path)])
    out = capsys.readouterr()
    assert "Traceback" not in out.err
    return code, out.out + out.err


# --- limits before parsing ----------------------------------------------------------------------


def test_an_alias_bomb_is_refused_at_once(registry):
    lines = ["a0: &a0 [x, x, x, x, x, x, x, x, x, x]"]
    lines += [f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 10) + "]" for i in range(1, 10)]
    text = "\n".join(lines) + "\n" + mission()
    assert len(text) < 2500
    start = time.process_time()
    (p,) = mission_problems(text, registry)
    assert time.process_time() - start < 1.0
    assert re.match(r"m\.yaml:5:\d+: too big: the document holds more than 50000 values", p), p
    assert str(MAX_VALUES) in p


def test_modest_aliases_and_merge_keys_still_work():
    w = world_from_text(
        "valve: {type: wheel, position: [1.6, 0.0, 1.0], color: &red [0.9, 0.1, 0.1]}\n"
        "distractors:\n"
        "  - &ball {kind: ball, position: [1.6, 1.0, 1.0], radius_m: 0.12, color: *red}\n"
        "  - {<<: *ball, position: [1.6, -1.0, 1.0]}\n"
    )
    assert w.distractors[0].color == w.valve.color == [0.9, 0.1, 0.1]
    assert w.distractors[1].radius_m == 0.12 and w.distractors[1].position == [1.6, -1.0, 1.0]


def test_a_recursive_alias_is_refused():
    (p,) = world_problems_of("distractors: &d [*d]\n")
    assert "w.yaml:1:" in p and "alias *d refers to a value that contains it" in p


@pytest.mark.parametrize("device", ["/dev/urandom", "/dev/zero"])
def test_devices_are_refused_by_what_they_are(device, capsys):
    if not os.path.exists(device):
        pytest.skip(f"no {device} here")
    start = time.monotonic()
    code, out = validate(Path(device), capsys)
    assert code == 2 and f"{device}: is a character device" in out
    assert time.monotonic() - start < 30  # the registry's imports, not the refusal


def test_directories_and_fifos_are_refused_without_blocking(tmp_path):
    with pytest.raises(ConfigError, match="is a directory"):
        load_world(tmp_path)
    fifo = tmp_path / "pipe.yaml"
    os.mkfifo(fifo)  # opening it would block until a writer came
    with pytest.raises(ConfigError, match=r"pipe\.yaml: is a FIFO \(named pipe\), not a mission or world file"):
        load_world(fifo)


def test_a_file_over_the_size_limit_says_the_limit(tmp_path, registry):
    big = tmp_path / "big.yaml"
    children = "".join(f"      - action: {{wait: , params: {{duration: 1 s}}, name: w{i}}}\n" for i in range(90_000))
    big.write_text(mission(tree=f"\n  sequence:\n    children:\n{children}"))
    assert big.stat().st_size > 5 * MAX_FILE_BYTES
    start = time.process_time()
    with pytest.raises(ConfigError) as err:
        read_yaml(big)
    assert time.process_time() - start < 0.5
    (p,) = err.value.problems
    assert p == f"{big}: {big.stat().st_size / 2**20:.1f} MiB, over the 1.0 MiB limit for mission and world files"
    with pytest.raises(ConfigError, match="over the 1.0 MiB limit"):
        mission_from_text(big.read_text(), registry)


def test_deep_nesting_is_refused_with_the_limit():
    (p,) = world_problems_of("valve:\n" + "".join("  " * i + f"k{i}:\n" for i in range(1, 150)))
    assert f"nested more than {MAX_DEPTH} levels deep" in p and p.startswith("w.yaml:")
    (p,) = world_problems_of("valve: " + "[" * 5000 + "]" * 5000 + "\n")
    assert f"nested more than {MAX_DEPTH} levels deep" in p


def test_the_limits_are_where_they_say(registry):
    from lowlevel.config_files import parse_yaml

    assert parse_yaml("a: " + "[" * (MAX_DEPTH - 1) + "]" * (MAX_DEPTH - 1), "x").data["a"]
    with pytest.raises(ConfigError, match=f"nested more than {MAX_DEPTH} levels deep"):
        parse_yaml("a: " + "[" * MAX_DEPTH + "]" * MAX_DEPTH, "x")
    # 4540 leaves of 11 values each, just under the value limit: checked whole, about 1 s of CPU here
    children = "".join(f"      - action: {{wait: , name: w{i}, params: {{duration: 1 s}}}}\n" for i in range(4540))
    start = time.process_time()
    m = mission_from_text(mission(tree=f"\n  sequence:\n    children:\n{children}"), registry)
    assert len(m.root.children) == 4540 and time.process_time() - start < 3.0
    with pytest.raises(ConfigError, match="more than 50000 values"):
        mission_from_text(mission(tree=f"\n  sequence:\n    children:\n{children * 2}"), registry)


def test_text_encodings(tmp_path):
    text = WHEEL_WORLD.read_text()
    for name, raw in (
        ("bom8", b"\xef\xbb\xbf" + text.encode()),
        ("utf16", text.encode("utf-16")),
        ("utf32", text.encode("utf-32")),
    ):
        (tmp_path / name).write_bytes(raw)
        assert load_world(tmp_path / name).valve.type == "wheel", name
    (tmp_path / "latin1").write_bytes("name: caf\xe9\n".encode("latin-1"))
    with pytest.raises(ConfigError, match=r"latin1:1:10: not UTF-8 text \(byte 0xe9\)"):
        load_world(tmp_path / "latin1")
    (tmp_path / "nobom16").write_bytes(text.encode("utf-16-le"))
    with pytest.raises(ConfigError, match="contains NUL characters: a binary file, or UTF-16/32 text without"):
        load_world(tmp_path / "nobom16")
    (tmp_path / "elf").write_bytes(b"\x7fELF\x02\x01\x01" + bytes(range(256)))
    with pytest.raises(ConfigError, match=r"elf:\d+:\d+: not UTF-8 text"):
        load_world(tmp_path / "elf")


def test_more_than_one_document_is_refused():
    (p,) = world_problems_of("seed: 1\n---\nseed: 2\n")
    assert p.startswith("w.yaml:2:1: not valid YAML: more than one document (---) in the file; expected one"), p


def test_a_very_long_line_is_answered():
    (p,) = world_problems_of("name: " + "x" * 600_000 + "\n")
    assert p.startswith("w.yaml:1:7: name: string should have at most 200 characters")
    assert "a string of 600000 characters" in p and len(p) < 400


# --- accepted though wrong --------------------------------------------------------------------


def test_validate_names_the_missions_world_line_for_a_missing_world(tmp_path, capsys):
    m = tmp_path / "m.yaml"
    m.write_text(mission(world="worlds/nowhere.yaml"))
    code, out = validate(m, capsys)
    assert code == 2
    assert (
        f"{m}:3:8: world: the world file 'worlds/nowhere.yaml' does not exist (looked for "
        f"{tmp_path / 'worlds/nowhere.yaml'})" in out
    )
    out_dir = tmp_path / "never"
    assert main(["run", str(m), "--out", str(out_dir)]) == 2
    assert f"{m}:3:8: world:" in capsys.readouterr().err and not out_dir.exists()


def test_validate_reports_the_world_files_own_problems(tmp_path, capsys):
    (tmp_path / "w.yaml").write_text("valve: {position: [1.6, 0, .nan]}\nlighting: {scale: 1e6}\n")
    m = tmp_path / "m.yaml"
    m.write_text(mission(world="w.yaml", tick_hz="500"))
    code, out = validate(m, capsys)
    assert code == 2
    assert f"{m}:3:8: world: the world file {tmp_path / 'w.yaml'} has 2 problems:" in out
    assert f"{tmp_path / 'w.yaml'}:1:28: valve.position.2: expected a finite number" in out
    assert f"{tmp_path / 'w.yaml'}:2:19: lighting.scale:" in out
    assert f"{m}:4:10: tick_hz:" in out  # the mission's own problems in the same pass


def test_validate_accepts_a_good_world_and_says_which(tmp_path, capsys):
    m = tmp_path / "m.yaml"
    m.write_text(mission(world=str(WHEEL_WORLD)))
    code, out = validate(m, capsys)
    assert code == 0 and f"world: {WHEEL_WORLD}, valid" in out


def test_nan_and_inf_anywhere_in_a_world_are_refused():
    for text, key in (
        ("valve: {position: [.nan, 0, 1]}", "valve.position.0"),
        ("robot: {start: {x: .inf}}", "robot.start.x"),
        ("robot: {start: {yaw_deg: -.inf}}", "robot.start.yaw_deg"),
        ("distractors: [{kind: ball, position: [1.5, 1, .NaN]}]", "distractors.0.position.2"),
        ("sensors: {color_noise: .nan}", "sensors.color_noise"),
        ("valve: {radius_m: 1e999}", "valve.radius_m"),
    ):
        (p,) = world_problems_of(text)
        assert f": {key}: expected a finite number (not nan or inf)" in p, p


def test_nan_in_a_mission_is_refused(registry):
    (p,) = mission_problems(mission(tick_hz=".nan"), registry)
    assert p.startswith("m.yaml:3:10: tick_hz:") and "finite" in p
    (p,) = mission_problems(mission(parameters="{d: {type: float, value: 1, max: .inf}}"), registry)
    assert "parameters.d.max: expected a finite number" in p


@pytest.mark.parametrize(
    "text, what",
    [
        ("valve: {position: [0.15, 0.0, 1.0]}", "valve.position: the valve's stem overlaps"),
        ("valve: {position: [0.4, 0.0, 1.0], yaw_deg: 0}", "valve.position: the valve's wall overlaps"),
        ("valve: {position: [1.0, 0.6, 1.0], yaw_deg: 90}", "valve.position: the valve's wall overlaps"),
        (
            "valve: {position: [0.45, 0.0, 1.0], yaw_deg: 0, mount: stand}",
            "valve.position: the valve stand's foot overlaps",
        ),
        (
            "distractors: [{kind: box, position: [0.25, 0.0, 0.5], size_m: [0.2, 0.2, 0.2]}]",
            "distractors.0.position: the box overlaps",
        ),
        (
            "distractors: [{kind: pipe, position: [0.2, 1.0, 0.9], length_m: 2.5}]",
            "distractors.0.position: the pipe overlaps",
        ),
        ("robot: {start: {x: 1.45, y: 0.1}}", "valve.position: the valve's stem overlaps"),
        (
            "robot: {start: {yaw_deg: 90}}\ndistractors: [{kind: ball, position: [0.0, 0.3, 1.0]}]",
            "distractors.0.position: the ball overlaps the robot at its start",
        ),
    ],
)
def test_nothing_inside_the_robot_at_its_start(text, what):
    (p,) = world_problems_of(text)
    assert what in p and "nothing may come inside its body x -0.16 to 0.22 m, y -0.43 to 0.43 m" in p, p
    assert "or its legs x -0.1 to 0.17 m, y -0.19 to 0.19 m, 0 to 0.55 m high" in p


def test_the_start_volume_holds_the_standing_robot_and_what_passes_does_not_touch_it():
    """The boxes are measured on the model; worlds placed just clear of them have no contact at the start."""
    close = [  # each just outside the robot by the check, on every side
        "valve: {position: [0.45, 0.0, 1.0], yaw_deg: 0}",
        "valve: {position: [0.28, 0.0, 1.0], yaw_deg: 180, type: lever, mount: stand}",
        "valve: {position: [0.0, 0.67, 1.0], yaw_deg: 90}",
        "valve: null\ndistractors: [{kind: box, position: [-0.27, 0.0, 0.5], size_m: [0.2, 0.2, 0.2]},"
        " {kind: ball, position: [0.0, -0.55, 1.0], radius_m: 0.1},"
        " {kind: pipe, position: [0.27, 0.0, 0.9], length_m: 2.5, radius_m: 0.04},"
        " {kind: ring, position: [-0.3, 0.5, 1.0], radius_m: 0.1},"
        " {kind: disk, position: [0.3, -0.4, 0.4], radius_m: 0.1}]",
        "robot: {start: {yaw_deg: 90}}\nvalve: null\ndistractors: [{kind: box, position: [0.0, 0.34, 0.8]},"
        " {kind: ball, position: [0.5, 0.0, 1.0], radius_m: 0.05}]",
        # the skill tests' starts: in front of a wheel, and beside a lever on a stand
        "valve: {position: [1.6, 0.0, 1.02], yaw_deg: 180}\nrobot: {start: {x: 1.1, y: 0.0}}",
        "valve: {type: lever, position: [1.5, 0.1, 1.0], yaw_deg: 180, mount: stand}\n"
        "robot: {start: {x: 1.05, y: 0.15}}",
    ]
    for text in close:
        world = world_from_text(text)
        scene = build_scene(world)
        model, data = scene.model, mujoco.MjData(scene.model)
        scene.reset(data)
        mujoco.mj_forward(model, data)
        robot = {
            b
            for b in range(model.nbody)
            if model.body_rootid[b] != 0
            and not mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b).startswith(("valve", "distractor"))
        }
        start = world.robot.start
        yaw = np.radians(start.yaw_deg)
        to_robot = np.array([[np.cos(yaw), np.sin(yaw)], [-np.sin(yaw), np.cos(yaw)]])
        for g in range(model.ngeom):
            if model.geom_bodyid[g] not in robot:
                continue
            rot = to_robot @ data.geom_xmat[g].reshape(3, 3)[:2]
            centre = to_robot @ (data.geom_xpos[g][:2] - [start.x, start.y]) + rot @ model.geom_aabb[g][:3]
            half = np.abs(rot) @ model.geom_aabb[g][3:]
            z = data.geom_xpos[g][2] + data.geom_xmat[g].reshape(3, 3)[2] @ model.geom_aabb[g][:3]
            z_half = np.abs(data.geom_xmat[g].reshape(3, 3)[2]) @ model.geom_aabb[g][3:]
            band = sc.LEGS if z - z_half < sc.LEGS.z[1] else sc.BODY
            assert z + z_half <= sc.BODY.z[1]
            name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.geom_bodyid[g])
            assert band.x[0] <= centre[0] - half[0] and centre[0] + half[0] <= band.x[1], (name, centre, half)
            assert band.y[0] <= centre[1] - half[1] and centre[1] + half[1] <= band.y[1], (name, centre, half)
        for i in range(data.ncon):
            bodies = {model.geom_bodyid[data.contact[i].geom1], model.geom_bodyid[data.contact[i].geom2]}
            assert not (bodies & robot and bodies - robot - {0}), f"{text}: the robot touches the world at its start"


def test_the_valve_must_be_within_reach_and_everything_on_the_floor():
    (p,) = world_problems_of("valve: {position: [5.5, 1.0, 1.0]}")
    assert "the valve is 5.59 m from the robot's start; it must be within 5.0 m" in p
    (p,) = world_problems_of("valve: {position: [1.6, 0.0, 2.0]}")
    assert "valve.position: the valve's height z 2 m is outside 0.5 to 1.6 m" in p
    (p,) = world_problems_of("robot: {start: {x: -20}}")
    assert "robot.start.x: input should be greater than or equal to -8" in p
    (p,) = world_problems_of("distractors: [{kind: ball, position: [1.5, 1, -0.5]}]")
    assert "z -0.5 m is outside 0 to 3 m (the floor is at z = 0)" in p
    (p,) = world_problems_of("distractors: [{kind: box, position: [1.5, 1, 1], size_m: [0.2, 0, 0.2]}]")
    assert "distractors.0.size_m.1: input should be greater than or equal to 0.01" in p


def test_silent_boards_must_exist_once():
    ps = world_problems_of("bus: {silent_boards: [0x03, 0x03, 0x10]}")
    assert any("bus.silent_boards.1: board 0x03 is listed twice" in p for p in ps)
    assert any("bus.silent_boards.2: no board 0x10; the boards are 0x00-0x0B, 0x20-0x25, 0x30-0x36" in p for p in ps)


def test_an_empty_world_path_and_a_bad_inline_world(registry):
    (p,) = mission_problems(mission(world='""'), registry)
    assert p == "m.yaml:3:8: world: expected a world file path or an inline world mapping, got an empty path"
    ps = mission_problems(mission(world="{valve: {type: gate}, lighting: {scale: 9}}"), registry)
    assert "m.yaml:3:23: world.valve.type: expected one of 'wheel' or 'lever' (got 'gate')" in ps
    assert any(p.startswith("m.yaml:3:48: world.lighting.scale:") for p in ps)


def test_world_paths_a_system_cannot_hold(registry):
    (p,) = mission_problems(mission(world='"a\\0b"'), registry)
    assert p == "m.yaml:3:8: world: a world file path has no control characters, got 'a\\x00b'"
    (p,) = mission_problems(mission(world="x" * 5000), registry)
    assert "does not exist" in p and "(a string of 5000 characters, cut)" in p and len(p) < 400
    with pytest.raises(ConfigError, match="cannot read: embedded null byte"):
        read_yaml("a\0b")


def test_nodes_named_by_position_do_not_collide(registry):
    m = mission_from_text(mission(tree="{sequence: {children: [{action: succeed}, {action: succeed}]}}"), registry)
    assert [c.name for c in m.root.children] == ["succeed@3", "succeed@3:58"]


def test_schema_version_is_the_integer_one(registry):
    for bad in ("true", "1.0", "'1'", "2"):
        (p,) = mission_problems(mission(schema_version=bad), registry)
        assert p.startswith("m.yaml:1:17: schema_version: expected 1 (the only schema version)"), p


def test_wrong_types_in_every_part_of_a_mission(registry):
    cases = [
        ({"name": "''"}, "name: expected the mission's name"),
        ({"description": "[a]"}, "description: expected text"),
        ({"parameters": "5"}, "parameters: expected a mapping"),
        ({"parameters": "{x: {type: float, value: 1, unit: parsecs}}"}, "parameters.x.unit: expected one of s, ms"),
        ({"parameters": "{x: {type: float, value: 1, unit: []}}"}, "parameters.x.unit: expected one of s, ms"),
        ({"parameters": "{x: {type: choice, value: a, choices: 3}}"}, "parameters.x.choices: a choice parameter needs"),
        ({"parameters": "{x: {type: bool, value: true, min: 0}}"}, "parameters.x.min: only float and int parameters"),
        ({"parameters": "{1x: {type: int, value: 1}}"}, "a parameter's name is letters, digits and _"),
        (
            {"blackboard": "{k: {type: number, initial: yes}}"},
            "blackboard.k.initial: expected a finite number, got True",
        ),
        (
            {"blackboard": "{k: {type: valve_estimate, initial: 3}}"},
            "blackboard.k.initial: a valve_estimate key starts",
        ),
        ({"blackboard": "[1]"}, "blackboard: expected a mapping"),
        ({"tree": "{sequence: {children: [{action: succeed}], memory: maybe}}"}, "memory: expected true or false"),
        ({"tree": "{retry: {attempts: -1, child: {action: succeed}}}"}, "attempts: -1 is below the minimum 1"),
        ({"tree": "{action: {wait: , params: {duration: -3 s}}}"}, "duration: -3 s is below the minimum 0"),
    ]
    for top, expected in cases:
        ps = mission_problems(mission(**top), registry)
        assert any(expected in p for p in ps), (top, ps)


# --- unclear messages ---------------------------------------------------------------------------


def test_min_above_max_is_one_clear_problem(registry):
    text = mission(
        parameters="{turn: {type: float, unit: deg, value: 360, min: 720, max: 10}}",
        tree="{action: {wait: , params: {duration: $turn}}}",
    )
    assert mission_problems(text, registry) == ["m.yaml:3:62: parameters.turn.min: min 720 is above max 10"]


def test_yaml_1_2_floats_are_numbers(registry):
    w = world_from_text("valve: {resistance_n: 1.0e1, radius_m: 1.5e-1}\nlighting: {scale: 1e0}\n")
    assert (w.valve.resistance_n, w.valve.radius_m, w.lighting.scale) == (10.0, 0.15, 1.0)
    m = mission_from_text(mission(tick_hz="1e1", budget="6.0e1"), registry)
    assert (m.tick_hz, m.budget_s) == (10.0, 60.0)
    assert world_from_text("name: 1e6x\n").name == "1e6x"


def test_a_huge_value_is_cut_with_its_size(registry):
    text = "distractors:\n" + "".join(f"  - {{kind: ball, position: [{1 + i % 5}, 2, 1]}}\n" for i in range(100))
    (p,) = world_problems_of(text)
    assert "list should have at most 16 items" in p and "(a list of 100 items" in p and len(p) < 400
    (p,) = mission_problems(mission(name="[" + ", ".join(["spam"] * 2000) + "]"), registry)
    assert "a list of 2000 items" in p and len(p) < 400
    (p,) = mission_problems(mission(tree="{action: {wait: , params: {duration: " + "9" * 5000 + " s}}}"), registry)
    assert "a string of 5002 characters" in p and len(p) < 400


def test_many_problems_are_all_kept_but_the_message_lists_fifty():
    text = "distractors:\n" + "".join(f"  - {{kind: cone{i}}}\n" for i in range(16))
    text += "sensors: {" + ", ".join(f"x{i}: 1" for i in range(60)) + "}\n"
    with pytest.raises(ConfigError) as err:
        world_from_text(text, "w.yaml")
    assert len(err.value.problems) == 76
    assert str(err.value).count("\n") == 51 and str(err.value).endswith("... and 26 more")


def test_world_show_refuses_a_nan_valve(tmp_path, capsys):
    bad = tmp_path / "nan.yaml"
    bad.write_text("valve: {position: [.nan, 0.0, 1.0]}\n")
    assert main(["world", "show", str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}:1:20: valve.position.0: expected a finite number" in err and "Traceback" not in err


def test_random_worlds_pass_the_new_checks():
    from sim_worlds.random_world import random_world

    for seed in range(300):
        assert isinstance(random_world(seed), World)
