"""The torque guard: standing torques match the simulated robot, fast motions are slowed, not sent.

The simulated robot (MuJoCo, standing on its own feet under its position actuators) is the
reference for the floating-base inverse dynamics; the arm swing and the loaded arm are the
motions the thesis lost throws to.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from executive.sim_session import SimSession
from lowlevel.joints import HOME_POSTURE
from sim_worlds.scene import ROBOT_MJCF
from sim_worlds.world_file import world_from_text
from supervisor.robot_model import RobotModel
from supervisor.torque_guard import DEFAULT_MARGIN, TorqueGuard, TorqueRefusal

BOTH = ("rightFoot", "leftFoot")
LEG_JOINTS = ("RHY", "RHR", "RHP", "RKN", "RAP", "RAR", "LHY", "LHR", "LHP", "LKN", "LAP", "LAR")
ARM_JOINTS = ("RSP", "RSR", "RSY", "REB", "RWY", "RWP", "LSP", "LSR", "LSY", "LEB", "LWY", "LWP")
HOME_HEIGHT = 0.816  # pelvis height standing at home (m)


@pytest.fixture(scope="module")
def guard(robot) -> TorqueGuard:
    return TorqueGuard(robot)


@pytest.fixture(scope="module")
def standing() -> tuple[np.ndarray, np.ndarray, dict[str, float]]:
    """MuJoCo's robot after 2 s standing at home: Pinocchio q, MuJoCo qvel, actuator forces."""
    session = SimSession(world_from_text("seed: 0\n"))
    session.hold_home_posture()
    session.run(2.0)
    m, d = session.physics.model, session.physics.data
    pm = RobotModel(ROBOT_MJCF).model
    q = np.zeros(pm.nq)
    root = m.jnt_qposadr[m.joint("root").id]
    q[:3] = d.qpos[root : root + 3]
    w, x, y, z = d.qpos[root + 3 : root + 7]
    q[3:7] = [x, y, z, w]  # MuJoCo wxyz -> Pinocchio xyzw
    for jid in range(2, pm.njoints):
        q[pm.joints[jid].idx_q] = d.qpos[m.jnt_qposadr[m.joint(pm.names[jid]).id]]
    forces = {n: float(d.actuator_force[i]) for i, n in enumerate(session.scene.actuator_names)}
    qvel = d.qvel.copy()
    session.close()
    return q, qvel, forces


def home(robot: RobotModel, **joints: float) -> np.ndarray:
    return robot.configuration({**HOME_POSTURE, **joints}, base_position=(0.0, 0.0, HOME_HEIGHT))


def still(robot: RobotModel) -> np.ndarray:
    return np.zeros(robot.model.nv)


