"""Motion capture onto the Hubo2+ (thesis 0.7.2): a BVH clip read with bvhio, the human arms'
angles mapped onto the robot's arm joints, and the motion filtered so the supervisor would take it.

Mapping: each frame, the person's upper-arm and forearm directions in their chest's frame are
what the robot's arm must show in its torso's frame; the four arm joints of each side (shoulder
pitch, roll and yaw, elbow) that give those directions are solved by least squares within the
joints' limits, from the previous frame's answer (the offsets between the human rest pose and the
robot's zero pose, and the ranges the robot lacks, come out of the robot's own kinematics and its
limits: a human angle the robot cannot reach is clipped to the range, and counted). The wrists
hold the home posture (BVH hands carry no wrist data a 6-joint arm could follow). The legs are not
played: the feet stay planted, the clip's lower body is ignored, as the robot stands.

Filtering: each mapped frame is judged as the supervisor will judge it (the supervisor's own
checks through `motion.body_checks`: self-collision on the posture and on the move from the frame
before, the centre of mass in the support polygon shrunk by its margin, the holding torques) and
against the joints' ordinary speed and acceleration limits; a frame that fails is shaped, moved back
towards the last frame played as far as it must (bisection), and refused (the last frame held)
when no part of the move passes. Each shaping and refusal keeps its reason.

What it must not do: send anything. It reads the clip and judges; the play_mocap skill plays.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin
from scipy.interpolate import CubicSpline
from scipy.optimize import least_squares

from lowlevel.joints import HOME_POSTURE
from motion.body_checks import BodyChecks, Stand
from motion.throw_plan import SPEED_SHARE
from supervisor.otg import limits_from_mjcf
from supervisor.robot_model import RobotModel

#: BVH names of the bones each side's arm is read from, in the usual naming schemes (the CMU
#: and Biovision ones): upper arm, forearm, hand.
BONE_NAMES = {
    "right": (
        ("RightUpArm", "RightArm", "RightShoulder"),
        ("RightLowArm", "RightForeArm"),
        ("RightHand", "RightWrist"),
    ),
    "left": (("LeftUpArm", "LeftArm", "LeftShoulder"), ("LeftLowArm", "LeftForeArm"), ("LeftHand", "LeftWrist")),
}
CHEST_NAMES = ("Chest", "Spine1", "Spine", "Chest2")
ARM_JOINTS = {"right": ("RSP", "RSR", "RSY", "REB"), "left": ("LSP", "LSR", "LSY", "LEB")}
#: The robot's points whose directions are matched: shoulder, elbow and wrist of each side.
ROBOT_POINTS = {"right": ("Body_RSP", "Body_REP", "Body_RWY"), "left": ("Body_LSP", "Body_LEP", "Body_LWY")}
#: BVH axes (x: the person's left, y: up, z: forward) to the robot's (x forward, y left, z up).
BVH_TO_ROBOT = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
#: Where the bones' directions leave the arm's joints free (a straight elbow leaves the shoulder's
#: yaw free), the answer nearest the home posture is taken: this weight (per rad) against the
#: directions' error (per unit vector) picks it without moving the fit.
PREFER_HOME = 0.15
#: At most this many frames past the clip's end to bring the played motion to rest.
SETTLE_FRAMES_MAX = 300
#: Shaping moves a failing frame back towards the last one played by bisection, this many halvings.
BISECTIONS = 8


class MocapError(ValueError):
    """A clip that cannot be read or mapped: the message names the file and what is wrong."""


@dataclass(frozen=True)
class HumanClip:
    """A BVH clip: every joint's world position each frame (m, robot axes), and the arms'
    directions in the chest's frame (robot axes), each frame and in the rest pose."""

    source: str
    frame_s: float
    joint_names: tuple[str, ...]
    parents: tuple[int, ...]  # index of each joint's parent, -1 for the root
    positions: np.ndarray  # (F, J, 3)
    directions: dict[str, np.ndarray]  # side -> (F, 2, 3): upper arm, forearm, unit vectors
    rest: dict[str, np.ndarray]  # side -> (2, 3): the same in the BVH rest pose (no rotations)

    @property
    def frames(self) -> int:
        return len(self.positions)

    @property
    def duration_s(self) -> float:
        return self.frame_s * (self.frames - 1)


def _find(names: list[str], options: tuple[str, ...], what: str, source: str) -> int:
    for option in options:
        if option in names:
            return names.index(option)
    raise MocapError(f"{source}: no {what} joint (looked for {', '.join(options)}; the clip has {', '.join(names)})")


