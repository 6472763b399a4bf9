"""push_lever: a lever valve pushed down with the whole body, through the real lock-step stack.

The robot stands in front of the lever (robot.start in the world text) so no walking is needed:
at (1.05, 0.15) the pivot at (1.5, 0.1, 1.0) is 0.45 m ahead and the handle runs to the robot's
right, where the whole-body IK reaches the whole 90 deg arc with the waist, the arm and a
lowered pelvis (the tuned lever). Other levers (higher, lower, shorter, turned, on a wall) are
set up where approach's placement lever would leave the robot. The referee (sim.truth) judges
the valve's angle; the skill only sees perception.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from executive.sim_session import CONTROL_PERIOD_S
from lowlevel.joints import HOME_POSTURE, JOINT_SLOTS
from motion.lever_plan import LeverGeometry, PushPlanner
from sim_worlds.lockstep import ORDER_OBSERVER
from skills.push_lever import PushLever, PushLeverParams
from skills.push_lever_phases import Phase
from supervisor.requests import GROUPS

STANDING_PELVIS_M = 0.70  # below this the robot is crouched or down, not standing


def lever_world(resistance_n: float = 12.0, valve: bool = True) -> str:
    lever = (
        "{type: lever, position: [1.5, 0.1, 1.0], yaw_deg: 180, handle_length_m: 0.33, "
        f"resistance_n: {resistance_n}, color: [0.95, 0.55, 0.05], mount: stand}}"
    )
    return f"""
