"""How the open hand gets from the rim it let go of to the home posture: the plan `skills.release`
sends, made of moves the supervisor will accept.

Every move is judged before it is chosen, by `motion.clearance.sweep` against the valve's estimate
and what else the camera saw, and by the supervisor's own checks (`motion.body_checks`: the
self-collision guard, static balance, holding torque) on every posture and on the joint-space line
between each two: the supervisor is never asked for a move it would refuse.

- The back-off frees the open hand from the rim: straight lines of IK postures (the site's
  rotation kept) out along the palm's normal, else out along the wheel's normal, else out and
  along the rim's tangent either way, else out and away from the wheel's axis; the first that
  reaches far enough and never brings the arm nearer the valve than it starts.
- Then home: by a via point pulled back out of the face (an IK line, the hand free to turn), then
  the straight joint-space line home; or, when no via point serves or no back-off does, by a path
  `motion.arm_path` plans from where the arm is (which may be at the rim: that path must first
  leave it).

It plans only: it sends nothing and reads no simulator state. Positions are in the IK's robot frame.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from motion.arm_path import ArmPathPlanner, PathRequest, PathSearch
from motion.body_checks import BodyChecks, Stand
from motion.clearance import Solid, ValveShape, route_clearance
from motion.ik import IKModel

#: The way home must keep every point judged of the arm this far from the valve's solid and from
#: the obstacle map's voxels (m): the estimate's centre error (sigma about 1 cm) and the arm's lag
#: behind its reference under load (1-2 cm at the hand).
WAY_HOME_CLEARANCE_M = 0.03
#: A hand this far (m) off the valve goes home directly, or by a planned path if that is not clear.
DIRECT_FROM_M = 0.25
#: A back-off or a move to a via point may bring the arm no nearer the valve than it starts, less
#: this (m): the IK's answers for a straight pull-back move it a few mm sideways.
VIA_SLACK_M = 0.005
#: The back-off and the way to a via point go as straight lines of IK postures this far apart (m).
LINE_STEP_M = 0.02
#: A back-off counts when it reaches this share of the distance asked.
MIN_BACKOFF_SHARE = 0.25
#: Via points tried in order as (out of the face along its normal, down) from the backed-off grasp
#: site (m), the hand free to turn: nearest the chest first, level, then down or up (the way back
#: from a low wheel at its height runs into the thighs, from a high one into the head).
VIA_POINTS = tuple((out, down) for out in (0.3, 0.2, 0.1) for down in (0.0, -0.1, 0.1, -0.2, 0.2, 0.3))

#: solve(seed, target, orientation) -> the IK's joints putting the grasp site at `target` (robot
#: frame; with orientation False only its position), or None where the arm does not reach.
Solver = Callable[[Mapping[str, float], pin.SE3, bool], "dict[str, float] | None"]


@dataclass(frozen=True)
class ReleaseScene:
    """Where the release starts: the measured posture (every joint by name), the grasp site's pose,
    the valve's solid (None without an estimate) and everything the arm must keep clear of (the
    valve included), all in the IK's robot frame, and how the robot stands."""

    posture: Mapping[str, float]
    site: pin.SE3
    valve: ValveShape | None
    solids: Solid
    stand: Stand


@dataclass(frozen=True)
class Move:
    """A chosen move: its name, the postures after the start (every one the line's, or the route's
    joint-space vertices) and the nearest the arm comes to the surroundings on it (m)."""

    name: str
    postures: list[dict[str, float]]
    clearance_m: float


