"""The Hubo2+ hands: each palm (with its FT and grasp sites) and five three-knuckle fingers, as MJCF body specs.

Finger poses are reference table 1b's, expressed in the palm frame. The fingers are as strong as
the Hubo2+ hand's small finger motors, not the data's 20 N m per knuckle (a figure no finger-sized
motor and gear reaches): the motor's stall torque at knuckle 1 gives FINGERTIP_FORCE_N = 10 N at
the tip of a straight finger, the order of what one small geared DC motor in a finger of a humanoid
hand of that class presses with (a curled finger presses harder on the medial phalanx, nearer the
knuckles). Through the 1:1:1 coupling a tip force F loads the motor with F times the sum of the
three knuckles' distances to the tip (0.085 + 0.053 + 0.031 m), so the stall torque is
10 N x 0.169 m = 1.69 N m. The hand board's full PWM duty gives that stall torque (the actuator's
`user` value, which the simulated board reads); the actuator's force range is the finger gear
train's rating, FINGER_GEAR_RATING times the stall torque, so a finger gripping at full duty, or
back-driven by the rim, is not an actuator at its force limit. It describes bodies only: the XML
and the knuckle coupling are `build_hubo2plus`'s.
"""

from __future__ import annotations

import numpy as np

from sim_worlds.robots.hubo2plus_shapes import (
    DEG,
    BodySpec,
    JointSpec,
    box,
    box_inertia,
    quat_from_matrix,
    rot_x,
    rot_y,
)

#: The force a straight finger's tip presses with at full PWM duty (see the module docstring).
FINGERTIP_FORCE_N = 10.0
#: Knuckle 1, 2 and 3 to the fingertip, finger straight (reference table 1b): the coupled finger's
#: moment arms for a force at the tip.
KNUCKLE_TO_TIP_M = (0.085, 0.053, 0.031)
FINGER_STALL_NM = FINGERTIP_FORCE_N * sum(KNUCKLE_TO_TIP_M)
#: The finger gear train's torque rating as a multiple of the motor's stall torque.
FINGER_GEAR_RATING = 2.0

FINGER_NAMES = ("Thumb", "Index", "Middle", "Ring", "Pinky")
#: Collision bits: 1 world, 2 robot body, 4 right hand, 8 left hand (palm and fingers). A hand hits
#: the world, the body and the other hand, never itself: its fingers touch each other and the palm
#: whenever it closes.
HAND_CONTACT = {"R": dict(contype=4, conaffinity=1 | 2 | 8), "L": dict(contype=8, conaffinity=1 | 2 | 4)}


def finger_chain(
    side: str,
    finger_no: int,
    base: np.ndarray,
    direction: np.ndarray,
    axis: np.ndarray,
    r_palm: np.ndarray,
    o_palm: np.ndarray,
) -> BodySpec:
    """One finger as three phalanx bodies, posed in the palm frame from Body_xWP data."""
    x_p = direction / np.linalg.norm(direction)
    z_p = -axis  # every knuckle axis is (0 0 -1) in its phalanx frame
    y_p = np.cross(z_p, x_p)
    r_wp_phalanx = np.column_stack([x_p, y_p, z_p])
    origin_wp = base + 0.016 * x_p  # knuckle1 anchor is (-0.016 0 0) in the proximal frame
    pos = r_palm.T @ (origin_wp - o_palm)
    quat = quat_from_matrix(r_palm.T @ r_wp_phalanx)
    name = f"{side}F{finger_no}"
    prefix = "right" if side == "R" else "left"
    finger = FINGER_NAMES[finger_no - 1]
    lim = dict(lo_deg=-1.0, hi_deg=91.0, vmax=6.0, tau=FINGER_GEAR_RATING * FINGER_STALL_NM, cls="finger")
    bits = HAND_CONTACT[side]
    distal = BodySpec(
        f"{prefix}{finger}Distal",
        (0.025, 0.0, 0.0),
        box_inertia(0.010, (0.010, 0.008, 0.008), com=(-0.004, 0.0, 0.0)),
        JointSpec(f"{name}_k3", (0, 0, -1), **lim),
        geoms=[
            box((-0.004, 0, 0), (0.010, 0.008, 0.008), cls="finger", **bits),
            dict(type="cylinder", pos=(0.006, 0, 0), size=(0.011, 0.008), cls="finger", **bits),
        ],
        sites=[dict(name=f"{prefix}{finger}Tip", pos=(0.017, 0, 0), size=(0.004,))],
    )
    distal.joint_pos = (-0.014, 0.0, 0.0)
    medial = BodySpec(
        f"{prefix}{finger}Medial",
        (0.027, 0.0, 0.0),
        box_inertia(0.006, (0.011, 0.008, 0.008)),
        JointSpec(f"{name}_k2", (0, 0, -1), **lim),
        geoms=[
            box((0, 0, 0), (0.011, 0.008, 0.008), cls="finger", **bits),
            dict(type="cylinder", pos=(0.011, 0, 0), size=(0.008, 0.008), cls="finger", **bits),
        ],
        children=[distal],
    )
    medial.joint_pos = (-0.011, 0.0, 0.0)
    proximal = BodySpec(
        f"{prefix}{finger}Proximal",
        tuple(pos),
        box_inertia(0.012, (0.016, 0.008, 0.008)),
        JointSpec(f"{name}_k1", (0, 0, -1), **lim),
        quat=quat,
        geoms=[
            box((0, 0, 0), (0.016, 0.008, 0.008), cls="finger", **bits),
            dict(type="cylinder", pos=(0.016, 0, 0), size=(0.008, 0.008), cls="finger", **bits),
        ],
        children=[medial],
    )
    proximal.joint_pos = (-0.016, 0.0, 0.0)
    return proximal


def hand(side: str) -> BodySpec:
    """Palm (with its FT site) and the five fingers, as a child of Body_xWP."""
    s = -1.0 if side == "R" else 1.0
    prefix = "right" if side == "R" else "left"
    r_palm = rot_x(s * 45 * DEG) @ rot_y(90 * DEG)
    o_palm = np.array([0.0, -s * 0.0010681, -0.0777371])
    half = (0.0197485, 0.002, 0.037595)
    fingers = []
    # Finger bases in Body_xWP (reference table 1b); the right hand mirrors y and the axis signs.
    ys, zs = (-0.020661, -0.083909) if side == "R" else (0.020671, -0.083919)
    finger_dir = np.array([0.0, s * 0.7071, -0.7071])
    finger_axis = np.array([-s, 0.0, 0.0])
    for number, x in ((2, 0.028499), (3, 0.009499), (4, -0.009501), (5, -0.028501)):
        fingers.append(finger_chain(side, number, np.array([x, ys, zs]), finger_dir, finger_axis, r_palm, o_palm))
    thumb_base = (
        np.array([0.020489, 0.007242, -0.056007]) if side == "R" else np.array([0.020489, -0.007252, -0.055997])
    )
    fingers.insert(
        0,
        finger_chain(
            side, 1, thumb_base, np.array([0.0, -s * 0.7071, 0.7071]), np.array([s, 0.0, 0.0]), r_palm, o_palm
        ),
    )
    return BodySpec(
        f"{prefix}Palm",
        tuple(o_palm),
        box_inertia(0.06, half),
        quat=quat_from_matrix(r_palm),
        geoms=[box((0, 0, 0), half, cls="palm", **HAND_CONTACT[side])],
        sites=[
            dict(name=f"{prefix}PalmFT", pos=(0, 0, 0), size=(0.01,)),
            dict(name=f"{prefix}Grasp", pos=(0, 0.035, 0), size=(0.006,)),
        ],
        children=fingers,
    )
