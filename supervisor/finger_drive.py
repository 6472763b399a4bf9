"""Finger position targets turned into the PWM duties the hand boards take.

Hubo2+'s finger boards are open loop: hubo-ref's finger slots are duty cycles in [-1, 1], not
positions (Hubo-Ach's convention, kept by our daemon and boards). Skills think in finger positions
(open, closed on the rim), so the supervisor closes the loop: duty = gain x (target - measured),
clipped to the duty range. A finger stopped by the rim short of its target keeps pushing with the
full duty (the grip), an opening finger is driven open, and one at its target is held there. It
converts; the supervisor decides the targets.
"""

from __future__ import annotations

import numpy as np

from lowlevel.joints import HUBO2PLUS_JOINTS
from supervisor.requests import GROUPS

#: 1/rad: full duty from a third of a radian of error; an eighth of a radian gives 3/8 duty.
FINGER_GAIN_PER_RAD = 3.0
FINGER_JOINTS = tuple(j for g in ("right_hand", "left_hand") for j in GROUPS[g])
FINGER_INDEX = np.array([HUBO2PLUS_JOINTS.index(j) for j in FINGER_JOINTS])


def finger_duties(target: np.ndarray, measured: np.ndarray, gain: float = FINGER_GAIN_PER_RAD) -> np.ndarray:
    """PWM duties for the fingers (in FINGER_JOINTS order) from their targets and measured positions (rad)."""
    return np.clip(gain * (np.asarray(target, float) - np.asarray(measured, float)), -1.0, 1.0)