def load_bvh(path: str | Path, unit_m: float = 0.01) -> HumanClip:
    """Read a BVH file (bvhio); `unit_m` is the clip's length unit in metres (centimetres by default)."""
    import bvhio

    source = str(path)
    if not Path(path).is_file():
        raise MocapError(f"{source}: no such file")
    # bvhio reads on past the end of a file that lacks a section (it never returns), so the
    # sections a BVH file must have are looked for first.
    text = Path(path).read_text(errors="replace")
    missing = [key for key in ("HIERARCHY", "ROOT", "MOTION", "Frames:", "Frame Time:") if key not in text]
    if missing or not text.lstrip().startswith("HIERARCHY"):
        raise MocapError(
            f"{source}: not a BVH file (it must start with HIERARCHY; lacks {', '.join(missing) or 'that'})"
        )
    try:
        container = bvhio.readAsBvh(source)
        root = bvhio.readAsHierarchy(source)
    except Exception as err:  # bvhio raises bare exceptions with the line it stopped at
        raise MocapError(f"{source}: not a BVH file bvhio can read ({type(err).__name__}: {err})") from None
    frames = int(container.FrameCount or 0)
    frame_s = float(container.FrameTime or 0.0)
    if frames < 2 or not (0.0 < frame_s < 1.0):
        raise MocapError(f"{source}: needs at least 2 frames and a frame time in (0, 1) s, got {frames}, {frame_s}")
    layout = [j for j, _, _ in root.layout()]
    names = [j.Name for j in layout]
    parents = tuple(
        names.index(j.Parent.Name) if j.Parent is not None and j.Parent.Name in names else -1 for j in layout
    )
    chest = _find(names, CHEST_NAMES, "chest", source)
    bones = {side: [_find(names, opts, f"{side} arm", source) for opts in BONE_NAMES[side]] for side in BONE_NAMES}
    positions = np.empty((frames + 1, len(layout), 3))
    chest_rot = np.empty((frames + 1, 3, 3))
    for f in range(frames + 1):  # every frame, then the rest pose
        if f < frames:
            root.loadPose(f)
        else:
            root.loadRestPose()
        for k, j in enumerate(layout):
            p = j.PositionWorld
            positions[f, k] = BVH_TO_ROBOT @ np.array([p.x, p.y, p.z]) * unit_m
        q = layout[chest].RotationWorld
        chest_rot[f] = BVH_TO_ROBOT @ np.array(pin.Quaternion(q.w, q.x, q.y, q.z).toRotationMatrix()) @ BVH_TO_ROBOT.T
    directions, rest = {}, {}
    for side, (up, low, hand) in bones.items():
        segs = np.stack([positions[:, low] - positions[:, up], positions[:, hand] - positions[:, low]], axis=1)
        lengths = np.linalg.norm(segs, axis=2, keepdims=True)
        if np.any(lengths < 1e-6):
            raise MocapError(f"{source}: the {side} arm has a bone of zero length")
        local = np.einsum("fji,fsj->fsi", chest_rot, segs / lengths)  # into the chest's frame
        directions[side], rest[side] = local[:frames], local[frames]
    return HumanClip(source, frame_s, tuple(names), parents, positions[:frames], directions, rest)


def _rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation taking unit vector a onto unit vector b."""
    return pin.Quaternion.FromTwoVectors(a, b).toRotationMatrix()


@dataclass
class FilterReport:
    """How faithfully the robot follows the mapped motion, and why it does not where it does not."""

    frames: int = 0
    clipped: Counter = field(default_factory=Counter)  # joint -> frames its mapped angle was outside its range
    shaped: Counter = field(default_factory=Counter)  # reason -> frames moved back towards the last played
    refused: Counter = field(default_factory=Counter)  # reason -> frames not played (the last one held)
    rms_error_deg: dict[str, float] = field(default_factory=dict)  # joint -> played against mapped
    settling_frames: int = 0  # played after the clip's end, on to rest at its last posture
    settling_problems: int = 0

    def as_dict(self) -> dict[str, object]:
        return {
            "frames": self.frames,
            "frames_shaped": sum(self.shaped.values()),
            "frames_refused": sum(self.refused.values()),
            "shaped_by_reason": dict(self.shaped),
            "refused_by_reason": dict(self.refused),
            "clipped_to_range_by_joint": dict(self.clipped),
            "rms_error_deg_by_joint": {k: round(v, 2) for k, v in self.rms_error_deg.items()},
            "settling_frames": self.settling_frames,
        }


@dataclass(frozen=True)
class MappedMotion:
    """The arms' joints each frame: as mapped from the person, and as they will be played."""

    frame_s: float
    joint_names: tuple[str, ...]
    mapped: np.ndarray  # (F, k) rad
    played: np.ndarray  # (F + settling, k) rad: the clip's frames, then on to rest
    report: FilterReport


