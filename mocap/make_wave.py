"""Writes mocap/wave.bvh, the shipped motion-capture clip, with bvhio (its BvhJoint, BvhContainer
and writeBvh): a person 1.75 m tall, standing, raises the right arm to the side and waves the
forearm twice, 4 s at 30 frames per second. BVH's conventions: centimetres, y up, the person
facing +z (their left is +x), arms hanging in the rest pose. It writes the file; nothing else.
Run: `python -m mocap.make_wave`.
"""

from __future__ import annotations

import math
from pathlib import Path

import glm
from bvhio import BvhContainer, BvhJoint, writeBvh
from SpatialTransform import Pose

OUT = Path(__file__).with_name("wave.bvh")
FPS = 30
SECONDS = 4.0
ROT = ["Zrotation", "Xrotation", "Yrotation"]


def _joint(name: str, offset: tuple[float, float, float], *children: BvhJoint, end=(0.0, -8.0, 0.0)) -> BvhJoint:
    j = BvhJoint(name, glm.vec3(*offset))
    j.Channels = list(ROT)
    j.Children = list(children)
    j.EndSite = glm.vec3(*end)
    return j


def skeleton() -> BvhJoint:
    arm = {
        side: _joint(
            f"{side}Collar",
            (sign * 3.0, 22.0, 0.0),
            _joint(
                f"{side}UpArm",
                (sign * 15.0, 0.0, 0.0),
                _joint(f"{side}LowArm", (0.0, -28.0, 0.0), _joint(f"{side}Hand", (0.0, -25.0, 0.0))),
            ),
        )
        for side, sign in (("Left", 1.0), ("Right", -1.0))
    }
    leg = {
        side: _joint(
            f"{side}UpLeg",
            (sign * 9.0, 0.0, 0.0),
            _joint(f"{side}LowLeg", (0.0, -43.0, 0.0), _joint(f"{side}Foot", (0.0, -42.0, 0.0), end=(0, -6, 12))),
        )
        for side, sign in (("Left", 1.0), ("Right", -1.0))
    }
    neck = _joint("Neck", (0.0, 25.0, 0.0), _joint("Head", (0.0, 10.0, 0.0), end=(0.0, 12.0, 0.0)))
    chest = _joint("Chest", (0.0, 20.0, 0.0), neck, arm["Left"], arm["Right"])
    hips = _joint("Hips", (0.0, 0.0, 0.0), chest, leg["Left"], leg["Right"])
    hips.Channels = ["Xposition", "Yposition", "Zposition", *ROT]
    return hips


def _smooth(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


def arm_angles(t: float) -> tuple[float, float]:
    """(abduction of the right upper arm, bend of the right elbow), rad, at t s."""
    up = _smooth(t / 1.0) - _smooth((t - 3.0) / 1.0)
    wave = math.sin(2.0 * math.pi * (t - 1.0) / 1.0) if 1.0 <= t <= 3.0 else 0.0
    return 1.3 * up, up * (1.0 + 0.4 * wave)


def main() -> None:
    root = skeleton()
    frames = int(SECONDS * FPS)
    joints = [j for j, _, _ in root.layout()]
    for k in range(frames):
        abduct, bend = arm_angles(k / FPS)
        for j in joints:
            pose = Pose()
            if j.Name == "Hips":
                pose.Position = glm.vec3(0.0, 95.0, 0.0)
            elif j.Name == "RightUpArm":  # out to the side: about the forward axis, towards -x
                pose.Rotation = glm.angleAxis(-abduct, glm.vec3(0, 0, 1))
            elif j.Name == "RightLowArm":  # the forearm up in the arm's frontal plane: a wave
                pose.Rotation = glm.angleAxis(-bend, glm.vec3(0, 0, 1))
            j.Keyframes.append(pose)
    writeBvh(str(OUT), BvhContainer(root, frames, 1.0 / FPS), 6)
    print(f"wrote {OUT} ({frames} frames at {FPS} fps)")


if __name__ == "__main__":
    main()
