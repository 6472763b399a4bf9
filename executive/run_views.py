"""What a mission run logs to rerun, beyond the bodies: the tree, the camera, balance and the robot's state.

- `TreeView`: the behaviour tree as an indented outline of graph nodes (`tree`), each labelled and
  coloured by its status, re-logged at every transition, and the transitions as text (`log/tree`);
- `CameraView`: each frame perception used (`camera/image`, JPEG) with the detection drawn on it
  (the rim or the lever projected back into the image) and its verdict as text;
- `ObstacleView`: what perception's obstacle map holds (`world/perceived_obstacles`, voxels as
  points, logged by blocks of space as they change), in the 3D world where the robot's odometry
  places them; the blueprint hides it until a person switches it on;
- `BalanceView`: the true COM (projected on the floor), centre of pressure and support polygon in
  the 3D world, and the supervisor's margins as time series;
- `StateView`: joint tracking error per group (reference - encoder) and CAN bus utilisation, from
  hubo-state (not the hands': their references are PWM duties), and the supervisor's decisions
  as text (`log/supervisor`).
They only observe and log; nothing here changes the run.
"""

from __future__ import annotations

import math

import numpy as np
import py_trees
import rerun as rr

from executive.executive import Transition
from executive.recording import OBSTACLES, Recording
from perception.valve_detector import LeverDetection, WheelDetection
from lowlevel.joints import JOINT_SLOTS
from lowlevel.ref_filter import RefFilterConfig
from lowlevel.messages import BUS_LOWER, BUS_UPPER, FT_LEFT_FOOT, FT_RIGHT_FOOT, HUBO_STATE, read_state
from sim_worlds.referee import Referee
from sim_worlds.rerun_bodies import TIMELINE
from supervisor.answer_log import AnswerLog
from supervisor.requests import GROUPS, Verdict

STATUS_COLOURS = {
    "INVALID": (150, 150, 150),
    "RUNNING": (240, 190, 40),
    "SUCCESS": (60, 180, 75),
    "FAILURE": (220, 50, 47),
}
_LEVEL = {"SUCCESS": "INFO", "RUNNING": "DEBUG", "FAILURE": "WARN", "INVALID": "DEBUG"}


TREE_ROW = 24.0  # graph units between rows of the tree view: a label's height and a small gap
TREE_INDENT = 30.0  # graph units a child's label starts right of its parent's
TREE_CHAR = 6.4  # graph units one character of a label takes (the viewer's label font)


def _tree_label(name: str, status: str) -> str:
    return f"{name}: {status.lower()}"  # every status is 7 letters: a node's label keeps its width


def _tree_layout(root: py_trees.behaviour.Behaviour) -> tuple[list[str], list[tuple[float, float]]]:
    """Node names and positions, laid out as an indented outline (py_trees' ascii tree): one row per
    node in depth-first order, each child's label starting an indent right of its parent's.

    A row per label keeps every label readable in a narrow panel whatever the tree's breadth (a
    layout with the leaves side by side shrinks the text as the tree grows wide), and the indent
    says who is whose child without edges, which would cross the labels between a parent and its
    later children. The viewer centres a label on its node, so a node sits half its label's width
    right of where the label starts."""
    names, positions = [], []

    def place(node, depth: int) -> None:
        width = TREE_CHAR * len(_tree_label(node.name, "INVALID"))
        names.append(node.name)
        positions.append((depth * TREE_INDENT + 0.5 * width, len(positions) * TREE_ROW))
        for child in node.children:
            place(child, depth + 1)

    place(root, 0)
    return names, positions


class TreeView:
    def __init__(self, recording: Recording, root: py_trees.behaviour.Behaviour):
        self._rec = recording
        self._names, self._positions = _tree_layout(root)
        self._status = dict.fromkeys(self._names, "INVALID")
        self._log(0.0)

    def _log(self, now_s: float) -> None:
        s = self._rec.stream
        s.set_time(TIMELINE, duration=now_s)
        s.log(
            "tree",
            rr.GraphNodes(
                self._names,
                positions=self._positions,
                labels=[_tree_label(n, self._status[n]) for n in self._names],
                colors=[STATUS_COLOURS[self._status[n]] for n in self._names],
            ),
        )

    def on_transition(self, t: Transition) -> None:
        self._status[t.node] = t.new
        self._log(t.time_s)
        text = f"{t.node}: {t.old.lower()} -> {t.new.lower()}" + (f" ({t.message})" if t.message else "")
        self._rec.stream.log("log/tree", rr.TextLog(text, level=_LEVEL[t.new]))