class MocapRetargeter:
    """Maps a clip's arms onto the robot and filters the motion by the supervisor's checks."""

    def __init__(self, robot: RobotModel, checks: BodyChecks | None = None):
        self.robot = robot
        self.checks = checks if checks is not None else BodyChecks(robot)
        self._data = robot.model.createData()
        self._frames = {s: [robot.model.getFrameId(n) for n in names] for s, names in ROBOT_POINTS.items()}
        self.joint_names = tuple(j for s in ("right", "left") for j in ARM_JOINTS[s])
        info = [robot.joints[j] for j in self.joint_names]
        self._lower = np.array([j.lower for j in info])
        self._upper = np.array([j.upper for j in info])
        # A clip plays within the joints' ordinary limits (the supervisor's trajectory generation's:
        # 8 rad/s^2 for an arm), not a throw's: a person's arm swings faster than a 40 kg robot's
        # should, and frames 33 ms apart joined by a spline would overshoot tighter bounds.
        limits = limits_from_mjcf(robot.mjcf_path, self.joint_names)
        self._vmax = SPEED_SHARE * np.asarray(limits.v_max)
        self._accel = np.asarray(limits.a_max)
        self._v_idx = np.array([j.v_indices[0] for j in info])

    def _directions(self, q: np.ndarray, side: str) -> np.ndarray:
        pin.framesForwardKinematics(self.robot.model, self._data, q)
        s, e, w = (self._data.oMf[f].translation for f in self._frames[side])
        torso = self._data.oMf[self.robot.model.getFrameId("Body_Torso")].rotation
        segs = np.stack([e - s, w - e])
        return (segs / np.linalg.norm(segs, axis=1, keepdims=True)) @ torso

    def map_clip(self, clip: HumanClip, stand: Stand) -> tuple[np.ndarray, Counter]:
        """(F, k) arm joints whose directions best match the person's each frame, and per joint
        the frames whose least-squares answer sat on a joint limit (the human went further)."""
        out = np.empty((clip.frames, len(self.joint_names)))
        clipped: Counter = Counter()
        seed = {j: stand.posture.get(j, 0.0) for j in self.joint_names}
        base = self.checks.configuration(stand, {})
        home = self.checks.configuration(stand, {j: HOME_POSTURE.get(j, 0.0) for j in self.joint_names})
        for side in ("right", "left"):
            names = ARM_JOINTS[side]
            cols = [self.joint_names.index(j) for j in names]
            q_idx = [self.robot.joints[j].q_indices[0] for j in names]
            lo, hi = self._lower[cols], self._upper[cols]
            x = np.clip(np.array([seed[j] for j in names]), lo, hi)
            # The offsets: the person's rest pose (arms hanging) is the robot's home posture,
            # each bone's direction turned by the rotation that takes the one onto the other.
            robot_rest = self._directions(home, side)
            rest = np.array([HOME_POSTURE.get(j, 0.0) for j in names])
            offsets = [_rotation_between(clip.rest[side][b], robot_rest[b]) for b in range(2)]
            for f in range(clip.frames):
                want = np.stack([offsets[b] @ clip.directions[side][f, b] for b in range(2)])

                def residual(v: np.ndarray, want=want, side=side, q_idx=q_idx, rest=rest) -> np.ndarray:
                    q = base.copy()
                    q[q_idx] = v
                    return np.concatenate([(self._directions(q, side) - want).ravel(), PREFER_HOME * (v - rest)])

                x = least_squares(residual, x, bounds=(lo, hi), xtol=1e-6, max_nfev=60).x
                out[f, cols] = x
                for j, v, a, b in zip(names, x, lo, hi, strict=True):
                    if min(v - a, b - v) < 1e-4:
                        clipped[j] += 1
        return out, clipped

    def filter(self, mapped: np.ndarray, frame_s: float, stand: Stand) -> tuple[np.ndarray, FilterReport]:
        """The frames as they will be played, each within the stream's bounds and the supervisor's checks."""
        report = FilterReport(frames=len(mapped))
        names = self.joint_names
        prev = np.array([stand.posture.get(j, 0.0) for j in names])
        prev_v = np.zeros_like(prev)
        prev_q = self.checks.configuration(stand, dict(zip(names, prev, strict=True)))
        # After the clip, frames on to its last posture until at rest: a stream that ends moving
        # is stopped where it is, which no motor can do.
        targets = list(mapped) + [mapped[-1]] * SETTLE_FRAMES_MAX
        out = []
        for f, target in enumerate(targets):
            if f >= len(mapped) and np.max(np.abs(prev_v)) < 1e-3 and np.max(np.abs(target - prev)) < 1e-4:
                break
            step = target - prev
            # The joints' limits: speed (no faster than the joint can still stop from on the
            # target), then the change of speed from the frame before.
            cap = np.minimum(self._vmax, np.sqrt(2.0 * self._accel * np.abs(step)))
            v = np.clip(step / frame_s, -cap, cap)
            v = np.clip(v, prev_v - self._accel * frame_s, prev_v + self._accel * frame_s)
            bounded = prev + v * frame_s
            if f < len(mapped) and np.max(np.abs(bounded - target)) > 1e-9:
                report.shaped["over a joint's speed or acceleration limit"] += 1
            candidate, first, alpha = bounded, None, 1.0
            for _ in range(BISECTIONS + 1):
                posture = dict(zip(names, map(float, candidate), strict=True))
                q = self.checks.configuration(stand, posture)
                v_here = (candidate - prev) / frame_s
                why = self._problem(prev_q, q, stand, posture, v_here, (v_here - prev_v) / frame_s)
                if why is None:
                    break
                first = first or why
                alpha /= 2.0
                candidate = prev + alpha * (bounded - prev)
            if why is not None:
                report.refused[first] += 1
                candidate = prev
            elif first is not None:
                report.shaped[first] += 1
            if f >= len(mapped) and first is not None:
                report.settling_problems += 1
            out.append(candidate)
            prev_v = (candidate - prev) / frame_s
            prev = candidate
            prev_q = self.checks.configuration(stand, dict(zip(names, map(float, prev), strict=True)))
        played = np.array(out)
        report.settling_frames = len(played) - len(mapped)
        err = np.degrees(np.sqrt(np.mean((played[: len(mapped)] - mapped) ** 2, axis=0)))
        report.rms_error_deg = {j: float(e) for j, e in zip(names, err, strict=True)}
        return played, report

    def _problem(
        self, prev_q: np.ndarray, q: np.ndarray, stand: Stand, posture: dict[str, float], v: np.ndarray, a: np.ndarray
    ) -> str | None:
        """Why the supervisor would refuse this frame: self-collision on the move to it, the static
        checks, and the ZMP and torques of the motion through it (the frame's speed and its change)."""
        hit = self.checks.guard.check_motion(prev_q, q)
        if hit is not None:
            return f"{hit[1][0]} and {hit[1][1]} would collide"
        problem = self.checks.posture_problem(stand, posture)
        if problem is not None:
            return problem.split(" (")[0].split(": ")[0]
        nv = self.robot.model.nv
        vq, aq = np.zeros(nv), np.zeros(nv)
        vq[self._v_idx], aq[self._v_idx] = v, a
        balance = self.checks.balance
        vq, aq = balance.supported_motion(q, vq, aq, stand.feet)
        if balance.refusal(balance.check(q, vq, aq, stand.feet)) is not None:
            return "the motion's ZMP would leave the support polygon"
        if not self.checks.torque.torques(q, vq, aq, stand.feet).within_limits:
            return "the motion would need more than a motor's allowed torque"
        return None

    def retarget(self, clip: HumanClip, stand: Stand) -> MappedMotion:
        mapped, clipped = self.map_clip(clip, stand)
        played, report = self.filter(mapped, clip.frame_s, stand)
        report.clipped = clipped
        return MappedMotion(clip.frame_s, self.joint_names, mapped, played, report)


def resample(motion: MappedMotion, period_s: float) -> np.ndarray:
    """The played frames every `period_s` through a C2 cubic spline at rest at both ends, for a
    200 Hz stream: straight lines between frames would step the velocity at every frame."""
    t = motion.frame_s * np.arange(len(motion.played))
    spline = CubicSpline(t, motion.played, axis=0, bc_type="clamped")
    return spline(period_s * np.arange(int(math.floor(t[-1] / period_s)) + 1))
