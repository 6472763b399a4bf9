"""Writes `hubo2plus.xml`, the one MJCF model of the Hubo2+, from the tabulated OpenRAVE numbers.

The tables below are `shared/reference/hubo2plus.md` transcribed; the model file is generated so the
finger chains and left/right mirrors cannot drift apart. Run `python -m sim_worlds.robots.build_hubo2plus`
after changing a number; a test checks the committed XML equals this module's output. It must not
depend on MuJoCo or Pinocchio: it only writes XML that both of them read.

Departures from the OpenRAVE data, on purpose (each one documented in the README):
- The root is the pelvis (Body_Hip) on a free joint; the waist joint WST is reversed so the torso hangs
  off the pelvis. Its axis becomes +z, which keeps the sign of Hubo-Ach's WST angle.
- The `initial` offsets of RSR/LSR (+-15 deg) and REB/LEB (+10 deg) are folded into the body frames,
  so joint value 0 is Hubo-Ach's zero and the limits apply to the joint value as given.
- A neck yaw NKY is added between the torso and NK1; NK1's 0.1 kg is split between NKY and NK1.
- The three knuckles of each finger are coupled by equality constraints and driven by one actuator
  (one motor per finger, as on the robot). Fingers hang off the palm, so the palm FT sensor feels
  the grip; their poses are the data's, expressed in the palm frame.
- The fingers are as strong as the Hubo2+ hand's small finger motors, not the data's 20 N m per
  knuckle (a figure no finger-sized motor and gear reaches): the motor's stall torque at knuckle 1
  gives FINGERTIP_FORCE_N = 10 N at the tip of a straight finger, the order of what one small geared
  DC motor in a finger of a humanoid hand of that class presses with (a curled finger presses harder
  on the medial phalanx, nearer the knuckles). Through the 1:1:1 coupling a tip force F loads the
  motor with F times the sum of the three knuckles' distances to the tip (0.085 + 0.053 + 0.031 m),
  so the stall torque is 10 N x 0.169 m = 1.69 N m. The hand board's full PWM duty gives that stall
  torque (the actuator's `user` value, which the simulated board reads); the actuator's force range is
  the finger gear train's rating, FINGER_GEAR_RATING times the stall torque, so a finger gripping at
  full duty, or back-driven by the rim, is not an actuator at its force limit.
- Collision geometry for links that only had meshes is a primitive sized from the hull bounding box.
- The torso COM (missing) is the centre of its hull box; NK1 and the right palm get box/sphere inertias.
"""

from __future__ import annotations

import math
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

OUT_PATH = Path(__file__).with_name("hubo2plus.xml")
DEG = math.pi / 180.0
#: The force a straight finger's tip presses with at full PWM duty (see the module docstring).
FINGERTIP_FORCE_N = 10.0
#: Knuckle 1, 2 and 3 to the fingertip, finger straight (reference table 1b): the coupled finger's
#: moment arms for a force at the tip.
KNUCKLE_TO_TIP_M = (0.085, 0.053, 0.031)
FINGER_STALL_NM = FINGERTIP_FORCE_N * sum(KNUCKLE_TO_TIP_M)
#: The finger gear train's torque rating as a multiple of the motor's stall torque.
FINGER_GEAR_RATING = 2.0
MICRO = 1e-6  # inertias in the tables are in 1e-6 kg m^2

# Position-loop classes: stiffness (N m/rad), damping (N m s/rad), reflected rotor inertia (kg m^2).
# The real joints are high-gain PID position loops behind harmonic drives; the armature stands for
# the rotor inertia seen through the gear and keeps the 1 kHz integration stable at these gains.
ACTUATOR_CLASSES = {
    "waist": dict(kp=1500.0, kv=30.0, armature=0.10, damping=1.0),
    "leg": dict(kp=2500.0, kv=40.0, armature=0.15, damping=1.0),
    "arm": dict(kp=600.0, kv=12.0, armature=0.05, damping=0.5),
    "wrist": dict(kp=150.0, kv=3.0, armature=0.01, damping=0.2),
    "neck": dict(kp=40.0, kv=0.8, armature=0.005, damping=0.05),
    "finger": dict(kp=8.0, kv=0.1, armature=0.0005, damping=0.02),
}


@dataclass(frozen=True)
class Inertia:
    mass: float
    com: tuple[float, float, float]
    diag: tuple[float, float, float]  # 1e-6 kg m^2
    off: tuple[float, float, float] = (0.0, 0.0, 0.0)  # xy, xz, yz in 1e-6 kg m^2

    def mirrored(self) -> Inertia:
        x, y, z = self.com
        xy, xz, yz = self.off
        return Inertia(self.mass, (x, -y, z), self.diag, (-xy, xz, -yz))


