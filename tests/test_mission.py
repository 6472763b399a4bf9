"""Mission files: every kind of mistake named with file:line:col in one pass, and the trees they build."""

from __future__ import annotations

import re

import pytest
from py_trees.common import Status

from executive import builtin_leaves
from executive.mission import mission_from_text
from executive.registry import LeafSpec, Registry
from skills.params import Param
from executive.tree import BuildContext, build_tree
from lowlevel.config_files import ConfigError


@pytest.fixture
def registry() -> Registry:
    r = Registry()
    builtin_leaves.register(r)
    r.register(
        LeafSpec(
            "detect",
            "skill",
            "writes an estimate",
            lambda n, p, c: builtin_leaves.Fixed(n, Status.SUCCESS),
            params=(Param("timeout", "float", "budget", unit="s", min=1, max=600, default=30.0),),
            writes=(("valve_estimate", "valve_estimate"),),
        )
    )
    r.register(
        LeafSpec(
            "use",
            "skill",
            "reads the estimate",
            lambda n, p, c: builtin_leaves.Fixed(n, Status.SUCCESS),
            params=(Param("angle", "float", "how far", unit="deg", min=0, max=720),),
            reads=(("valve_estimate", "valve_estimate"),),
        )
    )
    return r


GOOD = """\
schema_version: 1
name: demo
tick_hz: 20
budget: 5 min
parameters:
  turn: {type: float, unit: deg, value: 360, min: 0, max: 720}
blackboard:
  valve_estimate: {type: valve_estimate}
tree:
  sequence:
    name: main
    children:
      - skill: {detect: , params: {timeout: 45 s}}
      - retry:
          attempts: 2
          child: {skill: {use: , params: {angle: $turn}}}
"""


def problems(text: str, registry: Registry) -> list[str]:
    with pytest.raises(ConfigError) as err:
        mission_from_text(text, registry, "m.yaml")
    return err.value.problems


def test_a_good_mission_loads_with_converted_values(registry):
    m = mission_from_text(GOOD, registry, "m.yaml")
    assert m.name == "demo" and m.tick_hz == 20 and m.budget_s == 300
    detect, retry = m.root.children
    assert detect.params["timeout"] == 45.0
    assert retry.options["attempts"] == 2
    assert retry.children[0].params["angle"] == pytest.approx(360.0)


def test_unknown_node_type_is_named_with_its_position(registry):
    (p,) = problems(GOOD.replace("retry:", "retrry:"), registry)
    assert re.match(r"m\.yaml:14:9: tree\.sequence\.children\.1\.retrry: unknown node type 'retrry'", p)


def test_unknown_and_missing_parameters(registry):
    ps = problems(GOOD.replace("params: {angle: $turn}", "params: {angel: 90}"), registry)
    assert any("angel: unknown parameter for use; its parameters: angle" in p for p in ps)
    assert any("use needs parameter 'angle'" in p for p in ps)


def test_wrong_type_wrong_unit_and_out_of_range(registry):
    ps = problems(GOOD.replace("timeout: 45 s", "timeout: 45 m").replace("value: 360", "value: 900"), registry)
    assert any("'45 m' is a length, expected a time" in p for p in ps)
    assert any("parameters.turn.value" in p and "above the maximum 720" in p for p in ps)
    ps = problems(GOOD.replace("attempts: 2", "attempts: two"), registry)
    assert any("attempts" in p and "expected an integer" in p for p in ps)


def test_reading_a_blackboard_key_before_anything_writes_it(registry):
    swapped = GOOD.replace("      - skill: {detect: , params: {timeout: 45 s}}\n", "")
    swapped = swapped.replace(
        "          child: {skill: {use: , params: {angle: $turn}}}\n",
        "          child: {skill: {use: , params: {angle: $turn}}}\n"
        "      - skill: {detect: , params: {timeout: 45 s}}\n",
    )
    (p,) = problems(swapped, registry)
    assert "reads blackboard key 'valve_estimate' before anything writes it" in p


def test_undeclared_blackboard_key(registry):
    ps = problems(GOOD.replace("  valve_estimate: {type: valve_estimate}\n", "  other: {type: number}\n"), registry)
    assert len(ps) == 2  # the writer and the reader, each at its own line
    assert all("'valve_estimate'" in p and "does not declare" in p for p in ps)