name: lever_in_reach
seed: 1
valve: {lever if valve else "null"}
robot: {{start: {{x: 1.05, y: 0.15, yaw_deg: 0}}}}
"""


def body_joints(sim) -> np.ndarray:
    state = sim.ctx.state()
    names = [j for g in ("legs", "waist", "left_arm", "right_arm") for j in GROUPS[g]]
    return np.array([state["joint"]["pos"][JOINT_SLOTS[j]] for j in names])


def pelvis_height(sim) -> float:
    return float(sim.session.physics.data.body("Body_Hip").xpos[2])


def hand_to_handle_m(sim) -> float:
    """Referee: the right palm's distance to the handle's grip and bar centres (MuJoCo)."""
    d = sim.session.physics.data
    palm = d.body("rightPalm").xpos
    return float(min(np.linalg.norm(palm - d.geom(g).xpos) for g in ("valve_grip", "valve_handle")))


# --- fast: parameters and the lever's geometry -----------------------------------------------------


def test_bad_parameters_name_the_parameter():
    with pytest.raises(ValueError, match="angle"):
        PushLever(None, {"angle": "120 deg"})
    with pytest.raises(ValueError, match="push_force"):
        PushLever(None, {"push_force": "3 m"})
    with pytest.raises(ValueError, match="grip"):
        PushLever(None, {"grip": 0.5})


def test_the_hand_arc_inverts_to_the_lever_angle():
    """The cross-check measure: a contact point on the arc gives back the angle it was made at."""
    geom = LeverGeometry(
        np.array([0.45, -0.05, 1.0]),
        np.array([-1.0, 0.0, 0.0]),
        np.array([0.0, -1.0, 0.0]),
        np.array([0.0, 0.0, -1.0]),
        0.33,
    )
    for deg in (0.0, 30.0, 60.0, 90.0):
        a = math.radians(deg)
        for depth in (-0.05, 0.0, 0.006):
            point = geom.contact_point(a, 0.23, depth)
            assert abs(geom.angle_of(point, 0.23, depth) - a) < 1e-9
        # The hand pushes along the arc: the push direction is the handle's tangent, down at 0 deg.
        assert abs(geom.push_direction(a) @ geom.handle(a)) < 1e-12
    assert np.allclose(geom.push_direction(0.0), [0.0, 0.0, -1.0])


def _in_image(planner: PushPlanner, points: list[np.ndarray]) -> float:
    """The worst of |u|/half-width and |v|/half-height of the points in the head camera's 640 x 480,
    58 deg image (hubo2plus.xml's head_camera, 9 cm ahead of and 3 cm above the neck's frame, image
    right along the frame's -y) at the planner's IK posture: 1 or more is out of the frame."""
    T = planner.ik.configuration.get_transform_frame_to_world("Body_NK2")
    camera = T.act(np.array([0.09, 0.0, 0.03]))
    f = 240.0 / math.tan(math.radians(29.0))
    worst = 0.0
    for point in points:
        x, y, z = T.rotation.T @ (point - camera)
        worst = max(worst, abs(f * y / x) / 320.0, abs(f * z / x) / 240.0)
    return worst


def test_a_near_lever_stays_in_view_and_the_head_never_jumps(robot):
    """World 9's lever as its stance leaves it (0.39 m handle, 1.13 m high, the face 0.35 m from the
    pelvis), walked through as the skill streams it (20 Hz, default parameters): on the arc's fixed
    point the handle's tip is out of the image from the start (the detector takes no lever touching
    the border); sliding onto the handle's middle over the descent, the head keeps the pivot and the
    tip in the image for the first 60 deg of the push, and no joint of the head steps more than
    0.03 rad a tick (the gaze target jumping onto the handle as the descent began stepped the neck
    0.2 rad)."""
    p, length, dt = PushLeverParams(), 0.39, 0.05
    lever = LeverGeometry(
        np.array([0.38, p.grip_fraction * length - 0.28, 1.13]),
        np.array([-1.0, 0.0, 0.0]),
        np.array([0.0, -1.0, 0.0]),
        np.array([0.0, 0.0, -1.0]),
        length,
    )
    planner = PushPlanner(
        robot,
        HOME_POSTURE,
        lever,
        angle_start=0.0,
        angle_goal=math.pi / 2,
        grip_fraction=p.grip_fraction,
        clearance=p.clearance,
        pelvis_drop=p.pelvis_drop,
    )
    plan = planner.plan()
    assert plan is not None, planner.misses
    whole = [lever.pivot, lever.pivot + length * lever.handle(0.0)]
    planner.reset()  # the way in as _tick_plan and the phases after it send it
    for pose in (planner.raised_pose(plan.hand), planner.back_pose(plan.hand)):
        if pose is not None:
            planner.reach(pose, 0.0, 300)
    res = planner.reach(lever.hand_pose(0.0, planner.radius, -p.clearance, plan.hand), 0.0, 300)
    assert _in_image(planner, whole) > 1.0  # the case: the fixed point does not show this lever
    angle, depth, on_handle, head = 0.0, -p.clearance, 0.0, res.group_targets()["head"]
    while angle < math.radians(60.0):
        if depth < 0.0:
            depth = min(0.0, depth + p.descend_speed * dt)
        else:
            angle += p.push_speed * dt / planner.radius
        on_handle = min(1.0, on_handle + p.descend_speed * dt / p.clearance)
        res = planner.reach(
            lever.hand_pose(angle, planner.radius, depth, plan.hand),
            plan.pelvis_drop_m * angle / (math.pi / 2),
            30,
            angle=angle,
            on_handle=on_handle,
        )
        step = max(abs(v - head[j]) for j, v in res.group_targets()["head"].items())
        assert step < 0.03, f"the head stepped {step:.3f} rad at {math.degrees(angle):.0f} deg, {depth:.3f} m deep"
        head = res.group_targets()["head"]
        if depth >= 0.0:
            seen = _in_image(planner, [lever.pivot, lever.pivot + length * lever.handle(angle)])
            assert seen < 1.0, f"the handle out of the image at {math.degrees(angle):.0f} deg ({seen:.2f})"


# --- lock-step runs ----------------------------------------------------------------------------------


def test_no_lever_estimate_fails_and_nothing_moves(skill_sim):
    sim = skill_sim(text=lever_world(valve=False))
    before = body_joints(sim)
    run = sim.run(PushLever(sim.ctx, {}), timeout_s=10)
    assert run.status.value == "failure"
    assert "no confident valve estimate" in run.reason and "nothing moved" in run.reason
    sim.advance(0.5)
    assert np.max(np.abs(body_joints(sim) - before)) < 0.01  # only the head looked
    assert not run.fell


def test_a_lever_out_of_every_hand_posture_s_reach_fails_and_nothing_moves(skill_sim):
    """The dry run finds no hand posture for a lever 0.3 m beyond the stance: it says so before moving."""
    sim = skill_sim(text=lever_world().replace("x: 1.05,", "x: 0.75,"))
    before = body_joints(sim)
    run = sim.run(PushLever(sim.ctx, {}), timeout_s=20)
    print(f"\nout of reach: {run.reason}; wall {run.wall_time_s:.0f} s")
    assert run.status.value == "failure"
    assert "no hand posture reaches" in run.reason and "nothing moved" in run.reason
    sim.advance(0.5)
    assert np.max(np.abs(body_joints(sim) - before)) < 0.01
    assert not run.fell


def test_a_goal_it_does_not_take_fails_before_anything_moves(skill_sim):
    sim = skill_sim(text=lever_world())
    before = body_joints(sim)
    run = sim.run(PushLever(sim.ctx, {}), goal={"angle": 90}, timeout_s=5)
    assert run.status.value == "failure" and "goal" in run.reason
    assert np.max(np.abs(body_joints(sim) - before)) < 0.01


def test_the_push_plans_past_the_stop_and_only_a_goal_at_the_stop(robot):
    """A goal at the stop (88 deg or more) gets an arc 6 deg past it, which the stop absorbs; a goal
    short of the stop is planned to the goal itself."""
    lever = LeverGeometry(
        np.array([0.45, -0.05, 0.2]),
        np.array([-1.0, 0.0, 0.0]),
        np.array([0.0, -1.0, 0.0]),
        np.array([0.0, 0.0, -1.0]),
        0.33,
    )

    def planned(goal_deg: float) -> float:
        return math.degrees(
            PushPlanner(
                robot,
                HOME_POSTURE,
                lever,
                angle_start=0.0,
                angle_goal=math.radians(goal_deg),
                grip_fraction=0.7,
                clearance=0.06,
                pelvis_drop=0.08,
            ).angle_goal
        )

    assert planned(90.0) == pytest.approx(96.0) and planned(88.0) == pytest.approx(96.0)
    assert planned(60.0) == pytest.approx(60.0)


class PhaseReferences:
    """Every control cycle: the skill's phase and the supervisor's reference (all joints)."""

    name = "phase_references"

    def __init__(self, sim, skill: PushLever) -> None:
        self._supervisor, self._skill = sim.session.supervisor, skill
        self.samples: list[tuple[Phase, np.ndarray]] = []

    def step(self, now_s: float) -> None:
        self.samples.append((self._skill.phases.phase, self._supervisor.arbiter.reference.copy()))

    def line_spread(self, phase: Phase) -> float:
        """Within `phase`, the most two moving joints' shares of their way differ at one cycle:
        0 on the whole body's straight joint-space line, up to 1 when one joint arrives before
        another has set off."""
        refs = np.array([q for p, q in self.samples if p is phase])
        way = refs[-1] - refs[0]
        moving = np.abs(way) > 0.05
        assert moving.sum() >= 2, f"fewer than two joints move in {phase}"
        share = (refs[:, moving] - refs[0, moving]) / way[moving]
        return float(np.max(share.max(axis=1) - share.min(axis=1)))


@pytest.mark.slow  # a few minutes of wall time
def test_a_lever_is_pushed_onto_its_stop(skill_sim):
    """Asked for 90 deg, the push goes on until the lever is at its stop (at least 88 deg by
    ground truth, the skill's own measure agreeing), then the robot stands up again. Its
    postures (raised, behind and above the handle, standing) move the legs, waist, arm and head
    along the one whole-body line the supervisor judged: every joint's share of its way within
    0.1 of the others' at each cycle (the supervisor's profiles track the line with a lag of
    their own; as per-group targets, 0.15-0.27)."""
    sim = skill_sim(text=lever_world(resistance_n=12.0))
    skill = PushLever(sim.ctx, {"angle": "90 deg"})
    lines = PhaseReferences(sim, skill)
    sim.session.runner.add(lines, CONTROL_PERIOD_S, ORDER_OBSERVER)
    run = sim.run(skill, timeout_s=90)
    moves = (Phase.RAISE, Phase.OVER, Phase.ABOVE, Phase.STAND)
    postures = [p for p in moves if any(seen is p for seen, _ in lines.samples)]
    assert len(postures) >= 3, postures
    for phase in postures:
        assert lines.line_spread(phase) < 0.1, (phase, lines.line_spread(phase))
    truth = sim.truth.valve_angle_deg()
    assert run.succeeded, (run.reason, truth, run.figures)
    assert truth >= 88.0, (truth, run.figures)
    assert run.figures["lever_angle_deg"] >= 88.0 and abs(run.figures["lever_angle_deg"] - truth) <= 2.0, run.figures
    assert pelvis_height(sim) > STANDING_PELVIS_M and hand_to_handle_m(sim) > 0.1
    assert run.max_torque_ratio < 1.0