class CameraView:
    """Logs each new frame perception used, with its detection; a component at perception's rate.

    Frames go out as JPEG (`jpeg_quality`): a tenth of the raw RGB's size or less at the default,
    with the wheel's rim and spokes and the distractors' edges still sharp to the eye."""

    name = "camera_view"

    def __init__(self, recording: Recording, perception, jpeg_quality: int = 85):
        if not (isinstance(jpeg_quality, int) and 1 <= jpeg_quality <= 100):
            raise ValueError(f"CameraView: jpeg_quality must be an integer in 1..100, got {jpeg_quality!r}")
        self._rec, self._p = recording, perception
        self._quality = jpeg_quality
        self._last_seq = -1

    def step(self, now_s: float) -> None:
        frame = self._p.last_frame
        if frame is None or frame.seq == self._last_seq:
            return
        self._last_seq = frame.seq
        s = self._rec.stream
        s.set_time(TIMELINE, duration=frame.time_s)
        s.log("camera/image", rr.Image(frame.rgb).compress(jpeg_quality=self._quality))
        det = self._p.last_detection
        strips, label, colour = self.outline(frame, self._p.last_pose, det)
        # The verdict goes to the text log: a label on the image would hide the wheel's hub.
        s.log(
            "camera/image/detection",
            rr.LineStrips2D(strips, colors=colour, radii=1.5) if strips else rr.Clear(recursive=False),
        )
        s.log("camera/verdict", rr.TextLog(label))

    @staticmethod
    def outline(frame, T_world_camera: np.ndarray | None, det) -> tuple[list[np.ndarray], str, tuple[int, int, int]]:
        """The detection drawn on `frame`, whose camera perception placed at `T_world_camera` (its
        own estimate, as the detection's pose is: frames carry no pose)."""
        if not isinstance(det, (WheelDetection, LeverDetection)):
            return [], f"not found: {getattr(det, 'reason', 'no detection yet')}", (220, 50, 47)
        kind = det.kind
        if T_world_camera is None:
            return [], f"{kind}: no camera pose to draw it with", (60, 180, 75)
        # The detection's camera frame into this frame's.
        T = np.linalg.inv(np.asarray(T_world_camera, float)) @ det.T_world_camera
        k = frame.intrinsics
        if kind == "wheel":
            n = det.normal / np.linalg.norm(det.normal)
            a = np.cross(n, [0.0, 1.0, 0.0]) if abs(n[1]) < 0.9 else np.cross(n, [1.0, 0.0, 0.0])
            a /= np.linalg.norm(a)
            b = np.cross(n, a)
            th = np.linspace(0.0, 2.0 * math.pi, 49)
            pts = det.centre + det.radius_m * (np.outer(np.cos(th), a) + np.outer(np.sin(th), b))
            label = f"wheel r={det.radius_m * 100:.1f} cm, conf {det.confidence:.2f}"
        else:
            pts = np.array([det.pivot, det.pivot + det.length_m * det.direction])
            label = f"lever {math.degrees(det.angle_rad):.0f} deg, conf {det.confidence:.2f}"
        pts = (T[:3, :3] @ pts.T).T + T[:3, 3]
        pts = pts[pts[:, 2] > 0.05]
        if len(pts) < 2:
            return [], label, (60, 180, 75)
        return [k.project(pts)], label, (60, 180, 75)


class ObstacleView:
    """Logs the obstacle map's occupied voxels, block by block, each block when it changes; a
    component at a slow rate.

    The map is in the odometry frame; `T_world_odom` (4x4: the robot's spawn stance) puts it in
    the world the bodies are drawn in, so odometry drift shows as the voxels' offset from the
    things they stand for. The map is cut into cubes of `block_m` (`world/perceived_obstacles/<block>`):
    a wall seen once is logged once, not again each time a stray voxel elsewhere joins the map,
    and a block the map empties is cleared. Rerun shows the latest state of every block, so the
    view is the whole map at any time."""

    name = "obstacle_view"

    def __init__(self, recording: Recording, perception, T_world_odom: np.ndarray, block_m: float = 0.6):
        if not (math.isfinite(block_m) and block_m > 0.0):
            raise ValueError(f"ObstacleView: block_m must be a positive length in m, got {block_m!r}")
        self._rec, self._p = recording, perception
        self._T = np.asarray(T_world_odom, float)
        self._block_m = block_m
        self._logged: dict[str, int] = {}  # block entity -> digest of the voxels last logged there

    def step(self, now_s: float) -> None:
        m = self._p.obstacles
        pts = m.occupied()
        blocks = np.floor(pts / self._block_m).astype(np.int64)
        # sorted by block, then voxel: a block's digest depends only on the voxels in it
        order = np.lexsort((pts[:, 2], pts[:, 1], pts[:, 0], blocks[:, 2], blocks[:, 1], blocks[:, 0]))
        pts, blocks = pts[order], blocks[order]
        keys, starts = np.unique(blocks.reshape(-1, 3), axis=0, return_index=True)
        ends = np.r_[starts[1:], len(pts)] if len(pts) else starts
        s = self._rec.stream
        s.set_time(TIMELINE, duration=now_s)
        now: dict[str, int] = {}
        for (i, j, k), lo, hi in zip(keys, starts, ends, strict=True):
            path = f"{OBSTACLES}/x{i}_y{j}_z{k}"
            block = pts[lo:hi]
            now[path] = hash(block.tobytes())
            if self._logged.get(path) != now[path]:
                s.log(
                    path,
                    rr.Points3D(
                        block @ self._T[:3, :3].T + self._T[:3, 3], radii=0.3 * m.config.voxel_m, colors=(235, 130, 40)
                    ),
                )
        for path in self._logged.keys() - now.keys():
            s.log(path, rr.Clear(recursive=False))
        self._logged = now


