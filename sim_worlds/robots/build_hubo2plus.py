"""Writes `hubo2plus.xml`, the one MJCF model of the Hubo2+, from the tabulated OpenRAVE numbers.

The tables are `shared/reference/hubo2plus.md` transcribed, in `hubo2plus_body` (pelvis, legs,
torso, arms, neck) and `hubo2plus_hand` (palms and fingers); the model file is generated so the
finger chains and left/right mirrors cannot drift apart. This module writes the XML: defaults and
actuator classes, bodies, contact exclusions, knuckle couplings, actuators and sensors. Run
`python -m sim_worlds.robots.build_hubo2plus` after changing a number; a test checks the committed
XML equals this module's output. It must not depend on MuJoCo or Pinocchio: it only writes XML
that both of them read.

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
  knuckle: 10 N at a straight finger's tip at full PWM duty (`hubo2plus_hand` gives the figures).
- Collision geometry for links that only had meshes is a primitive sized from the hull bounding box.
- The torso COM (missing) is the centre of its hull box; NK1 and the right palm get box/sphere inertias.
"""

from __future__ import annotations

import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from sim_worlds.robots.hubo2plus_body import robot
from sim_worlds.robots.hubo2plus_hand import FINGER_NAMES, FINGER_STALL_NM
from sim_worlds.robots.hubo2plus_shapes import DEG, MICRO, BodySpec, JointSpec

OUT_PATH = Path(__file__).with_name("hubo2plus.xml")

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
