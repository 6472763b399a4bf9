"""push_lever's parameters and the constants its phases run by: what the skill is tuned with, not how it runs.

`PushLeverParams` are the mission-settable parameters (approach plans a lever stance with them too);
the module constants are the rules of the phases (where the head looks, when a posture counts as
reached, what counts as contact, a stall, the stop). It computes nothing and imports no skill.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from skills.params import param

#: Where the head looks for the lever: down and to the right, where a lever within the right hand's
#: reach is (a level gaze sees over it, and its handle runs out of a straight-ahead image).
#: A high lever is above that view: the head then looks less far down, in turn (yaw, pitch).
LOOK_GAZES: tuple[tuple[float, float], ...] = tuple(
    (math.radians(y), math.radians(p)) for y, p in ((-26.0, 26.0), (-26.0, 10.0), (-20.0, 0.0))
)
LOOK_DWELL_S = 1.5  # how long each gaze is held for perception to confirm a lever
#: hubo-state's fz for a press on the hand along +palm z, as the wrist FT reports it (the sign of
#: the simulated sensor, sim_worlds/sensors.py, the same as the real Hubo's).
FZ_SIGN = 1.0
LOOK_TIMEOUT_S = LOOK_DWELL_S * len(LOOK_GAZES)  # no lever in any gaze: fail with nothing moved
LIMIT_MARGIN_RAD = 1e-3  # IK targets are kept this far inside the joint limits
#: In the descent, a lever seen turning this much means the hand is on it, whatever the wrist reads
#: (a lever easier to turn than `contact_force` yields before the force builds up).
CONTACT_TURN_RAD = math.radians(3.0)
#: The descent stops this far (m) below the handle's perceived top if neither cue came. A lever that
#: light yields under the hand at 1-2 N, inside the wrist FT's noise, while the arm hides it from
#: the head; so the hand holds still there up to CONFIRM_S for perception to look again: turned, the
#: hand is on it and pushes; seen unturned, the hand missed it; not seen, the skill gives up.
DESCEND_DEPTH_M = 0.04
CONFIRM_S = 2.0
ARRIVE_TOLERANCE_RAD = 0.03  # a posture is reached when every joint is this close
MOVE_TIMEOUT_S = 12.0  # a posture not reached in this long: the supervisor is holding it back
FORCE_FILTER = 0.35  # EMA weight of a new FT reading at 20 Hz (the sensor's noise is ~0.5 N)
STALL_PROGRESS_RAD = math.radians(1.5)  # less progress than this over stall_time: stalled
FORCE_STEP_FRACTION = 0.25  # a stalled lever gets this fraction of push_force more, up to the limit
#: At the stop the handle holds the hand and the admittance's force builds up: a lever seen at the
#: stop that has not moved for this long under most of the push force is at it (the stop holds it).
STOP_SETTLE_S = 0.5
ARC_RUN_TOLERANCE_RAD = math.radians(1.0)  # the hand within this of its arc's end has run the arc
FRESH_S = 0.5  # a lever estimate older than this is not a look at the lever now
#: Where the hand waits while the robot stands up (robot frame: ahead, right, below the shoulder).
CLEAR_HAND_M = np.array([0.20, -0.40, 0.80])


@dataclass(frozen=True)
class PushLeverParams:
    angle: float = param(90.0, "Angle to push the lever down to, from horizontal", unit="deg", min=5.0, max=90.0)
    push_force: float = param(30.0, "Push force the admittance keeps on the handle", unit="N", min=5.0, max=100.0)
    force_limit: float = param(
        70.0, "Most force a stalled lever gets before the skill gives up", unit="N", min=10.0, max=150.0
    )
    push_speed: float = param(
        0.06,
        "Hand speed along the arc with no resistance (the admittance's top speed)",
        unit="m/s",
        min=0.005,
        max=0.15,
    )
    pelvis_drop: float = param(
        0.08,
        "How far the pelvis lowers over the whole push (if no hand posture reaches "
        "the arc with it, a deeper crouch is planned)",
        unit="m",
        min=0.0,
        max=0.15,
    )
    grip_fraction: float = param(
        0.7, "Where along the handle the hand pushes (fraction of its length)", unit="1", min=0.6, max=1.0
    )
    contact_force: float = param(6.0, "Wrist force that means the hand touched the handle", unit="N", min=2.0, max=30.0)
    clearance: float = param(
        0.06, "Height of the hand above the handle before it descends", unit="m", min=0.02, max=0.15
    )
    descend_speed: float = param(0.03, "Hand speed down onto the handle", unit="m/s", min=0.005, max=0.1)
    angle_tolerance: float = param(
        4.0, "Done when the lever is this close to the requested angle", unit="deg", min=0.5, max=15.0
    )
    stall_time: float = param(
        2.0, "Time without progress at full force that counts as a stall", unit="s", min=0.5, max=10.0
    )
    speed_scale: float = param(
        0.3, "Fraction of the joints' speed limits for the approach and stand-up moves", unit="1", min=0.05, max=1.0
    )
    timeout: float = param(60.0, "Longest the whole skill may take", unit="s", min=5.0, max=300.0)
