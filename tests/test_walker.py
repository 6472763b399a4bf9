"""The walker: walking streamed through the supervisor on the whole lock-step stack, and streams refused.

Every walk here runs through the `skill_sim` fixture (physics, boards, CAN, hubo-daemon, supervisor,
camera, perception, walker): the walker streams the legs as STREAM requests with the walk's plan,
and the supervisor checks each posture (joint limits, self-collision, planned and measured ZMP,
torque). Ground truth (sim.truth) judges where the robot ended; the walker only knows odometry.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from executive.sim_session import SimSession
from lowlevel.joints import HOME_POSTURE
from sim_worlds.world_file import world_from_text
from motion.footsteps import Stance
from motion.odometry import stance_pose
from motion.walker import stance_error
from motion.walking_types import WalkStatus
from supervisor.client import SupervisorClient
from supervisor.requests import GROUP_NAMES, GROUPS, Guarantee, StreamPlan, Verdict

EMPTY_WORLD = "valve: null\n"


def run_for(sim, duration_s: float) -> None:
    sim.session.run(duration_s)  # relative, whatever SkillSim.advance does


def walk_until_stopped(sim, max_s: float, events: dict[float, callable] | None = None) -> float:
    """Step the stack until the walker stops (events: sim seconds after now -> action); returns sim time."""
    walker, runner, t0 = sim.ctx.walker, sim.session.runner, sim.now_s
    pending = sorted((events or {}).items())
    while runner.now_s - t0 < max_s and not sim.session.falls.fell:
        while pending and runner.now_s - t0 >= pending[0][0]:
            pending.pop(0)[1]()
        runner.step_once()
        if walker.status is WalkStatus.STOPPED and not pending:
            break
    run_for(sim, 0.05)  # the supervisor takes the walker's CANCEL
    return runner.now_s - t0


def legs_owner(sim) -> str:
    return bytes(sim.supervisor.status["owners"][GROUP_NAMES.index("legs")]).decode()


def assert_reached(sim, target: Stance, tol_m: float, tol_deg: float) -> tuple[float, float]:
    assert not sim.session.falls.fell, sim.session.falls.fall
    walker = sim.ctx.walker
    assert walker.status is WalkStatus.STOPPED and walker.error == "", walker.error
    dist, yaw = stance_error(sim.truth.stance(), sim.truth.odom_to_world(target))
    assert dist < tol_m and yaw < tol_deg, f"true stance {sim.truth.stance()}, commanded {target}"
    odom_dist, odom_yaw = stance_error(sim.ctx.odometry.stance, target)
    assert odom_dist < 1e-6 and odom_yaw < 1e-4  # dead reckoning: the feet are where the plan put them
    assert legs_owner(sim) == ""  # released, so other skills may use the legs
    return dist, yaw


def test_walks_half_a_metre_forward_through_the_supervisor(skill_sim):
    sim = skill_sim(text=EMPTY_WORLD)
    target = Stance(0.5, 0.0, 0.0)
    sim.ctx.walker.walk_to(target)
    assert legs_owner(sim) == "" and sim.ctx.walker.status is WalkStatus.WALKING
    run_for(sim, 0.05)
    assert legs_owner(sim) == "walker"
    took = walk_until_stopped(sim, 20.0)
    dist, yaw = assert_reached(sim, target, tol_m=0.02, tol_deg=1.0)
    assert took < 10.0
    assert not [a for a in sim.supervisor.stats.history if a.verdict is Verdict.REFUSED]
    print(f"0.5 m forward: {1000 * dist:.1f} mm, {yaw:.2f} deg off by ground truth, {took:.1f} s")


@pytest.mark.slow  # over 20 s of wall time: in make test-all (CI), not make test
def test_the_head_camera_is_reckoned_where_it_is_all_through_a_walk(skill_sim):
    """What the camera sees mid-step is placed by the camera's pose then: reckoned from the planted
    foot while the other swings, it stays within 2 cm and 1 deg of the truth on a walk that steps
    forward, sideways and turns (hung from the midpoint of the feet it ran up to 14 cm behind)."""
    sim = skill_sim(text=EMPTY_WORLD)
    T_world_odom = stance_pose(sim.truth.odom_to_world(Stance(0.0, 0.0, 0.0)))
    camera = sim.session.physics.data.cam("head_camera")
    worst_m, worst_deg = 0.0, 0.0

    def compare() -> None:
        nonlocal worst_m, worst_deg
        state = sim.ctx.state()
        T = T_world_odom.homogeneous @ sim.ctx.odometry.camera_pose(state)
        worst_m = max(worst_m, float(np.linalg.norm(T[:3, 3] - camera.xpos)))
        view_true = -camera.xmat.reshape(3, 3)[:, 2]  # a MuJoCo camera looks along its -z
        worst_deg = max(worst_deg, math.degrees(math.acos(min(1.0, float(T[:3, 2] @ view_true)))))

    target = Stance(0.6, 0.1, math.radians(30.0))
    sim.ctx.walker.walk_to(target)
    runner, t0 = sim.session.runner, sim.now_s
    while runner.now_s - t0 < 25.0 and not sim.session.falls.fell:
        runner.step_once()
        compare()
        if sim.ctx.walker.status is WalkStatus.STOPPED and runner.now_s - t0 > 1.0:
            break
    run_for(sim, 0.05)  # the supervisor takes the walker's CANCEL
    assert_reached(sim, target, tol_m=0.03, tol_deg=2.0)
    assert worst_m < 0.02 and worst_deg < 1.0, (worst_m, worst_deg)


def test_turns_sixty_degrees_in_place(skill_sim):
    sim = skill_sim(text=EMPTY_WORLD)
    target = Stance(0.0, 0.0, math.radians(60.0))
    sim.ctx.walker.walk_to(target)
    took = walk_until_stopped(sim, 25.0)
    dist, yaw = assert_reached(sim, target, tol_m=0.03, tol_deg=2.0)
    print(f"60 deg turn: {1000 * dist:.1f} mm, {yaw:.2f} deg off by ground truth, {took:.1f} s")


def test_a_retarget_mid_walk_replans_without_restarting(skill_sim):
    sim = skill_sim(text=EMPTY_WORLD)
    walker = sim.ctx.walker
    first, second = Stance(1.0, 0.0, 0.0), Stance(0.35, -0.1, math.radians(-20.0))
    walker.walk_to(first)
    took = walk_until_stopped(sim, 25.0, {2.5: lambda: walker.walk_to(second)})
    assert walker.walks == 1  # retargeted, not restarted
    dist, yaw = assert_reached(sim, second, tol_m=0.03, tol_deg=1.5)
    print(f"retarget: {1000 * dist:.1f} mm, {yaw:.2f} deg off by ground truth, {took:.1f} s")


def test_stop_finishes_the_step_and_stands(skill_sim):
    sim = skill_sim(text=EMPTY_WORLD)
    walker = sim.ctx.walker
    walker.walk_to(Stance(2.0, 0.0, 0.0))
    took = walk_until_stopped(sim, 15.0, {3.5: walker.stop})
    assert not sim.session.falls.fell and walker.status is WalkStatus.STOPPED and walker.error == ""
    moved = sim.ctx.odometry.stance
    assert 0.2 < moved.x < 0.5 and took < 8.0
    dist, yaw = stance_error(sim.truth.stance(), sim.truth.odom_to_world(moved))
    assert dist < 0.02 and yaw < 1.0
    assert legs_owner(sim) == ""


@pytest.mark.parametrize("after_s", [0.1, 0.9, 1.1])
def test_a_stop_before_the_first_step_stands_where_it_started(skill_sim, after_s):
    """A walk stopped during its start hold (a skill given up as soon as it began walking) is not
    refused: the weight shift the walk has begun is finished, no foot lifts, and the robot stands
    where it started (a reference pulled back at once threw the planned ZMP up to 29 cm outside
    the feet, and the supervisor refused the walk)."""
    sim = skill_sim(text=EMPTY_WORLD)
    walker = sim.ctx.walker
    walker.walk_to(Stance(1.0, 0.0, 0.0))
    walk_until_stopped(sim, 10.0, {after_s: walker.stop})
    assert walker.error == "" and not sim.session.falls.fell
    assert not [a for a in sim.supervisor.stats.history if a.verdict is Verdict.REFUSED]
    assert assert_reached(sim, Stance(0.0, 0.0, 0.0), tol_m=0.01, tol_deg=0.5)


def test_bad_targets_raise_and_nothing_moves(skill_sim):
    sim = skill_sim(text=EMPTY_WORLD)
    walker = sim.ctx.walker
    with pytest.raises(ValueError, match="needs a Stance"):
        walker.walk_to((1.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="not reached within"):
        walker.walk_to(Stance(100.0, 0.0, 0.0))
    assert walker.status is WalkStatus.STOPPED and walker.walks == 0
    run_for(sim, 0.2)
    assert legs_owner(sim) == ""


def test_a_refused_stream_stops_the_walk_and_says_why(skill_sim):
    sim = skill_sim(text=EMPTY_WORLD)
    other = sim.ctx.client("someone_else")
    other.target("legs", {j: HOME_POSTURE.get(j, 0.0) for j in GROUPS["legs"]}, lease_s=5.0)
    run_for(sim, 0.05)
    walker = sim.ctx.walker
    walker.walk_to(Stance(0.3, 0.0, 0.0))
    run_for(sim, 0.1)
    assert walker.status is WalkStatus.STOPPED
    assert "refused" in walker.error and "owned by 'someone_else'" in walker.error
    assert not sim.session.falls.fell


# --- the supervisor's side: single streamed postures ------------------------------------------------


@pytest.fixture
def supervised():
    session = SimSession(world_from_text(EMPTY_WORLD))
    session.attach_supervisor()
    session.run(1.0)
    client = SupervisorClient.open("streamer", session.namespace, lambda: session.runner.now_s)
    yield session, client
    session.close()


def home_legs(**changes: float) -> dict[str, float]:
    return {j: changes.get(j, HOME_POSTURE.get(j, 0.0)) for j in GROUPS["legs"]}


def streamed(session, client, joints, plan=None):
    client.stream("legs", joints, plan)
    session.run(0.006)  # the supervisor's next cycle, well within the 20 ms lease
    return client.answers()


@pytest.mark.parametrize(
    "joints, guarantee, words",
    [
        (home_legs(RKN=math.nan), Guarantee.INPUT, "RKN is nan"),
        (home_legs(LKN=3.5), Guarantee.JOINT_LIMITS, "LKN = 3.5000 rad at point 0 is outside"),
        (home_legs(RHR=0.4, LHR=-0.4), Guarantee.SELF_COLLISION, "Body_RHP and Body_LHP into contact"),
    ],
)
def test_a_bad_streamed_posture_is_refused_with_the_reason(supervised, joints, guarantee, words):
    session, client = supervised
    before = session.supervisor._cmd.copy()
    answers = streamed(session, client, joints)
    assert answers and answers[0].verdict is Verdict.REFUSED and answers[0].guarantee is guarantee
    assert words in answers[0].detail
    assert np.allclose(session.supervisor._cmd, before)  # nothing moved


def test_a_walking_plan_with_the_zmp_outside_its_support_is_refused(supervised):
    session, client = supervised
    square = np.array([[0.0, -0.1], [0.2, -0.1], [0.2, 0.1], [0.0, 0.1]])
    inside = StreamPlan(np.array([0.1, 0.0]), square)
    answers = streamed(session, client, home_legs(), inside)
    assert [a.verdict for a in answers] == [Verdict.ACCEPTED], [str(a) for a in answers]
    assert "walk" in answers[0].detail
    outside = StreamPlan(np.array([0.195, 0.0]), square)  # inside the soles, not 1 cm inside them
    answers = streamed(session, client, home_legs(), outside)
    assert answers[0].verdict is Verdict.REFUSED and answers[0].guarantee is Guarantee.BALANCE
    assert "planned ZMP 0.005 m outside the planned support polygon shrunk by 0.01 m" in answers[0].detail


def test_a_jump_in_a_stream_is_shaped_naming_the_joint(supervised):
    session, client = supervised
    streamed(session, client, home_legs())
    answers = streamed(session, client, home_legs(RHP=HOME_POSTURE["RHP"] - 0.01))
    shaped = [a for a in answers if a.verdict is Verdict.SHAPED]
    assert shaped and shaped[0].subject == "RHP" and "acceleration clamped" in shaped[0].detail


def test_a_stream_that_goes_quiet_is_held_within_a_few_cycles(supervised):
    session, client = supervised
    streamed(session, client, home_legs())
    session.run(0.05)
    answers = client.answers()
    assert answers and answers[-1].guarantee is Guarantee.OWNERSHIP and "went quiet" in answers[-1].detail
