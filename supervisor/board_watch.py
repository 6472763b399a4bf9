"""Which joints have no trustworthy encoder, and the motor board that drives each: from hubo-state.

hubo-daemon flags a board that stops answering (no reply for `SILENT_AFTER_CYCLES` cycles) by setting
ENC_ERROR in the status of every joint it drives; a board that reports an encoder fault sets the
same bit. Either way the joint's position is not known, so the supervisor must not move it. This
module only reads hubo-state and the board table; it decides nothing and writes nothing.
"""

from __future__ import annotations

import numpy as np

from lowlevel.board_map import MOTOR_BOARDS
from lowlevel.joints import HUBO2PLUS_JOINTS, JOINT_SLOTS
from lowlevel.messages import JointStatus

#: The board driving each joint, as a name a user finds in the board table: "JMC8 (0x08)".
BOARD_OF: dict[str, str] = {j: f"{b.name} (0x{b.number:02X})" for b in MOTOR_BOARDS for j in b.joint_names}

_SLOTS = np.array([JOINT_SLOTS[j] for j in HUBO2PLUS_JOINTS])
_ENC_ERROR = np.uint32(int(JointStatus.ENC_ERROR))


def silent_joints(state: np.ndarray) -> dict[str, str]:
    """joint -> its board, for every joint a board drives whose encoder hubo-state flags (ENC_ERROR)."""
    joint = state["joint"]
    flagged = (np.asarray(joint["status"])[_SLOTS] & _ENC_ERROR) != 0
    flagged &= np.asarray(joint["active"])[_SLOTS] != 0
    return {HUBO2PLUS_JOINTS[k]: BOARD_OF[HUBO2PLUS_JOINTS[k]] for k in np.flatnonzero(flagged).tolist()}
