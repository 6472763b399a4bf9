"""The Hubo2+ body as MJCF body specs: pelvis, legs and soles, torso, arms and neck, from the reference tables.

The numbers are `shared/reference/hubo2plus.md` transcribed (the right side; the left is its
mirror), with the departures `build_hubo2plus`'s docstring lists. It describes bodies only: the
hands are `hubo2plus_hand`'s, the XML and the contact exclusions `build_hubo2plus`'s.
"""

from __future__ import annotations

import math

from sim_worlds.robots.hubo2plus_hand import hand
from sim_worlds.robots.hubo2plus_shapes import (
    DEG,
    MICRO,
    BodySpec,
    Inertia,
    JointSpec,
    box,
    box_inertia,
    capsule,
    quat_from_matrix,
    rot_x,
    rot_y,
    rot_z,
)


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
