"""A joint-space path for the arm between two postures that keeps it clear of what is around it
and of the body: RRT-Connect (Kuffner and LaValle, 2000), then shortcuts.

`timed` then times such a path for the supervisor: each line a rest-to-rest quintic within the
joints' speed, acceleration and jerk limits (scaled), sampled densely, so that the arm follows the
straight joint-space lines the path was judged by rather than cutting their corners.

For the moves no straight line or pulled-back via point serves: an arm wound up by a full turn of
a wheel (the shoulder's yaw at its limit) that swings its hand sideways into whatever stands
beside the valve on the straight way home, and folds its wrist into the torso on any straight
pull-back; and for a hand still at the rim, which no straight back-off frees. Every edge is a
straight joint-space line, judged by `motion.clearance.sweep` against the surroundings (the valve's
estimate and the obstacle map) and by the supervisor's own checks (`motion.body_checks`: the
self-collision guard on the whole line, static balance and holding torque along it), so that the
supervisor never refuses what was planned; the result is the list of postures to send as one
trajectory. A start nearer the surroundings than the clearance asked (a hand just let go of the
rim) may only leave them: inside the clearance every edge ends no nearer than it starts, and
comes no nearer on the way than that less LEAVE_SLACK_M.

It plans only: it sends nothing and reads no simulator state. The search is seeded, so the same
scene gives the same path.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from motion.body_checks import BodyChecks, Stand
from motion.clearance import Solid, sweep
from motion.ik import IKModel
from motion.keyframes import DEFAULT_PERIOD_S, QuinticSpline
from supervisor.otg import JointLimits
from supervisor.requests import MAX_POINTS
from supervisor.robot_model import RobotModel


@dataclass(frozen=True)
class PathRequest:
    """What to plan: from `start` to `goal` (joints by name; `joints` are the ones the path moves,
    the others keep their start values until the last posture) keeping `clearance_m` from `solid`
    (the IK's robot frame), the robot standing as `stand` says (None: on both feet, level, the
    start's other joints)."""

    start: Mapping[str, float]
    goal: Mapping[str, float]
    joints: tuple[str, ...]
    solid: Solid
    clearance_m: float
    step_rad: float = 0.35  # longest edge, the largest joint change
    max_edges: int = 1500  # edges judged before giving up (5-10 ms each with an obstacle map)
    seed: int = 0
    stand: Stand | None = None


@dataclass(frozen=True)
class PathResult:
    """The path's postures after the start (the goal last), or None with why not; edges judged."""

    postures: list[dict[str, float]] | None
    edges_checked: int
    why: str = ""


#: Random shortcuts tried across a found path.
SHORTCUT_TRIES = 40
#: Inside the clearance an edge may come this much nearer on the way than it starts (m): the
#: sweep's samples of a hand turning away from a rim it is beside dip a few mm before they rise.
LEAVE_SLACK_M = 0.005


class ArmPathPlanner:
    """RRT-Connect over the requested joints, each edge judged before it joins a tree: `plan` runs
    a search to its end, `search` gives one to advance a few edges at a time (a skill's ticks)."""

    def __init__(self, robot: RobotModel, ik_model: IKModel, hand: str = "right", body: BodyChecks | None = None):
        self.robot = robot
        self.ik_model = ik_model
        self.hand = hand
        self.body = body if body is not None else BodyChecks(robot)
        self.data = robot.model.createData()  # the sweeps' own

    def search(self, req: PathRequest) -> PathSearch:
        """A search for `req`, not yet started (a bad request raises ValueError here)."""
        return PathSearch(self, req)

    def plan(self, req: PathRequest) -> PathResult:
        search = self.search(req)
        while (result := search.step(req.max_edges)) is None:
            pass
        return result


class PathSearch:
    """One RRT-Connect search, advanced by `step` about `edges` judged edges at a time (a connect
    runs on to where it is blocked, and a shortcut is judged whole, so a step may judge a few more):
    each edge costs a sweep and the supervisor's checks, 5-10 ms with an obstacle map, and a whole
    search of a thousand edges inside one tick would stall a real-time executive for seconds."""

    def __init__(self, planner: ArmPathPlanner, req: PathRequest):
        robot = planner.robot
        unknown = [j for j in req.joints if j not in robot.joints]
        if unknown:
            raise ValueError(f"arm path: unknown joints {unknown}")
        missing = sorted(j for j in req.joints if j not in req.start or j not in req.goal)
        if missing:
            raise ValueError(f"arm path: the start or the goal does not give {missing}")
        if not req.step_rad > 0.0 or req.max_edges < 1:
            raise ValueError(
                f"arm path: step_rad must be positive and max_edges at least 1, got {req.step_rad}, {req.max_edges}"
            )
        self._planner, self._req, self._checked = planner, req, 0
        self._lo = np.array([robot.joints[j].lower for j in req.joints])
        self._hi = np.array([robot.joints[j].upper for j in req.joints])
        self._a = np.clip([req.start[j] for j in req.joints], self._lo, self._hi)
        self._b = np.clip([req.goal[j] for j in req.joints], self._lo, self._hi)
        self._rng = np.random.default_rng(req.seed)
        self._stand = req.stand if req.stand is not None else Stand(dict(req.start))
        self._floor: float | None = None  # the clearance the start has, once judged
        self._trees: tuple[tuple[list, list], tuple[list, list]] | None = None
        self._found: list[np.ndarray] | None = None  # the trees' path, being shortcut
        self._shortcuts_left = SHORTCUT_TRIES
        self.result: PathResult | None = None

    @property
    def edges_checked(self) -> int:
        return self._checked

    def step(self, edges: int) -> PathResult | None:
        """Judge about `edges` more edges; the result once the search has ended, else None. The
        shortcuts of a found path are judged within the same budget, a try at a time."""
        if self.result is not None:
            return self.result
        budget = self._checked + max(1, edges)
        if self._trees is None:
            self.result = self._ends()
            if self.result is not None:
                return self.result
            self._trees = ([self._a], [-1]), ([self._b], [-1])  # nodes and parent indices
        while self._found is None and self._checked < min(budget, self._req.max_edges):
            grown, other = self._trees
            new = self._extend(grown, self._rng.uniform(self._lo, self._hi))
            if new is not None:
                joined = self._connect(other, grown[0][new])
                if joined is not None:
                    path = self._path(grown, new)[::-1] + self._path(other, joined)
                    # grown from the goal: the path runs goal -> start
                    self._found = path[::-1] if grown[0][0] is not self._a else path
                    break
            self._trees = self._trees[::-1]
        if self._found is None:
            if self._checked >= self._req.max_edges:
                self.result = PathResult(None, self._checked, f"no path found in {self._req.max_edges} judged edges")
            return self.result
        while self._shortcuts_left > 0 and self._checked < budget:
            self._shortcut_once()
        if self._shortcuts_left > 0:
            return None
        path = self._found
        self.result = PathResult(
            [self._posture(q, last=k == len(path) - 2) for k, q in enumerate(path[1:])], self._checked
        )
        return self.result

    def _ends(self) -> PathResult | None:
        """The search's first step: its end if the start or the goal is not clear (the start may
        be within the clearance, to leave it), or the straight line is; None when there is a search
        to run."""
        for name, q in (("start", self._a), ("goal", self._b)):
            problem = self._posture_problem(q, need_clearance=name == "goal")
            if problem is not None:
                return PathResult(None, self._checked, f"the {name} itself {problem}")
        self._floor = self._clearance(self._a)
        if self._edge_ok(self._a, self._b):
            return PathResult([self._posture(self._b, last=True)], self._checked)
        return None

    # --- the search ----------------------------------------------------------------------------

    def _steer(self, q: np.ndarray, target: np.ndarray) -> np.ndarray:
        d = target - q
        n = float(np.max(np.abs(d)))
        return target if n <= self._req.step_rad else q + d * (self._req.step_rad / n)

    def _nearest(self, tree: tuple[list, list], target: np.ndarray) -> int:
        return int(np.argmin([np.max(np.abs(n - target)) for n in tree[0]]))

    def _extend(self, tree: tuple[list, list], target: np.ndarray) -> int | None:
        near = self._nearest(tree, target)
        q = self._steer(tree[0][near], target)
        if not self._tree_edge_ok(tree, tree[0][near], q):
            return None
        tree[0].append(q)
        tree[1].append(near)
        return len(tree[0]) - 1

    def _connect(self, tree: tuple[list, list], target: np.ndarray) -> int | None:
        """Grow `tree` straight towards `target` until it gets there (its index) or is blocked (None)."""
        k = self._nearest(tree, target)
        while self._checked < self._req.max_edges:
            q = self._steer(tree[0][k], target)
            if not self._tree_edge_ok(tree, tree[0][k], q):
                return None
            tree[0].append(q)
            tree[1].append(k)
            k = len(tree[0]) - 1
            if q is target:
                return k
        return None

    @staticmethod
    def _path(tree: tuple[list, list], k: int) -> list[np.ndarray]:
        """From node k back to the tree's root."""
        out = []
        while k >= 0:
            out.append(tree[0][k])
            k = tree[1][k]
        return out

    def _shortcut_once(self) -> None:
        """One try at a straight line across the found path where it is clear: a random tree's
        zigzags out, SHORTCUT_TRIES times."""
        self._shortcuts_left -= 1
        path = self._found
        if len(path) < 3:
            self._shortcuts_left = 0
            return
        i, j = sorted(self._rng.choice(len(path), 2, replace=False))
        if j - i > 1 and self._edge_ok(path[i], path[j]):
            self._found = path[: i + 1] + path[j:]

    # --- judging -------------------------------------------------------------------------------

    def _posture(self, q: np.ndarray, last: bool = False) -> dict[str, float]:
        base = self._req.goal if last else self._req.start
        return {**base, **dict(zip(self._req.joints, map(float, q), strict=False))}

    def _clearance(self, q: np.ndarray) -> float:
        pl, p = self._planner, self._posture(q)
        return sweep(pl.robot, pl.ik_model, p, p, self._req.solid, pl.hand, samples=1, data=pl.data).clearance_m

    def _posture_problem(self, q: np.ndarray, need_clearance: bool) -> str | None:
        """Why a path could not start or end at q: within the clearance (if it must keep it), or refused
        by the supervisor's checks; None if it could."""
        if need_clearance and self._clearance(q) < self._req.clearance_m:
            return f"is within {self._req.clearance_m:g} m of the surroundings"
        problem = self._planner.body.posture_problem(self._stand, self._posture(q))
        return None if problem is None else f"would be refused: {problem}"

    def _tree_edge_ok(self, tree: tuple[list, list], parent: np.ndarray, child: np.ndarray) -> bool:
        """An edge of a tree judged in the path's direction: away from the root in the start's tree,
        towards it in the goal's."""
        return self._edge_ok(parent, child) if tree[0][0] is self._a else self._edge_ok(child, parent)

    def _edge_ok(self, a: np.ndarray, b: np.ndarray) -> bool:
        """Clear of the surroundings and accepted by the supervisor's checks on the straight line
        a -> b, in the path's direction (a long line, as the direct one or a shortcut is, judged in
        step_rad pieces so that its sweep samples stay dense: 25 samples over 0.35 rad are 0.015 rad
        apart). A piece that comes within the clearance must leave: start within it, end no nearer
        than it starts, and come no nearer than that on the way, less LEAVE_SLACK_M; and never
        nearer than the path's start does."""
        pl, req = self._planner, self._req
        n = max(1, int(np.ceil(np.max(np.abs(b - a)) / req.step_rad)))
        points = [a + (b - a) * k / n for k in range(n + 1)]
        for p, q in zip(points, points[1:], strict=False):
            self._checked += 1
            pa, pb = self._posture(p), self._posture(q)
            nearest = sweep(pl.robot, pl.ik_model, pa, pb, req.solid, pl.hand, data=pl.data).clearance_m
            if nearest < req.clearance_m:
                here = self._clearance(p)
                if not (
                    self._floor - LEAVE_SLACK_M <= here < req.clearance_m
                    and nearest >= here - LEAVE_SLACK_M
                    and self._clearance(q) >= here
                ):
                    return False
            if pl.body.motion_problem(self._stand, pa, pb) is not None:
                return False
        return True


#: Peaks of a rest-to-rest quintic over a distance D in a time T: speed 15/8 D/T, acceleration
#: 10/sqrt(3) D/T^2, jerk 60 D/T^3.
_QUINTIC_PEAKS = (15.0 / 8.0, 10.0 / math.sqrt(3.0), 60.0)


def timed(
    start: Mapping[str, float], postures: Sequence[Mapping[str, float]], limits: JointLimits, speed_scale: float
) -> tuple[list[float], list[dict[str, float]]]:
    """Times (s from now) and postures (the `limits`' joints, by name) for the path start ->
    postures, every line a rest-to-rest quintic at `speed_scale` of the joints' speed,
    acceleration and jerk limits, sampled every 20 ms at most (more coarsely only when one request
    could not hold that many points)."""
    if not 0.0 < speed_scale <= 1.0:
        raise ValueError(f"speed_scale must be in (0, 1], got {speed_scale!r}")
    names = limits.names
    values = np.array([[p[j] for j in names] for p in (start, *postures)])
    knots = [0.0]
    for d in np.abs(np.diff(values, axis=0)):
        v, a, j = (speed_scale * np.asarray(x) for x in (limits.v_max, limits.a_max, limits.j_max))
        kv, ka, kj = _QUINTIC_PEAKS
        t = max(
            float(np.max(kv * d / v)),
            float(np.max(np.sqrt(ka * d / a))),
            float(np.max(np.cbrt(kj * d / j))),
            DEFAULT_PERIOD_S,
        )
        knots.append(knots[-1] + t)
    spline = QuinticSpline(np.array(knots), values, np.zeros_like(values))
    n = min(MAX_POINTS, max(1, math.ceil(spline.duration_s / DEFAULT_PERIOD_S)))
    times = spline.duration_s * np.arange(1, n + 1) / n
    return times.tolist(), [dict(zip(names, map(float, row), strict=False)) for row in spline.evaluate(times)]
