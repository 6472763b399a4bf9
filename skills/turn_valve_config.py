"""turn_valve's parameters and the constants its cycle runs by: what the skill is tuned with, not how it
runs. It computes nothing and imports no skill.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from skills.params import param

ARC_STEP_RAD = math.radians(3.0)  # IK points along the arc
#: Goal keys (all optional): the blackboard's valve, and grasp's output when the rim is held already.
GOAL_KEYS = ("valve", "grasp")
HELD_KEYS = ("centre", "normal", "radius_m", "rim_angle_deg")
#: Back-offs tried after letting go, as shares of regrasp_standoff: as far as the arm reaches from
#: where the turn left it (at the end of a long arc the elbow is near its range).
BACKOFF_SHARES = (1.0, 0.6, 0.3)
#: A stiff wheel holds still until the arm's compliance has built up its resistance torque (60 N on
#: the rim: about 9 deg of the planned arc lost); an arc shorter than this that left the hand where
#: it was is pushed again, this much longer, before the wheel counts as stuck.
SHORT_ARC_RAD = math.radians(20.0)
PUSH_MORE_RAD = math.radians(10.0)
#: After a slip the regrasp closes the fingers this much further (as a share of closed), up to closed.
GRIP_STEP = 0.3


@dataclass(frozen=True)
class TurnValveParams:
    angle: float = param(
        360.0, "how far to turn, counter-clockwise as seen from the front", unit="deg", min=1.0, max=1080.0
    )
    step: float = param(
        80.0, "the most one grasp turns the wheel (the arm may stop it sooner)", unit="deg", min=10.0, max=150.0
    )
    grasp_angle: float = param(
        -45.0, "rim angle each grasp aims for, moved to clear the spokes (see grasp)", unit="deg", min=-120.0, max=60.0
    )
    turn_rate: float = param(20.0, "the hand's angular speed along the rim", unit="deg/s", min=2.0, max=90.0)
    tolerance: float = param(
        2.0,
        "turned when the angle read at rest is within this of the requested angle "
        "(the reading at rest is good to a degree or two; short by more, another cycle "
        "turns the rest)",
        unit="deg",
        min=0.5,
        max=30.0,
    )
    slip_ratio: float = param(
        0.5, "slip: the wheel turned less than this share of the hand's travel", unit="1", min=0.05, max=0.95
    )
    max_cycles: int = param(10, "grasp-turn-release cycles before giving up", min=1, max=30)
    regrasp_standoff: float = param(0.07, "pre-grasp stand-off for the regrasps", unit="m", min=0.03, max=0.3)
    rest_detections: int = param(
        3,
        "fresh, agreeing detections perception must fuse with the hand at rest "
        "(the fingers open on the rim) before the angle is read at rest",
        min=1,
        max=20,
    )
    rest_timeout: float = param(
        3.0, "longest wait for that reading; without it the hand's travel counts", unit="s", min=0.5, max=30.0
    )
    finger_force_scale: float = param(
        1.0,
        "the fingers' target while turning, as a share of closed: below 1 the "
        "finger drive holds them part-open on the rim, a loose grip (for testing "
        "slip); each slip's regrasp closes them 0.3 further",
        unit="1",
        min=0.3,
        max=1.0,
    )
