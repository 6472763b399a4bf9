"""What a mission run logs to rerun, beyond the bodies: the tree, the camera, balance and the robot's state.

- `TreeView`: the behaviour tree as a graph (`tree`), each node coloured by its status, re-logged
  at every transition, and the transitions as text (`log/tree`);
- `CameraView`: each frame perception used (`camera/image`) with the detection drawn on it (the rim
  or the lever projected back into the image) and its verdict as text;
- `ObstacleView`: what perception's obstacle map holds (`world/perceived_obstacles`, voxels as
  points), in the 3D world where the robot's odometry places them;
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
from executive.recording import Recording
from perception.valve_detector import LeverDetection, WheelDetection
from lowlevel.joints import JOINT_SLOTS
from lowlevel.ref_filter import RefFilterConfig
from lowlevel.messages import BUS_LOWER, BUS_UPPER, FT_LEFT_FOOT, FT_RIGHT_FOOT, HUBO_STATE, read_state
from sim_worlds.referee import Referee
from sim_worlds.rerun_bodies import TIMELINE
from supervisor.answer_log import AnswerLog
from supervisor.requests import GROUPS, Verdict

STATUS_COLOURS = {"INVALID": (150, 150, 150), "RUNNING": (240, 190, 40), "SUCCESS": (60, 180, 75),
                  "FAILURE": (220, 50, 47)}
_LEVEL = {"SUCCESS": "INFO", "RUNNING": "DEBUG", "FAILURE": "WARN", "INVALID": "DEBUG"}


def _tree_layout(root: py_trees.behaviour.Behaviour) -> tuple[list[str], list[tuple[float, float]], list[tuple[str, str]]]:
    """Node names, positions (leaves spread along x, depth down y) and parent->child edges."""
    names, positions, edges = [], [], []
    next_x = [0.0]

    def place(node, depth: int) -> float:
        kids = list(node.children)
        xs = [place(c, depth + 1) for c in kids]
        x = sum(xs) / len(xs) if xs else next_x[0]
        if not xs:
            next_x[0] += 160.0
        names.append(node.name)
        positions.append((x, depth * 110.0))
        edges.extend((node.name, c.name) for c in kids)
        return x

    place(root, 0)
    return names, positions, edges


class TreeView:
    def __init__(self, recording: Recording, root: py_trees.behaviour.Behaviour):
        self._rec = recording
        self._names, positions, edges = _tree_layout(root)
        self._status = dict.fromkeys(self._names, "INVALID")
        self._rec.stream.log("tree", rr.GraphEdges(edges, graph_type="directed"), static=True)
        self._positions = positions
        self._log(0.0)

    def _log(self, now_s: float) -> None:
        s = self._rec.stream
        s.set_time(TIMELINE, duration=now_s)
        s.log("tree", rr.GraphNodes(self._names, positions=self._positions,
                                    labels=[f"{n}\n{self._status[n].lower()}" for n in self._names],
                                    colors=[STATUS_COLOURS[self._status[n]] for n in self._names]))

    def on_transition(self, t: Transition) -> None:
        self._status[t.node] = t.new
        self._log(t.time_s)
        text = f"{t.node}: {t.old.lower()} -> {t.new.lower()}" + (f" ({t.message})" if t.message else "")
        self._rec.stream.log("log/tree", rr.TextLog(text, level=_LEVEL[t.new]))


class CameraView:
    """Logs each new frame perception used, with its detection; a component at perception's rate."""

    name = "camera_view"

    def __init__(self, recording: Recording, perception):
        self._rec, self._p = recording, perception
        self._last_seq = -1

    def step(self, now_s: float) -> None:
        frame = self._p.last_frame
        if frame is None or frame.seq == self._last_seq:
            return
        self._last_seq = frame.seq
        s = self._rec.stream
        s.set_time(TIMELINE, duration=frame.time_s)
        s.log("camera/image", rr.Image(frame.rgb))
        det = self._p.last_detection
        strips, label, colour = self.outline(frame, self._p.last_pose, det)
        # The verdict goes to the text log: a label on the image would hide the wheel's hub.
        s.log("camera/image/detection", rr.LineStrips2D(strips, colors=colour, radii=1.5) if strips
              else rr.Clear(recursive=False))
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
    """Logs the obstacle map's occupied voxels when their count changes; a component at a slow rate.

    The map is in the odometry frame; `T_world_odom` (4x4: the robot's spawn stance) puts it in
    the world the bodies are drawn in, so odometry drift shows as the voxels' offset from the
    things they stand for."""

    name = "obstacle_view"

    def __init__(self, recording: Recording, perception, T_world_odom: np.ndarray):
        self._rec, self._p = recording, perception
        self._T = np.asarray(T_world_odom, float)
        self._count = -1

    def step(self, now_s: float) -> None:
        m = self._p.obstacles
        if len(m) == self._count:
            return
        self._count = len(m)
        pts = m.occupied() @ self._T[:3, :3].T + self._T[:3, 3]
        s = self._rec.stream
        s.set_time(TIMELINE, duration=now_s)
        s.log("world/perceived_obstacles", rr.Points3D(pts, radii=0.5 * m.config.voxel_m, colors=(235, 130, 40)))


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
            s.log("log/referee", rr.TextLog(f"at the force limit (simulator truth): {', '.join(sorted(now))}",
                                            level="WARN"))
        self._limited_seen, self._limited_now = dict(limited), now
        com = truth.com
        s.log("world/balance/com", rr.Points3D([[com[0], com[1], 0.002]], radii=0.015, colors=(40, 120, 240),
                                                labels="COM"))
        if truth.cop is not None:
            s.log("world/balance/zmp", rr.Points3D([[truth.cop[0], truth.cop[1], 0.003]], radii=0.012,
                                                    colors=(240, 120, 40), labels="ZMP"))
        if truth.support_polygon is not None:
            poly = np.vstack([truth.support_polygon, truth.support_polygon[:1]])
            s.log("world/balance/support", rr.LineStrips3D([np.c_[poly, np.full(len(poly), 0.002)]],
                                                           colors=(60, 180, 75), radii=0.003))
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
        self._slots = {g: np.array([JOINT_SLOTS[j] for j in joints]) for g, joints in GROUPS.items()
                       if not g.endswith("_hand")}
        self._vetoes_seen = 0

    def step(self, now_s: float) -> None:
        state = read_state(self._ch)
        if state is not None and now_s >= RefFilterConfig().startup_hold_s:  # refs mean nothing before
            err = np.abs(state["joint"]["ref"] - state["joint"]["pos"])
            for group, slots in self._slots.items():
                self._rec.scalar(f"metrics/tracking_error_deg/{group}", now_s, math.degrees(float(err[slots].max())))
            for bus, name in ((BUS_LOWER, "lower"), (BUS_UPPER, "upper")):
                self._rec.scalar(f"metrics/bus_utilisation_pct/{name}", now_s,
                                 100.0 * float(state["bus"][bus]["utilisation"]))
            # what the supervisor counts a foot in contact by (its FT normal force against the
            # contact threshold): a sole unloading below it shrinks the support polygon to the other
            for slot, name in ((FT_RIGHT_FOOT, "right"), (FT_LEFT_FOOT, "left")):
                self._rec.scalar(f"metrics/foot_load_n/{name}", now_s, float(state["ft"][slot]["fz"]))
        stats = self._sup.stats
        s = self._rec.stream
        s.set_time(TIMELINE, duration=now_s)
        for a in self._answers.new():
            if a.verdict is not Verdict.ACCEPTED:
                s.log("log/supervisor", rr.TextLog(f"{a.requester}: {a}",
                                                   level="WARN" if a.verdict is Verdict.REFUSED else "INFO"))
        if stats.vetoed_references > self._vetoes_seen:
            self._vetoes_seen = stats.vetoed_references
            s.log("log/supervisor", rr.TextLog(f"reference vetoed: {stats.last_veto}", level="WARN"))
