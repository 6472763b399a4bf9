"""release after real turns, on the lock-step stack: wheels of different sizes, heights and face
yaws, turned over two grasps (the arm wound up), then released. The hand gets home with no refusal
from the supervisor, the referee sees no self-contact (hands included) and no actuator at its force
limit while it does, and letting go does not drag the wheel."""

from __future__ import annotations

import pytest

from executive.sim_session import CONTROL_PERIOD_S
from sim_worlds.lockstep import ORDER_OBSERVER
from sim_worlds.referee import Referee
from skills.release import Release
from skills.turn_valve import TurnValve

#: The robot stands where approach would put it, its pelvis 0.5 m from the wheel's centre.
WHEEL = """
name: release_after_turn
valve: {{type: wheel, position: [1.6, {y}, {z}], yaw_deg: {yaw}, radius_m: {r}, resistance_n: 7}}
robot: {{start: {{x: 1.1, y: 0.0, yaw_deg: 0.0}}}}
"""
#: (radius m, centre height m, face yaw deg, lateral m) across random_world's ranges.
PLACEMENTS = [(0.12, 1.15, -165.0, 0.03), (0.17, 0.95, 165.0, -0.03), (0.15, 1.02, 180.0, 0.0)]


@pytest.mark.slow  # minutes of wall time each (a turn of two grasps, then the release)
@pytest.mark.parametrize("radius, height, yaw, lateral", PLACEMENTS)
def test_after_a_turn_release_gets_home_untouched(skill_sim, radius, height, yaw, lateral):
    sim = skill_sim(text=WHEEL.format(r=radius, z=height, yaw=yaw, y=lateral))
    turn = sim.run(TurnValve(sim.ctx, {"angle": "150 deg"}), timeout_s=90)
    assert turn.succeeded, turn.reason
    before = sim.truth.valve_angle_deg()
    referee = Referee(sim.session.physics)
    sim.session.runner.add(referee, CONTROL_PERIOD_S, ORDER_OBSERVER)
    rel = sim.run(Release(sim.ctx), timeout_s=40)
    sim.session.runner.remove(referee)
    print(f"release: {rel.reason}; figures {rel.figures}; referee {referee.figures()}")
    assert rel.succeeded, rel.reason
    assert not rel.refusals, rel.refusals
    assert rel.figures["safe_posture_error_deg"] < 3.0
    figures = referee.figures()
    assert figures["self_collision_cycles"] == 0, figures
    assert figures["torque_limit_cycles"] == 0, figures
    assert abs(sim.truth.valve_angle_deg() - before) < 3.0  # letting go did not drag the wheel