class ReleasePlanner:
    """The back-off and the way home for one arm, judged against the surroundings and by the
    supervisor's checks."""

    def __init__(self, robot, ik_model: IKModel, solve: Solver, hand: str = "right", body: BodyChecks | None = None):
        self.robot, self.ik_model, self.solve, self.hand = robot, ik_model, solve, hand
        self.body = body if body is not None else BodyChecks(robot)
        self.paths = ArmPathPlanner(robot, ik_model, hand, self.body)
        self._data = robot.model.createData()  # the sweeps' own

    # --- judging -------------------------------------------------------------------------------

    def clearance(self, solid: Solid, postures: list[Mapping[str, float]]) -> float:
        """The nearest the arm comes to `solid` on the joint-space moves through `postures` (m)."""
        return route_clearance(self.robot, self.ik_model, postures, solid, self.hand, self._data)

    def refused(self, stand: Stand, postures: list[Mapping[str, float]]) -> str | None:
        """What the supervisor would refuse on the joint-space moves through `postures`, or None."""
        for a, b in zip(postures, postures[1:], strict=False):
            problem = self.body.motion_problem(stand, a, b)
            if problem is not None:
                return problem
        return None

    def line(self, scene: ReleaseScene, start: pin.SE3, end: np.ndarray, orientation: bool) -> list[dict[str, float]]:
        """IK postures every LINE_STEP_M along the straight line from the site's pose `start` to the
        point `end` (the rotation kept, or free), each seeded by the last: as far as the arm reaches
        with every posture and every step between accepted by the supervisor's checks.

        Sent as one trajectory, the hand follows the line: one far posture would leave the path to
        the supervisor's profiles, which can swing the open hand across the face on the way."""
        steps = max(1, math.ceil(float(np.linalg.norm(end - start.translation)) / LINE_STEP_M))
        seed, out = dict(scene.posture), []
        for k in range(1, steps + 1):
            target = pin.SE3(start.rotation, start.translation + (end - start.translation) * k / steps)
            joints = self.solve(seed, target, orientation)
            if joints is None:
                break
            nxt = {**seed, **joints}
            if self.body.motion_problem(scene.stand, seed, nxt) is not None:
                break
            seed = nxt
            out.append(nxt)
        return out

    # --- the back-off --------------------------------------------------------------------------

    def back_off_directions(self, scene: ReleaseScene) -> list[tuple[str, np.ndarray]]:
        """The ways out tried in order (unit vectors, robot frame), as named in the module's doc."""
        palm_out = -scene.site.rotation[:, 1]  # the palm's y faces into the valve while it holds it
        ways = [("along the palm's normal", palm_out)]
        v = scene.valve
        if v is not None and v.kind == "wheel":
            out = v.axis if float(v.axis @ palm_out) >= 0.0 else -v.axis
            rel = scene.site.translation - v.centre
            radial = rel - (rel @ v.axis) * v.axis
            radial = radial / max(float(np.linalg.norm(radial)), 1e-9)
            tangent = np.cross(v.axis, radial)
            ways += [
                ("along the wheel's normal", out),
                ("out and along the rim's tangent", (out + tangent) / math.sqrt(2.0)),
                ("out and along the rim's tangent the other way", (out - tangent) / math.sqrt(2.0)),
                ("out and off the rim", (out + radial) / math.sqrt(2.0)),
            ]
        return ways

    def back_off(self, scene: ReleaseScene, distance_m: float) -> Move | None:
        """The first back-off (see `back_off_directions`) that reaches MIN_BACKOFF_SHARE of
        `distance_m` and never brings the arm nearer the surroundings than it starts (less
        VIA_SLACK_M, and at most WAY_HOME_CLEARANCE_M is asked), or None."""
        here = dict(scene.posture)
        start_clear = self.clearance(scene.solids, [here, here])
        for name, way in self.back_off_directions(scene):
            line = self.line(scene, scene.site, scene.site.translation + distance_m * way, orientation=True)
            if len(line) * LINE_STEP_M < MIN_BACKOFF_SHARE * distance_m:
                continue
            worst = self.clearance(scene.solids, [here, *line])
            if worst >= min(start_clear, WAY_HOME_CLEARANCE_M) - VIA_SLACK_M:
                return Move(f"back-off {name}", line, worst)
        return None

    # --- the way home --------------------------------------------------------------------------

    def via(self, scene: ReleaseScene, home: Mapping[str, float], away: np.ndarray) -> Move | None:
        """Home by the first via point (VIA_POINTS, out along `away`) whose IK line and then the
        straight line home keep WAY_HOME_CLEARANCE_M and the supervisor's checks; None if none."""
        here = dict(scene.posture)
        for out, down in VIA_POINTS:
            target = scene.site.translation + out * away - np.array([0.0, 0.0, down])
            line = self.line(scene, scene.site, target, orientation=False)
            if len(line) * LINE_STEP_M < 0.9 * float(np.linalg.norm(target - scene.site.translation)):
                continue
            route = [here, *line, dict(home)]
            worst = self.clearance(scene.solids, route)
            if worst >= WAY_HOME_CLEARANCE_M and self.body.motion_problem(scene.stand, line[-1], home) is None:
                return Move(f"via {out:.1f} m out, {down:.1f} m down", route[1:], worst)
        return None

    def way_home(self, scene: ReleaseScene, home: Mapping[str, float], away: np.ndarray) -> Move | PathSearch:
        """From a backed-off hand: by a via point (out along `away`) if the hand is within
        DIRECT_FROM_M of the valve and one serves, else a path search (the straight way first)."""
        v = scene.valve
        if v is not None and float(v.distance(scene.site.translation)[0]) < DIRECT_FROM_M:
            move = self.via(scene, home, away)
            if move is not None:
                return move
        return self.search_home(scene, home)

    def search_home(self, scene: ReleaseScene, home: Mapping[str, float]) -> PathSearch:
        """A path search from the measured posture home (advance it with `step`)."""
        return self.paths.search(
            PathRequest(
                dict(scene.posture),
                dict(home),
                self.ik_model.joint_names,
                scene.solids,
                WAY_HOME_CLEARANCE_M,
                stand=scene.stand,
            )
        )
