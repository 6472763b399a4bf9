"""The lever task on random worlds it was not tuned on, at skill level, as valve_lever.yaml runs it:
find_valve, approach (placement lever), push_lever, in the world of a training seed (below 1000).

approach chooses its stance with push_lever's own planner; these runs check the two agree where it
matters: the pelvis ends where the push was planned from, push_lever plans from there with its own
closer look, and the push reaches the stop with nothing refused by the supervisor.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_worlds.random_world import random_world
from skills.approach import Approach
from skills.find_valve import FindValve
from skills.push_lever import PushLever

#: The pelvis may end this far from the stance planned for: approach's position tolerance (3 cm)
#: and the lever's estimate from close up (sigma under 1 cm).
STANCE_SLACK_M = 0.04


def planned_pelvis(seed: int, standoff_m: float, lateral_m: float, grip_fraction: float = 0.7) -> np.ndarray:
    """Where approach's lever stance puts the pelvis (world, x y) for the world's true lever: out of
    the face by the standoff, beside the grip point towards the pivot by the lateral offset."""
    v = random_world(seed).valve
    yaw = math.radians(v.yaw_deg)
    normal, along = np.array([math.cos(yaw), math.sin(yaw)]), np.array([-math.sin(yaw), math.cos(yaw)])
    return np.asarray(v.position[:2]) + standoff_m * normal + (grip_fraction * v.handle_length_m - lateral_m) * along


@pytest.mark.slow  # a walk of 1.5-2.5 m and a whole push: 10-20 min of wall time on a loaded 2-core machine
@pytest.mark.parametrize(
    "seed",
    [
        1,  # high (1.20 m), 2.4 m away: its stance was planned mid-walk
        4,  # low (0.84 m): the way back brought the hip into the fingers
    ],
)
def test_the_lever_is_pushed_home_from_the_stance_approach_chose(skill_sim, seed):
    assert random_world(seed).valve.type == "lever"
    sim = skill_sim(seed=seed)
    find = sim.run(FindValve(sim.ctx, {}), timeout_s=30)
    assert find.succeeded, find.reason
    walk = sim.run(Approach(sim.ctx, {"placement": "lever"}), timeout_s=180)
    assert walk.succeeded, walk.reason
    pelvis = sim.session.physics.data.body("Body_Hip").xpos[:2]
    planned = planned_pelvis(seed, walk.figures["lever_standoff_m"], walk.figures["lever_lateral_m"])
    off = float(np.linalg.norm(pelvis - planned))
    if sim.ctx.perception.estimate(sim.now_s) is None:
        # as the mission's lever_in_view: close up a high lever can be above the head's view
        again = sim.run(FindValve(sim.ctx, {}), timeout_s=60)
        assert again.succeeded, again.reason
    push = sim.run(PushLever(sim.ctx, {"angle": "90 deg"}), timeout_s=120)
    truth = sim.truth.valve_angle_deg()
    print(
        f"\nseed {seed}: stance {walk.figures}, pelvis {1000 * off:.0f} mm from the planned one; "
        f"push: {push.reason}; truth {truth:.1f} deg; {push.figures}"
    )
    assert off < STANCE_SLACK_M, (pelvis, planned, walk.figures)
    assert push.succeeded, (push.reason, truth)
    assert truth >= 88.0, (truth, push.figures)
    assert push.refusals == [], push.refusals
    assert not push.fell
