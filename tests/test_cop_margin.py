"""result.json's least centre-of-pressure margin and force-limit cycles per skill: the referee's
series cut by the executive's history of which skill ran when."""

from __future__ import annotations

import json
from pathlib import Path

import mujoco
import numpy as np
import pytest

from executive.mission import mission_from_text
from executive.mission_run import RunOptions, run_mission
from executive.run_cli import resolve_world
from executive.validate_cli import default_registry
from sim_worlds.physics import Physics
from sim_worlds.referee import Referee
from sim_worlds.scene import build_scene
from sim_worlds.world_file import world_from_text
from supervisor.robot_model import convex_hull

REPO = Path(__file__).resolve().parents[1]

MISSION = f"""\
schema_version: 1
name: stand_then_home
world: {REPO}/sim_worlds/worlds/valve_wheel.yaml
tick_hz: 20
budget: 1 min
tree:
  sequence:
    name: main
    children:
      - action: {{wait: , name: stand, params: {{duration: 1 s}}}}
      - skill: {{home: , name: go_home}}
"""


def test_the_result_gives_the_least_cop_margin_of_each_skill_that_ran(tmp_path):
    registry = default_registry()
    mission = mission_from_text(MISSION, registry)
    world, source = resolve_world(mission, None, None)
    run_mission(mission, registry, world, source, RunOptions(tmp_path))
    result = json.loads((tmp_path / "result.json").read_text())
    assert result["outcome"] == "success", result["reason"]
    referee = result["referee"]
    by_skill = referee["min_cop_margin_by_skill_m"]
    assert set(by_skill) == {"home"}  # skills only: the wait is an action
    # standing still at home: the centre of pressure well inside the soles, and no lower than the
    # run's least (which also covers the wait and the hold after the mission)
    assert referee["min_cop_margin_m"] <= by_skill["home"] and by_skill["home"] > 0.03
    assert referee["torque_limit_cycles_by_skill"] == {"home": 0}


def test_the_referee_counts_force_limit_cycles_in_a_window():
    """An arm actuator driven far from where the arm is saturates: the cycles are counted in the
    window they fell in, and only there."""
    physics = Physics(build_scene(world_from_text("valve: null\n")))
    m, d = physics.model, physics.data
    referee = Referee(physics)
    rsp = m.actuator("RSP").id
    for k in range(30):
        d.ctrl[rsp] = -2.5 if 10 <= k < 20 else d.qpos[m.jnt_qposadr[m.joint("RSP").id]]
        mujoco.mj_step(m, d)
        referee.step(0.001 * k)
    saturated = referee.torque_limit_cycles
    assert saturated >= 5 and referee.torque_limit_actuators.get("RSP") == saturated
    assert referee.torque_limit_cycles_between(0.010, 0.029) == saturated
    assert referee.torque_limit_cycles_between(0.0, 0.0095) == 0
    assert referee.torque_limit_cycles_between(0.0, 0.029) == saturated


def _every_sole_corner(m: mujoco.MjModel, d: mujoco.MjData) -> np.ndarray:
    """Every bottom corner of every sole box, world x-y: the support polygon's definition, point by point."""
    pts = []
    for foot in ("rightFoot", "leftFoot"):
        for g in range(m.ngeom):
            if m.geom_bodyid[g] != m.body(foot).id or m.geom_type[g] != mujoco.mjtGeom.mjGEOM_BOX:
                continue
            rot = d.geom_xmat[g].reshape(3, 3)
            for sx in (-1, 1):
                for sy in (-1, 1):
                    pts.append((d.geom_xpos[g] + rot @ (m.geom_size[g] * [sx, sy, -1.0]))[:2])
    return np.array(pts)


@pytest.mark.parametrize("ankle_roll", [0.0, 0.04, -0.04])
def test_the_referees_support_polygon_is_the_hull_of_every_sole_corner(ankle_roll):
    """The referee hulls only the corners of each sole's outline: the polygon must be the one every
    corner of both soles makes, flat on the floor or rolled on an edge."""
    physics = Physics(build_scene(world_from_text("valve: null\n")))
    m, d = physics.model, physics.data
    d.qpos[m.jnt_qposadr[m.joint("RAR").id]] += ankle_roll
    mujoco.mj_forward(m, d)
    referee = Referee(physics)
    referee.step(0.0)
    polygon = referee.latest.support_polygon
    assert polygon is not None
    expected = convex_hull(_every_sole_corner(m, d))
    assert polygon.shape == expected.shape and np.allclose(polygon, expected, atol=1e-12), (polygon, expected)