def min_jerk_swing(
    robot: RobotModel, joint: str, q_from: float, q_to: float, duration_s: float, samples: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One joint on a minimum-jerk profile from rest to rest, the rest of the robot at home."""
    x = np.linspace(0.0, 1.0, samples)
    span = q_to - q_from
    pos = q_from + span * (10 * x**3 - 15 * x**4 + 6 * x**5)
    vel = span / duration_s * (30 * x**2 - 60 * x**3 + 30 * x**4)
    acc = span / duration_s**2 * (60 * x - 180 * x**2 + 120 * x**3)
    info = robot.joints[joint]
    qs = np.tile(home(robot), (samples, 1))
    vs = np.zeros((samples, robot.model.nv))
    accs = np.zeros_like(vs)
    qs[:, info.q_indices[0]] = pos
    vs[:, info.v_indices[0]] = vel
    accs[:, info.v_indices[0]] = acc
    return qs, vs, accs


def worst_ratio(guard: TorqueGuard, qs, vs, accs, feet=BOTH) -> float:
    return max(guard.torques(q, v, a, feet).max_ratio for q, v, a in zip(qs, vs, accs))


# --- standing: agreement with the simulated robot ----------------------------------------------------


def test_standing_robot_is_at_rest_so_static_dynamics_apply(standing):
    _, qvel, _ = standing
    assert np.abs(qvel).max() < 1e-2


def test_standing_leg_torques_agree_with_mujoco(guard, standing):
    q, _, mj = standing
    report = guard.torques(q, np.zeros(guard.robot.model.nv), np.zeros(guard.robot.model.nv), BOTH)
    ours = report.torques
    assert report.base_balanced and report.within_limits
    # The split between two feet is not unique: MuJoCo's soles also squeeze the floor sideways
    # (about 1.5 N per foot), an internal force the minimum-norm split leaves out; it shows as
    # ~0.8 N m at the hip rolls. So each joint within 20 % plus 1 % of its motor's rating
    # (~1 N m for the legs), and the left + right sums, which the squeeze cancels in, within 3 %.
    for name in LEG_JOINTS:
        tol = 0.2 * abs(mj[name]) + 0.01 * guard.robot.joints[name].tau_max
        assert ours[name] == pytest.approx(mj[name], abs=tol), name
    for pair in (("RKN", "LKN"), ("RHP", "LHP"), ("RAP", "LAP")):
        assert sum(ours[j] for j in pair) == pytest.approx(sum(mj[j] for j in pair), rel=0.03), pair
    # The knees carry the bent-knee stance: a few N m, far inside their 95 N m.
    assert 3.0 < abs(ours["RKN"]) < 30.0 and np.sign(ours["RKN"]) == np.sign(mj["RKN"])


def test_standing_arm_torques_are_gravity_alone_and_agree_with_mujoco(guard, robot, standing):
    q, _, mj = standing
    report = guard.torques(q, still(robot), still(robot), BOTH)
    gravity = robot.actuated_torques(pin.computeGeneralizedGravity(robot.model, robot.model.createData(), q))
    for name in ARM_JOINTS:
        assert report.torques[name] == pytest.approx(gravity[name], abs=1e-9), name  # no contact leaks in
        assert report.torques[name] == pytest.approx(mj[name], abs=0.02 * abs(mj[name]) + 0.05), name
    assert max(abs(report.torques[n]) for n in ARM_JOINTS) < 2.0  # arms hang: small holding torques


def test_feet_carry_the_robots_weight(guard, robot):
    report = guard.torques(home(robot), still(robot), still(robot), BOTH)
    weight = robot.mass() * 9.81
    vertical = [report.contact_wrenches[f][2] for f in BOTH]
    assert sum(vertical) == pytest.approx(weight, rel=1e-6)
    assert vertical[0] == pytest.approx(vertical[1], rel=0.02)  # symmetric stance, even split


def test_single_support_stance_knee_carries_more(guard, robot):
    q = home(robot)
    double = guard.torques(q, still(robot), still(robot), BOTH)
    single = guard.torques(q, still(robot), still(robot), ("rightFoot",))
    assert set(single.contact_wrenches) == {"rightFoot"}
    assert single.contact_wrenches["rightFoot"][2] == pytest.approx(robot.mass() * 9.81, rel=1e-6)
    assert abs(single.torques["RKN"]) > 1.5 * abs(double.torques["RKN"])
    assert abs(single.torques["LKN"]) < abs(double.torques["LKN"])  # the swing leg hangs


# --- the floating base ----------------------------------------------------------------------------


@pytest.mark.parametrize("feet", [BOTH, ("rightFoot",), ("leftFoot",)])
def test_contact_wrenches_zero_the_unactuated_base_rows(guard, robot, feet):
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = home(
            robot,
            RHP=rng.uniform(-0.5, 0),
            LHP=rng.uniform(-0.5, 0),
            WST=rng.uniform(-0.5, 0.5),
            RSP=rng.uniform(-1.5, 0.5),
            LEB=rng.uniform(-1.5, 0),
        )
        v, a = rng.normal(size=robot.model.nv), rng.normal(size=robot.model.nv) * 5
        report = guard.torques(q, v, a, feet)
        tau = robot.rnea(q, v, a)
        for foot in feet:
            tau = tau - robot.frame_jacobian(q, foot).T @ np.array(report.contact_wrenches[foot])
        assert np.abs(tau[:6]).max() < 1e-8
        expected = robot.actuated_torques(tau)
        assert all(report.torques[n] == pytest.approx(expected[n], abs=1e-9) for n in expected)


def test_without_contact_the_base_is_unbalanced_and_joints_get_rnea(guard, robot):
    q, v = home(robot, RSP=-0.7), np.full(robot.model.nv, 0.3)
    a = np.full(robot.model.nv, 2.0)
    report = guard.torques(q, v, a, ())
    assert not report.base_balanced and report.contact_wrenches == {}
    expected = robot.actuated_torques(robot.rnea(q, v, a))
    assert all(report.torques[n] == pytest.approx(expected[n], abs=1e-9) for n in expected)


# --- time scaling ---------------------------------------------------------------------------------


def test_fast_arm_swing_over_torques_the_shoulder_and_is_slowed_to_the_limit(guard, robot):
    duration = 0.15
    qs, vs, accs = min_jerk_swing(robot, "RSP", -1.5, 0.0, duration, samples=31)  # 5 ms samples
    assert all(robot.joints["RSP"].lower < q < robot.joints["RSP"].upper for q in (-1.5, 0.0))
    full = [guard.torques(q, v, a, BOTH) for q, v, a in zip(qs, vs, accs)]
    assert max(abs(r.torques["RSP"]) for r in full) > robot.joints["RSP"].tau_max  # over 35 N m
    s = guard.time_scale_for(qs, vs, accs, BOTH)
    assert 0.3 < s < 1.0
    # The same motion s times slower, at the same phases, meets the limit and no more ...
    assert worst_ratio(guard, qs, s * vs, s * s * accs) <= DEFAULT_MARGIN
    # ... and s is the largest such scale, not a timid one.
    assert worst_ratio(guard, qs, 1.01 * s * vs, (1.01 * s) ** 2 * accs) > DEFAULT_MARGIN
    # Re-planned over duration / s and sampled at 1 kHz, it stays under the motors' rating.
    dense = min_jerk_swing(robot, "RSP", -1.5, 0.0, duration / s, samples=int(duration / s / 0.001) + 1)
    assert worst_ratio(guard, *dense) <= 1.0
    # Slower still stays safe: the scale can be combined with other guards' by taking the minimum.
    for slower in np.linspace(0.05, s, 8):
        assert worst_ratio(guard, qs, slower * vs, slower**2 * accs) <= DEFAULT_MARGIN


def test_slow_motion_is_not_slowed(guard, robot):
    qs, vs, accs = min_jerk_swing(robot, "RSP", -1.5, 0.0, 2.0, samples=401)
    assert guard.time_scale_for(qs, vs, accs, BOTH) == 1.0


def test_feet_may_change_per_sample(guard, robot):
    qs, vs, accs = min_jerk_swing(robot, "RSP", -1.5, 0.0, 0.15, samples=31)
    feet = [BOTH] * 15 + [("leftFoot",)] * 16
    s = guard.time_scale_for(qs, vs, accs, feet)
    for q, v, a, f in zip(qs, vs, accs, feet):
        assert guard.torques(q, s * v, s * s * a, f).max_ratio <= DEFAULT_MARGIN


def test_static_posture_with_a_heavy_load_is_refused_naming_the_joint():
    loaded = RobotModel(ROBOT_MJCF)
    wrist = loaded.model.getJointId("RWP")
    loaded.model.inertias[wrist] = loaded.model.inertias[wrist] + pin.Inertia.FromSphere(10.0, 0.05)
    guard = TorqueGuard(loaded)
    q = home(loaded, RSP=-np.pi / 2, REB=0.0)  # arm straight out in front, 10 kg in the hand
    qs = np.tile(q, (10, 1))
    vs = np.zeros((10, loaded.model.nv))
    with pytest.raises(TorqueRefusal, match="RSP") as refusal:
        guard.time_scale_for(qs, vs, vs, BOTH)
    assert refusal.value.report.joint == "RSP"
    assert refusal.value.report.max_ratio > DEFAULT_MARGIN
    assert refusal.value.sample == 0


# --- bad input ------------------------------------------------------------------------------------


def test_bad_input_raises_value_error_naming_it(guard, robot):
    q, z = home(robot), still(robot)
    nan_q = q.copy()
    nan_q[10] = np.nan
    skewed = q.copy()
    skewed[6] = 2.0
    cases = [
        ((nan_q, z, z, BOTH), "q has a non-finite"),
        ((q, z[:-1], z, BOTH), "v must have shape"),
        ((q, z, np.full_like(z, np.inf), BOTH), "a has a non-finite"),
        ((skewed, z, z, BOTH), "quaternion"),
        ((q, z, z, ("rightHand",)), "unknown foot 'rightHand'"),
        ((q, z, z, "rightFoot"), "tuple of foot names"),
        ((q, z, z, ("leftFoot", "leftFoot")), "named twice"),
    ]
    for args, message in cases:
        with pytest.raises(ValueError, match=message):
            guard.torques(*args)
    qs, vs, accs = min_jerk_swing(robot, "RSP", -1.5, 0.0, 1.0, samples=5)
    with pytest.raises(ValueError, match="segment_v must have shape"):
        guard.time_scale_for(qs, vs[:4], accs, BOTH)
    with pytest.raises(ValueError, match="segment_q must be N x"):
        guard.time_scale_for(qs[0], vs, accs, BOTH)
    with pytest.raises(ValueError, match="feet has 2 entries for 5 samples"):
        guard.time_scale_for(qs, vs, accs, [BOTH, BOTH])
    with pytest.raises(ValueError, match="margin"):
        TorqueGuard(robot, margin=1.5)
