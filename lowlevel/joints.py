"""Hubo-Ach joint slots: the 42 indices of `hubo-ref`/`hubo-state`, and which ones Hubo2+ actuates.

A plain table shared by every layer; it must stay free of any model or simulator code.
"""

from __future__ import annotations

from typing import Final

HUBO_JOINT_COUNT: Final = 42

#: Hubo-Ach slot index of every named joint (hubo.h). Slots 18 and 25 are unused.
JOINT_SLOTS: Final[dict[str, int]] = {
    "WST": 0,
    "NKY": 1,
    "NK1": 2,
    "NK2": 3,
    "LSP": 4,
    "LSR": 5,
    "LSY": 6,
    "LEB": 7,
    "LWY": 8,
    "LWR": 9,
    "LWP": 10,
    "RSP": 11,
    "RSR": 12,
    "RSY": 13,
    "REB": 14,
    "RWY": 15,
    "RWR": 16,
    "RWP": 17,
    "LHY": 19,
    "LHR": 20,
    "LHP": 21,
    "LKN": 22,
    "LAP": 23,
    "LAR": 24,
    "RHY": 26,
    "RHR": 27,
    "RHP": 28,
    "RKN": 29,
    "RAP": 30,
    "RAR": 31,
    "RF1": 32,
    "RF2": 33,
    "RF3": 34,
    "RF4": 35,
    "RF5": 36,
    "LF1": 37,
    "LF2": 38,
    "LF3": 39,
    "LF4": 40,
    "LF5": 41,
}

SLOT_NAMES: Final[dict[int, str]] = {slot: name for name, slot in JOINT_SLOTS.items()}

#: The 38 joints Hubo2+ actuates, in the order of the MJCF model's actuators (tree order:
#: waist, legs, arms, neck, fingers). Hubo2+ has no wrist roll, so LWR/RWR stay idle.
HUBO2PLUS_JOINTS: Final[tuple[str, ...]] = (
    "WST",
    "RHY",
    "RHR",
    "RHP",
    "RKN",
    "RAP",
    "RAR",
    "LHY",
    "LHR",
    "LHP",
    "LKN",
    "LAP",
    "LAR",
    "RSP",
    "RSR",
    "RSY",
    "REB",
    "RWY",
    "RWP",
    "LSP",
    "LSR",
    "LSY",
    "LEB",
    "LWY",
    "LWP",
    "NKY",
    "NK1",
    "NK2",
    "RF1",
    "RF2",
    "RF3",
    "RF4",
    "RF5",
    "LF1",
    "LF2",
    "LF3",
    "LF4",
    "LF5",
)

#: Finger joint name -> finger (Hubo-Ach numbers fingers 1-5 from the thumb).
FINGER_NAMES: Final[tuple[str, ...]] = ("Thumb", "Index", "Middle", "Ring", "Pinky")


def slot_of(name: str) -> int:
    """Slot index of a Hubo-Ach joint name; raises KeyError naming the unknown joint."""
    try:
        return JOINT_SLOTS[name]
    except KeyError:
        raise KeyError(f"unknown joint {name!r}; known joints: {', '.join(JOINT_SLOTS)}") from None


#: The safe standing posture (rad): knees slightly bent, feet flat (HP + KN + AP = 0), arms down
#: with the elbows a little bent, hands open. Joints not named here are 0.
HOME_POSTURE: Final[dict[str, float]] = {
    "RHP": -0.25,
    "RKN": 0.50,
    "RAP": -0.25,
    "LHP": -0.25,
    "LKN": 0.50,
    "LAP": -0.25,
    "RSR": 0.0,
    "LSR": 0.0,
    "REB": -0.35,
    "LEB": -0.35,
}