class BalanceView:
    """True COM, CoP and support polygon in the 3D world; the supervisor's margins as series; the
    referee's torque-limit events as text, when they start."""

    name = "balance_view"

    def __init__(self, recording: Recording, referee: Referee, supervisor):
        self._rec, self._ref, self._sup = recording, referee, supervisor
        self._limited_seen: dict[str, int] = {}
        self._limited_now: set[str] = set()

    def step(self, now_s: float) -> None:
        truth = self._ref.latest
        if truth is None:
            return
        s = self._rec.stream
        s.set_time(TIMELINE, duration=now_s)
        limited = self._ref.torque_limit_actuators
        now = {a for a, n in limited.items() if n > self._limited_seen.get(a, 0)}
        if now - self._limited_now:
            s.log(
                "log/referee",
                rr.TextLog(f"at the force limit (simulator truth): {', '.join(sorted(now))}", level="WARN"),
            )
        self._limited_seen, self._limited_now = dict(limited), now
        com = truth.com
        s.log(
            "world/balance/com",
            rr.Points3D([[com[0], com[1], 0.002]], radii=0.015, colors=(40, 120, 240), labels="COM"),
        )
        if truth.cop is not None:
            s.log(
                "world/balance/zmp",
                rr.Points3D([[truth.cop[0], truth.cop[1], 0.003]], radii=0.012, colors=(240, 120, 40), labels="ZMP"),
            )
        if truth.support_polygon is not None:
            poly = np.vstack([truth.support_polygon, truth.support_polygon[:1]])
            s.log(
                "world/balance/support",
                rr.LineStrips3D([np.c_[poly, np.full(len(poly), 0.002)]], colors=(60, 180, 75), radii=0.003),
            )
        status = self._sup.status
        for key, path in (("com_margin_m", "com"), ("zmp_margin_m", "zmp")):
            value = float(status[key])
            if math.isfinite(value):
                self._rec.scalar(f"metrics/margin_m/{path}", now_s, value)
        if math.isfinite(truth.cop_margin_m):
            self._rec.scalar("metrics/margin_m/true_zmp", now_s, truth.cop_margin_m)


class StateView:
    """Joint tracking error per group and bus utilisation from hubo-state; supervisor decisions as text."""

    name = "state_view"

    def __init__(self, recording: Recording, namespace, supervisor):
        self._rec, self._sup = recording, supervisor
        self._ch = namespace.open(HUBO_STATE)
        self._answers = AnswerLog(namespace)
        # The hands' references are PWM duties, not positions: no tracking error to speak of.
        self._slots = {
            g: np.array([JOINT_SLOTS[j] for j in joints]) for g, joints in GROUPS.items() if not g.endswith("_hand")
        }
        self._vetoes_seen = 0

    def step(self, now_s: float) -> None:
        state = read_state(self._ch)
        if state is not None and now_s >= RefFilterConfig().startup_hold_s:  # refs mean nothing before
            err = np.abs(state["joint"]["ref"] - state["joint"]["pos"])
            for group, slots in self._slots.items():
                self._rec.scalar(f"metrics/tracking_error_deg/{group}", now_s, math.degrees(float(err[slots].max())))
            for bus, name in ((BUS_LOWER, "lower"), (BUS_UPPER, "upper")):
                self._rec.scalar(
                    f"metrics/bus_utilisation_pct/{name}", now_s, 100.0 * float(state["bus"][bus]["utilisation"])
                )
            # what the supervisor counts a foot in contact by (its FT normal force against the
            # contact threshold): a sole unloading below it shrinks the support polygon to the other
            for slot, name in ((FT_RIGHT_FOOT, "right"), (FT_LEFT_FOOT, "left")):
                self._rec.scalar(f"metrics/foot_load_n/{name}", now_s, float(state["ft"][slot]["fz"]))
        stats = self._sup.stats
        s = self._rec.stream
        s.set_time(TIMELINE, duration=now_s)
        for a in self._answers.new():
            if a.verdict is not Verdict.ACCEPTED:
                s.log(
                    "log/supervisor",
                    rr.TextLog(f"{a.requester}: {a}", level="WARN" if a.verdict is Verdict.REFUSED else "INFO"),
                )
        if stats.vetoed_references > self._vetoes_seen:
            self._vetoes_seen = stats.vetoed_references
            s.log("log/supervisor", rr.TextLog(f"reference vetoed: {stats.last_veto}", level="WARN"))