def test_every_problem_in_one_pass(registry):
    bad = GOOD.replace("schema_version: 1", "schema_version: 2").replace("tick_hz: 20", "tick_hz: 500")
    bad = bad.replace("retry:", "retrry:") + "extra: 1\n"
    ps = problems(bad, registry)
    assert len(ps) == 4
    assert all(re.match(r"m\.yaml:\d+:\d+: ", p) for p in ps)


def test_bad_yaml_and_unsafe_tags_are_refused(registry):
    (p,) = problems("tree: [unclosed\n", registry)
    assert "not valid YAML" in p
    (p,) = problems("tree: !!python/object/apply:os.system ['true']\n", registry)
    assert "not valid YAML" in p


def test_unknown_leaf_lists_the_registered_ones(registry):
    ps = problems(GOOD.replace("detect: ,", "teleport: ,"), registry)
    assert any("unknown skill 'teleport'; registered skills: detect, use" in p for p in ps)


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def run(text: str, registry: Registry, ticks: int = 100, dt: float = 0.1) -> tuple[Status, float]:
    clock = Clock()
    tree = build_tree(mission_from_text(text, registry, "m.yaml"), registry, BuildContext(clock))
    for _ in range(ticks):
        tree.tick_once()
        if tree.status is not Status.RUNNING:
            break
        clock.t += dt
    return tree.status, clock.t


def wrap(tree: str) -> str:
    return "schema_version: 1\nname: t\ntree:\n" + "\n".join("  " + line for line in tree.splitlines()) + "\n"


def test_composites_and_decorators_behave_as_py_trees_does(registry):
    assert run(wrap("sequence: {children: [{action: succeed}, {action: fail}]}"), registry)[0] is Status.FAILURE
    assert run(wrap("selector: {children: [{action: fail}, {action: succeed}]}"), registry)[0] is Status.SUCCESS
    one = "parallel: {policy: one, children: [{action: {wait: , params: {duration: 5 s}}}, {action: succeed}]}"
    status, t = run(wrap(one), registry)
    assert status is Status.SUCCESS and t < 0.05  # the first success ends it, the wait is halted
    assert (
        run(wrap("parallel: {policy: all, children: [{action: succeed}, {action: fail}]}"), registry)[0]
        is Status.FAILURE
    )
    assert run(wrap("inverter: {child: {action: fail}}"), registry)[0] is Status.SUCCESS
    assert run(wrap("retry: {attempts: 3, child: {action: fail}}"), registry)[0] is Status.FAILURE
    status, t = run(wrap("repeat: {count: 3, child: {action: {wait: , params: {duration: 1 s}}}}"), registry)
    assert status is Status.SUCCESS and t == pytest.approx(3.0, abs=0.35)
    assert (
        run(
            wrap("guard: {condition: {condition: {is: , params: {value: false}}}, child: {action: succeed}}"), registry
        )[0]
        is Status.FAILURE
    )


def test_timeouts_and_budgets_run_on_the_missions_clock(registry):
    status, t = run(wrap("timeout: {duration: 2 s, child: {action: {wait: , params: {duration: 10 s}}}}"), registry)
    assert status is Status.FAILURE and t == pytest.approx(2.0, abs=0.15)
    status, t = run(wrap("action: {wait: , params: {duration: 10 s}, budget: 500 ms}"), registry)
    assert status is Status.FAILURE and t == pytest.approx(0.5, abs=0.15)


def test_shipped_missions_validate_and_a_bad_one_exits_2(tmp_path, capsys):
    from pathlib import Path

    from executive.cli import main

    repo = Path(__file__).resolve().parents[1]
    for path in (repo / "missions").glob("*.yaml"):
        assert main(["validate", str(path)]) == 0, capsys.readouterr().err
    bad = tmp_path / "bad.yaml"
    bad.write_text((repo / "missions" / "wait_and_look.yaml").read_text().replace("500 ms", "500 m"))
    assert main(["validate", str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}:21:" in err and "is a length, expected a time" in err and "Traceback" not in err
