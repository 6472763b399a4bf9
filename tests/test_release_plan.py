"""release's plan from where turns end, judged by the supervisor's own guards: on wheels placed
across random_world's ranges (radius, height, face yaw; the robot where approach stands it),
grasped either side of a spoke and turned as far as the arm goes over several grasps (the arm
wound up), a box beside half of them, the back-off and the way home are found, keep clear of the
wheel and the box, and no posture or move of them is one the self-collision guard or the balance
check would refuse."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from lowlevel.joints import HOME_POSTURE
from motion.arm_path import LEAVE_SLACK_M, PathSearch
from motion.body_checks import BodyChecks, Stand
from motion.clearance import sweep
from motion.release_plan import VIA_SLACK_M, WAY_HOME_CLEARANCE_M, Move, ReleasePlanner, ReleaseScene
from skills.hand import ArmIK
from supervisor.balance import BalanceConfig, BalanceGuard
from supervisor.requests import GROUPS
from tests.turn_ends import TurnEnd, site_pose, turn_ends

SAFE = {j for g in ("waist", "right_arm", "head") for j in GROUPS[g]}


@pytest.fixture(scope="module")
def planner(robot, guard) -> ReleasePlanner:
    ik = ArmIK(robot, None, "right")

    def solve(seed, target, orientation):
        res = ik.solve(seed, target, pin.SE3.Identity(), max_iterations=100, orientation=orientation)
        return None if res is None else res.joints

    return ReleasePlanner(robot, ik.model, solve, "right", BodyChecks(robot, guard))


def scene_at(planner: ReleasePlanner, end: TurnEnd, posture: dict[str, float]) -> ReleaseScene:
    return ReleaseScene(
        posture, site_pose(planner.robot, planner.ik_model, posture), end.valve, end.solids, Stand(end.posture)
    )


def home_of(posture: dict[str, float]) -> dict[str, float]:
    return {j: (HOME_POSTURE.get(j, 0.0) if j in SAFE else v) for j, v in posture.items()}


def run(search: PathSearch):
    while (result := search.step(100)) is None:
        pass
    return result


def plan_release(planner: ReleasePlanner, end: TurnEnd) -> tuple[list[dict], list[dict], str]:
    """What release would send from this turn's end: the back-off's postures, the way home's, and
    its names (a failure to find either is the test's failure)."""
    start = scene_at(planner, end, end.posture)
    back = planner.back_off(start, 0.12)
    if back is None:  # no back-off: a path from the rim itself
        result = run(planner.search_home(start, home_of(end.posture)))
        assert result.postures is not None, f"{end}: no back-off and no path from the rim: {result.why}"
        return [], result.postures, "from the rim"
    after = scene_at(planner, end, back.postures[-1])
    way = planner.way_home(after, home_of(end.posture), end.valve.axis)
    if isinstance(way, Move):
        return back.postures, way.postures, f"{back.name}, {way.name}"
    result = run(way)
    assert result.postures is not None, f"{end}: {back.name}, then no way home: {result.why}"
    return back.postures, result.postures, f"{back.name}, a path of {len(result.postures)}"


def refusals(robot, guard, balance, postures: list[dict]) -> list[str]:
    """What the supervisor's guards say of the moves through `postures` (both feet, level)."""
    zero = np.zeros(robot.model.nv)
    out = []
    qs = [robot.configuration(p) for p in postures]
    for k, (a, b) in enumerate(zip(qs, qs[1:], strict=False)):
        hit = guard.check_motion(a, b)
        if hit is not None:
            out.append(f"move {k}: {hit[1]} collide")
        for s in np.linspace(0.0, 1.0, 6)[1:]:
            why = balance.refusal(
                balance.check(pin.interpolate(robot.model, a, b, s), zero, zero, ("rightFoot", "leftFoot"))
            )
            if why is not None:
                out.append(f"move {k} at {s:.1f}: {why}")
                break
    return out


def nearest(planner: ReleasePlanner, end: TurnEnd, postures: list[dict]) -> float:
    return min(
        sweep(planner.robot, planner.ik_model, a, b, end.solids, samples=60).clearance_m
        for a, b in zip(postures, postures[1:], strict=False)
    )


@pytest.mark.parametrize("count", [8, pytest.param(50, marks=pytest.mark.slow)])
def test_after_any_turn_the_hand_gets_home_with_nothing_refused(robot, guard, planner, count):
    balance = BalanceGuard(robot, BalanceConfig())  # the supervisor's, with its margins
    ways = []
    for end in turn_ends(robot, count, seed=count):
        back, home, name = plan_release(planner, end)
        ways.append(name)
        assert planner.body.posture_problem(Stand(end.posture), end.posture) is None, end  # the turn's own end
        route = [end.posture, *back, *home]
        assert all(abs(route[-1][j] - HOME_POSTURE.get(j, 0.0)) < 1e-9 for j in SAFE), end
        assert not refusals(robot, guard, balance, route), (str(end), name, refusals(robot, guard, balance, route))
        start_clear = nearest(planner, end, [end.posture, end.posture])
        if back:  # the back-off never brings the arm nearer the wheel than it starts...
            assert (
                nearest(planner, end, [end.posture, *back])
                >= min(start_clear, WAY_HOME_CLEARANCE_M) - VIA_SLACK_M - 0.005
            ), (str(end), name)
            # ...and the way home from there keeps the clearance, or leaves it from a hand still
            # within it (less the finer samples' find)
            backed = nearest(planner, end, [back[-1], back[-1]])
            assert (
                nearest(planner, end, [back[-1], *home]) >= min(backed - LEAVE_SLACK_M, WAY_HOME_CLEARANCE_M) - 0.005
            ), (str(end), name)
        else:
            assert nearest(planner, end, route) >= start_clear - LEAVE_SLACK_M - 0.005, (str(end), name)
    print(f"{count} turn ends: " + "; ".join(sorted(set(ways))))


def test_a_hand_no_back_off_frees_gets_home_by_a_path_from_the_rim(robot, planner):
    """Planned from the grasp posture itself, the path's first moves leave the rim: it comes no
    nearer the wheel than the hand starts, and keeps the clearance once it has it."""
    for end in turn_ends(robot, 3, seed=11):
        start = scene_at(planner, end, end.posture)
        assert nearest(planner, end, [end.posture, end.posture]) < WAY_HOME_CLEARANCE_M  # at the rim
        result = run(planner.search_home(start, home_of(end.posture)))
        assert result.postures is not None, (str(end), result.why)
        path = [end.posture, *result.postures]
        start_clear = nearest(planner, end, path[:1] * 2)
        assert nearest(planner, end, path) >= start_clear - LEAVE_SLACK_M - 0.005, str(end)
        clear_from = next(k for k, p in enumerate(path) if nearest(planner, end, [p, p]) >= WAY_HOME_CLEARANCE_M)
        if clear_from < len(path) - 1:
            assert nearest(planner, end, path[clear_from:]) >= WAY_HOME_CLEARANCE_M - 0.005, str(end)