@dataclass(frozen=True)
class JointSpec:
    name: str
    axis: tuple[float, float, float]
    lo_deg: float
    hi_deg: float
    vmax: float  # rad/s
    tau: float  # N m
    cls: str


@dataclass
class BodySpec:
    name: str
    pos: tuple[float, float, float]
    inertia: Inertia | None
    joint: JointSpec | None = None
    quat: tuple[float, float, float, float] | None = None
    geoms: list[dict] = field(default_factory=list)
    sites: list[dict] = field(default_factory=list)
    cameras: list[dict] = field(default_factory=list)
    children: list[BodySpec] = field(default_factory=list)


def quat_from_matrix(r: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    m = r
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > 0:
        s = math.sqrt(tr + 1.0) * 2
        q = (0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s)
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2
        q = ((m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s)
    elif m[1, 1] > m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2
        q = ((m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s)
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2
        q = ((m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s)
    n = math.sqrt(sum(c * c for c in q))
    w, x, y, z = (c / n for c in q)
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    return (w, x, y, z)


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def box_inertia(mass: float, half: tuple[float, float, float], com=(0.0, 0.0, 0.0)) -> Inertia:
    a, b, c = (2 * h for h in half)
    k = mass / 12.0 / MICRO
    return Inertia(mass, com, (k * (b * b + c * c), k * (a * a + c * c), k * (a * a + b * b)))


def capsule(p0, p1, r: float, **kw) -> dict:
    return dict(type="capsule", fromto=(*p0, *p1), size=(r,), **kw)


FINGER_NAMES = ("Thumb", "Index", "Middle", "Ring", "Pinky")
#: Collision bits: 1 world, 2 robot body, 4 right hand, 8 left hand (palm and fingers). A hand hits
#: the world, the body and the other hand, never itself: its fingers touch each other and the palm
#: whenever it closes.
HAND_CONTACT = {"R": dict(contype=4, conaffinity=1 | 2 | 8), "L": dict(contype=8, conaffinity=1 | 2 | 4)}


def box(centre, half, quat=None, **kw) -> dict:
    g = dict(type="box", pos=centre, size=half, **kw)
    if quat is not None:
        g["quat"] = quat
    return g


# --- the right side; the left is its mirror (y, xy, yz, and y-dependent signs flip) -----------------


def leg(side: str) -> BodySpec:
    s = -1.0 if side == "R" else 1.0
    m = (lambda i: i) if side == "R" else (lambda i: i.mirrored())
    p = side
    hy_x = 0.000125136311 if side == "R" else 0.0
    hr_x = 0.052 if side == "R" else 0.0529
    hr_lim = 28.0 if side == "R" else 31.0
    foot_mass = 0.203176884538
    sole = sole_geoms(side)
    foot_half = (0.1110005, 0.076, 0.00363)
    foot = BodySpec(
        f"{'right' if side == 'R' else 'left'}Foot",
        (0.0, 0.0, -0.106359),
        box_inertia(foot_mass, foot_half, com=(-0.0404975, s * 0.005, 0.00363)),
        geoms=sole,
        sites=[
            dict(name=f"{'right' if side == 'R' else 'left'}FootFT", pos=(0, 0, 0), size=(0.01,)),
            dict(name=f"{'right' if side == 'R' else 'left'}FootAcc", pos=(-0.0712, 0, 0.02), size=(0.01,)),
        ],
    )
    ar = BodySpec(
        f"Body_{p}AR",
        (0.07117867674, -s * 0.046600593265, 0.0),
        m(Inertia(1.003176884538, (-0.051509, -0.002164, -0.069388), (2951.8, 5247.9, 5168.2), (0.0, 141.8, 0.0))),
        JointSpec(f"{p}AR", (1, 0, 0), -11, 11, 5.70, 71, "leg"),
        geoms=[box((-0.0712, s * 0.005, -0.045), (0.045, 0.04, 0.03))],
        children=[foot],
    )
    ap = BodySpec(
        f"Body_{p}AP",
        (0.0, s * 0.024755498428, -0.279942484641),
        m(Inertia(1.635010626057, (0.019870, 0.045969, 0.011507), (2316.6, 3304.1, 2794.9), (0.0, 369.9, 0.0))),
        JointSpec(f"{p}AP", (0, 1, 0), -74, 97, 18.00, 71, "leg"),
        children=[ar],
    )
    kn = BodySpec(
        f"Body_{p}KP",
        (0.0, s * -0.044501126334, -0.280007115188),
        m(Inertia(1.809116607048, (0.012825, 0.007276, -0.171431), (23215.6, 20834.2, 5920.4), (0.0, 0.0, -2780.7))),
        JointSpec(f"{p}KN", (0, 1, 0), -4, 149, 9.00, 95, "leg"),
        geoms=[capsule((0.016, s * -0.0145, -0.07), (0.016, s * -0.0145, -0.22), 0.05)],
        children=[ap],
    )
    hp = BodySpec(
        f"Body_{p}HP",
        (-hr_x, s * 0.06557480228, 0.0),
        m(Inertia(2.820095294731, (0.019505, 0.059577, -0.175202), (29510.2, 27377.1, 8380.4), (0.0, 0.0, -656.6))),
        JointSpec(f"{p}HP", (0, 1, 0), -110, 110, 9.00, 95, "leg"),
        geoms=[capsule((0.02, s * -0.059, -0.09), (0.02, s * -0.059, -0.24), 0.06)],
        children=[kn],
    )
    hr = BodySpec(
        f"Body_{p}HR",
        (hr_x, 0.0, -0.091004024142),
        m(Inertia(1.93265668478, (-0.049748, -0.012531, -0.015644), (4034.9, 3327.1, 3171.7), (0.0, 0.0, 552.0))),
        JointSpec(f"{p}HR", (1, 0, 0), -hr_lim, hr_lim, 3.56, 95, "leg"),
        children=[hp],
    )
    return BodySpec(
        f"Body_{p}HY",
        (hy_x, s * 0.088499911702, -0.076468866947),
        m(Inertia(0.826125012988, (0.034707, -0.000037, -0.072615), (1518.2, 2863.3, 2114.4), (0.0, 434.1, 0.0))),
        JointSpec(f"{p}HY", (0, 0, 1), -90, 90, 7.20, 71, "leg"),
        children=[hr],
    )


def sole_geoms(side: str) -> list[dict]:
    s = 1.0 if side == "R" else -1.0  # the table is written for the right foot
    z = 0.00363
    rows = [
        ((0.068674, 0.076), (-0.051823, -0.005), 0.0),
        ((0.0955, 0.0434325), (-0.024997, 0.0), 0.0),
        ((0.0758145, 0.0355), (-0.044682, 0.0355), 0.0),
        ((0.035, 0.0327485), (0.023602, -0.033546), -55.0),
        ((0.0240315, 0.035), (0.030742, 0.028546), -35.0),
        ((0.0757485, 0.045), (-0.075749, -0.005), 0.0),
    ]
    geoms = []
    for (hx, hy), (cx, cy), yaw in rows:
        quat = quat_from_matrix(rot_z(s * yaw * DEG)) if yaw else None
        geoms.append(box((cx, s * cy, z), (hx, hy, z), quat, cls="sole"))
    for cy in (-0.050, 0.040):
        geoms.append(dict(type="cylinder", pos=(-0.120497, s * cy, z), size=(0.031, z), cls="sole"))
    return geoms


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


def arm(side: str) -> BodySpec:
    s = -1.0 if side == "R" else 1.0
    m = (lambda i: i) if side == "R" else (lambda i: i.mirrored())
    p = side
    wp_lo = -90.0 if side == "R" else -94.0
    wp = BodySpec(
        f"Body_{p}WP",
        (0.0, -s * 0.01, -0.05255),
        m(Inertia(0.104392998329, (-0.000258, -0.011442, -0.046147), (97.4, 144.5, 122.7), (0.0, 0.0, -9.5))),
        JointSpec(f"{p}WP", (0, 1, 0), wp_lo, 90, 18.00, 9, "wrist"),
        geoms=[box((0.0, s * 0.012, -0.055), (0.04, 0.028, 0.025))],
        children=[hand(side)],
    )
    wy = BodySpec(
        f"Body_{p}WY",
        (-0.021993590404, s * 0.018000000001, -0.111408057359),
        m(Inertia(0.53773814955, (-0.001220, -0.000635, -0.023804), (634.6, 563.9, 305.4), (0.0, 0.0, -35.4))),
        JointSpec(f"{p}WY", (0, 0, 1), -170, 170, 18.00, 9, "wrist"),
        geoms=[capsule((0, 0, 0.03), (0, 0, -0.035), 0.04)],
        children=[wp],
    )
    eb = BodySpec(
        f"Body_{p}EP",
        (0.021993590404, -s * 0.018000000001, -0.157504553055),
        m(Inertia(0.440940029986, (-0.021735, -0.017831, -0.061087), (502.7, 494.2, 131.8), (0.0, -14.1, 0.0))),
        JointSpec(f"{p}EB", (0, 1, 0), -133, 14, 15.00, 25, "arm"),
        quat=quat_from_matrix(rot_y(-10 * DEG)),
        children=[wy],
    )
    sy = BodySpec(
        f"Body_{p}SY",
        (-0.0269, 0.0, -0.0245),
        m(
            Inertia(
                1.154608561577,
                (0.004561, -0.000031, -0.090782),
                (3665.8 if side == "R" else 3654.8, 3647.3, 606.3),
                (0.0, 418.4, 0.0),
            )
        ),
        JointSpec(f"{p}SY", (0, 0, 1), -170, 170, 18.00, 25, "arm"),
        geoms=[capsule((0.003, 0, -0.09), (0.003, 0, -0.14), 0.042)],
        children=[eb],
    )
    sr_lo, sr_hi = (-150, 34) if side == "R" else (-34, 150)
    sr = BodySpec(
        f"Body_{p}SR",
        (0.0269, s * 0.072, 0.0),
        m(Inertia(0.413367772877, (-0.036208, 0.000083, -0.001267), (269.3, 376.8, 360.4), (0.0, 3.2, 0.0))),
        JointSpec(f"{p}SR", (1, 0, 0), sr_lo, sr_hi, 18.00, 35, "arm"),
        quat=quat_from_matrix(rot_x(s * 15 * DEG)),
        geoms=[dict(type="sphere", pos=(-0.0269, 0, -0.01), size=(0.045,))],
        children=[sy],
    )
    return BodySpec(
        f"Body_{p}SP",
        (0.0, s * 0.141500022154, 0.0),
        m(Inertia(0.646654803406, (0.016721, -0.057041, 0.000010), (893.7, 930.2, 1243.2), (156.5, 0.0, 0.0))),
        JointSpec(f"{p}SP", (0, 1, 0), -170, 170, 12.38, 35, "arm"),
        children=[sr],
    )


def neck() -> BodySpec:
    r2 = 1.0 / math.sqrt(2.0)
    head = BodySpec(
        "Body_NK2",
        (0.0, 0.0, 0.0),
        Inertia(0.274250901076, (0.010689, -0.000030, 0.032123), (1640.3, 1539.4, 1903.9), (0.0, -95.4, 0.0)),
        JointSpec("NK2", (-r2, r2, 0), -30, 30, 18.00, 2.7, "neck"),
        geoms=[box((0.002, 0.0, 0.021), (0.086, 0.095, 0.083))],
        cameras=[
            dict(
                name="head_camera", pos=(0.09, 0.0, 0.03), xyaxes=(0, -1, 0, 0, 0, 1), fovy=58.0, resolution=(640, 480)
            )
        ],
    )
    sphere_i = 2.0 / 5.0 * 0.05 * 0.03**2 / MICRO
    nk1 = BodySpec(
        "Body_NK1",
        (0.0, 0.0, 0.0),
        Inertia(0.05, (0, 0, 0), (sphere_i,) * 3),
        JointSpec("NK1", (r2, r2, 0), -30, 30, 18.00, 2.7, "neck"),
        children=[head],
    )
    return BodySpec(
        "Body_NKY",
        (0.0, -0.00002054882, 0.148299146751),
        Inertia(0.05, (0, 0, 0), (sphere_i,) * 3),
        JointSpec("NKY", (0, 0, 1), -170, 170, 18.00, 2.7, "neck"),
        children=[nk1],
    )


def robot() -> BodySpec:
    torso = BodySpec(
        "Body_Torso",
        (-0.00000806179, 0.000013409641, 0.201255614828),
        Inertia(7.5033387994, (-0.008, 0.0, -0.0605), (102019.2, 83272.4, 86493.0), (0.0, 7130.2, -1317.3)),
        JointSpec("WST", (0, 0, 1), -179.999, 179.999, 7.20, 71, "waist"),
        geoms=[
            box((-0.008, 0.0, -0.0605), (0.128, 0.155, 0.1265)),
            dict(type="cylinder", pos=(0.0, 0.0, 0.06), size=(0.05, 0.06)),
        ],
        children=[arm("R"), arm("L"), neck()],
    )
    return BodySpec(
        "Body_Hip",
        (0.0, 0.0, 0.80),
        Inertia(3.417193968804, (-0.012258, -0.002473, -0.048636), (18034.9, 9123.8, 22051.4), (0.0, -513.5, 0.0)),
        geoms=[box((-0.0065, 0.0, -0.035), (0.10, 0.12, 0.05))],
        sites=[dict(name="imu", pos=(0.0, 0.0, -0.05), size=(0.01,))],
        children=[torso, leg("R"), leg("L")],
    )


# --- XML writing ------------------------------------------------------------------------------------


def fmt(values) -> str:
    return " ".join(f"{float(v):.12g}" for v in values)


def write_body(parent: ET.Element, b: BodySpec, joints: list[JointSpec]) -> None:
    el = ET.SubElement(parent, "body", name=b.name, pos=fmt(b.pos))
    if b.quat is not None:
        el.set("quat", fmt(b.quat))
    if b.name == "Body_Hip":
        ET.SubElement(el, "freejoint", name="root")
    if b.inertia is not None:
        i = b.inertia
        xy, xz, yz = i.off
        ET.SubElement(
            el,
            "inertial",
            pos=fmt(i.com),
            mass=f"{i.mass:.12g}",
            fullinertia=fmt(np.array([*i.diag, xy, xz, yz]) * MICRO),
        )
    if b.joint is not None:
        j = b.joint
        joints.append(j)
        jel = ET.SubElement(
            el, "joint", name=j.name, axis=fmt(j.axis), range=f"{j.lo_deg * DEG:.12g} {j.hi_deg * DEG:.12g}"
        )
        jel.set("class", j.cls)
        jel.set("actuatorfrcrange", f"{-j.tau:.12g} {j.tau:.12g}")
        jel.set("user", f"{j.vmax:.12g} {j.tau:.12g}")
        jpos = getattr(b, "joint_pos", None)
        if jpos is not None:
            jel.set("pos", fmt(jpos))
    for g in b.geoms:
        attrs = {k: (fmt(v) if isinstance(v, tuple) else str(v)) for k, v in g.items() if k != "cls"}
        gel = ET.SubElement(el, "geom", **attrs)
        gel.set("class", g.get("cls", "body"))
    for s in b.sites:
        ET.SubElement(el, "site", name=s["name"], pos=fmt(s["pos"]), size=fmt(s["size"]))
    for c in b.cameras:
        ET.SubElement(
            el,
            "camera",
            name=c["name"],
            pos=fmt(c["pos"]),
            xyaxes=fmt(c["xyaxes"]),
            fovy=f"{c['fovy']:g}",
            resolution=fmt(c["resolution"]),
        )
    for child in b.children:
        write_body(el, child, joints)


def build_xml() -> str:
    root = ET.Element("mujoco", model="hubo2plus")
    ET.SubElement(root, "compiler", angle="radian", autolimits="true", inertiafromgeom="false")
    ET.SubElement(root, "option", timestep="0.001", integrator="implicitfast", cone="elliptic", impratio="10")
    ET.SubElement(root, "size", nuser_jnt="2", nuser_actuator="1")
    default = ET.SubElement(root, "default")
    ET.SubElement(default, "joint", limited="true")
    # Collision bits (HAND_CONTACT): body parts hit the world, each other and the hands.
    ET.SubElement(
        default,
        "geom",
        contype="2",
        conaffinity="3",
        condim="3",
        friction="1.0 0.02 0.001",
        rgba="0.75 0.75 0.78 1",
        group="1",
    )
    geom_classes = {
        "body": {},
        "sole": dict(rgba="0.2 0.2 0.22 1", friction="1.2 0.02 0.001", solref="0.004 1"),
        "palm": dict(rgba="0.25 0.25 0.28 1", friction="1.5 0.05 0.001"),
        "finger": dict(rgba="0.3 0.3 0.33 1", friction="1.5 0.05 0.001"),
    }
    for cls in dict.fromkeys([*ACTUATOR_CLASSES, *geom_classes]):
        d = ET.SubElement(default, "default")
        d.set("class", cls)
        if cls in ACTUATOR_CLASSES:
            gains = ACTUATOR_CLASSES[cls]
            ET.SubElement(d, "joint", armature=f"{gains['armature']:g}", damping=f"{gains['damping']:g}")
            ET.SubElement(d, "position", kp=f"{gains['kp']:g}", kv=f"{gains['kv']:g}")
        if cls in geom_classes:
            ET.SubElement(d, "geom", **geom_classes[cls])
    world = ET.SubElement(root, "worldbody")
    joints: list[JointSpec] = []
    write_body(world, robot(), joints)

    contact = ET.SubElement(root, "contact")
    # Adjacent-but-one links whose primitives overlap at every posture (documented in the README).
    for a, b in (
        ("Body_Hip", "Body_RHP"),
        ("Body_Hip", "Body_LHP"),
        ("Body_Torso", "Body_NK2"),
        ("Body_Torso", "Body_RSY"),
        ("Body_Torso", "Body_LSY"),
        ("Body_RKP", "Body_RAR"),
        ("Body_LKP", "Body_LAR"),
        ("Body_REP", "Body_RWP"),
        ("Body_LEP", "Body_LWP"),
        ("Body_Torso", "Body_RSR"),
        ("Body_Torso", "Body_LSR"),
    ):
        ET.SubElement(contact, "exclude", body1=a, body2=b)
    # A hand sits on its wrist's two links: a closed hand's fingers curl onto the wrist pitch link
    # (the palm's parent) at every grip, and the thumb meets the wrist yaw link with the wrist
    # pitched far; the hand collides with the rest of its own arm (it cannot reach it) and the body.
    for side, prefix in (("R", "right"), ("L", "left")):
        parts = [
            f"{prefix}{finger}{phalanx}" for finger in FINGER_NAMES for phalanx in ("Proximal", "Medial", "Distal")
        ]
        for part in parts:
            ET.SubElement(contact, "exclude", body1=f"Body_{side}WP", body2=part)
        for part in (f"{prefix}Palm", *parts):
            ET.SubElement(contact, "exclude", body1=f"Body_{side}WY", body2=part)

    equality = ET.SubElement(root, "equality")
    actuator = ET.SubElement(root, "actuator")
    sensor = ET.SubElement(root, "sensor")
    body_joints = [j for j in joints if not j.name.endswith(("_k1", "_k2", "_k3"))]
    finger_joints = [j for j in joints if j.name.endswith("_k1")]
    for j in joints:
        if j.name.endswith(("_k2", "_k3")):
            ET.SubElement(
                equality, "joint", joint1=j.name, joint2=j.name[:-3] + "_k1", polycoef="0 1 0 0 0", solref="0.005 1"
            )
    from lowlevel.joints import HUBO2PLUS_JOINTS  # the actuator order is Hubo-Ach's joint list

    by_name = {j.name: j for j in body_joints}
    by_name.update({j.name[:-3]: j for j in finger_joints})
    for name in HUBO2PLUS_JOINTS:
        j = by_name[name]
        a = ET.SubElement(
            actuator,
            "position",
            name=name,
            joint=j.name,
            ctrlrange=f"{j.lo_deg * DEG:.12g} {j.hi_deg * DEG:.12g}",
            forcerange=f"{-j.tau:.12g} {j.tau:.12g}",
        )
        a.set("class", j.cls)
        if j.cls == "finger":
            a.set("user", f"{FINGER_STALL_NM:.12g}")  # the motor's stall torque: the board's full duty
    for name in HUBO2PLUS_JOINTS:
        jn = by_name[name].name
        ET.SubElement(sensor, "jointpos", name=f"q_{name}", joint=jn)
    for name in HUBO2PLUS_JOINTS:
        ET.SubElement(sensor, "jointvel", name=f"dq_{name}", joint=by_name[name].name)
    ET.SubElement(sensor, "accelerometer", name="imu_acc", site="imu")
    ET.SubElement(sensor, "gyro", name="imu_gyro", site="imu")
    ET.SubElement(sensor, "framequat", name="imu_quat", objtype="site", objname="imu")
    for ft in ("rightPalmFT", "leftPalmFT", "rightFootFT", "leftFootFT"):
        ET.SubElement(sensor, "force", name=f"{ft}_force", site=ft)
        ET.SubElement(sensor, "torque", name=f"{ft}_torque", site=ft)
    for acc in ("rightFootAcc", "leftFootAcc"):
        ET.SubElement(sensor, "accelerometer", name=acc, site=acc)

    ET.indent(root, space="  ")
    header = (
        "<!-- Hubo2+ for hubo-drc: GENERATED by sim_worlds/robots/build_hubo2plus.py from "
        "shared/reference/hubo2plus.md. Edit the generator, not this file. -->\n"
    )
    return header + ET.tostring(root, encoding="unicode") + "\n"


def main() -> int:
    OUT_PATH.write_text(build_xml())
    print(f"wrote {OUT_PATH}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
