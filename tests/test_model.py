"""The Hubo2+ MJCF model: read identically by MuJoCo and Pinocchio, and built from the reference data."""

from __future__ import annotations

import re

import mujoco
import numpy as np
import pinocchio as pin
import pytest

from lowlevel.joints import HUBO2PLUS_JOINTS
from sim_worlds.robots import build_hubo2plus
from sim_worlds.scene import ROBOT_MJCF

FRAMES = ("rightPalm", "leftPalm", "rightFoot", "leftFoot", "Body_NK2", "rightIndexDistal")


@pytest.fixture(scope="module")
def mj() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(ROBOT_MJCF))


@pytest.fixture(scope="module")
def pm() -> pin.Model:
    return pin.buildModelFromMJCF(str(ROBOT_MJCF))


def test_committed_xml_is_the_generators_output():
    assert ROBOT_MJCF.read_text() == build_hubo2plus.build_xml(), (
        "hubo2plus.xml is stale: run `python -m sim_worlds.robots.build_hubo2plus`"
    )


def test_file_uses_only_what_pinocchio_reads():
    text = ROBOT_MJCF.read_text()
    for tag in ("<frame ", "<frame>", "<include", "<mesh", "file="):
        assert tag not in text


def test_38_actuated_dof_with_hubo_ach_names(mj):
    assert mj.nu == 38
    assert tuple(mj.actuator(i).name for i in range(mj.nu)) == HUBO2PLUS_JOINTS
    # 28 body joints + 30 finger knuckles, coupled three by three
    assert mj.njnt == 1 + 28 + 30
    assert mj.neq == 20


def test_joint_count_and_order_agree(mj, pm):
    mj_names = [mj.joint(j).name for j in range(mj.njnt)]
    pin_names = list(pm.names)[1:]  # 'universe' first
    assert pin_names[0] == "root" and mj_names[0] == "root"
    assert pin_names == mj_names
    assert (pm.nq, pm.nv) == (mj.nq, mj.nv)


def test_total_mass_agrees_and_matches_the_data(mj, pm):
    mj_mass = float(np.sum(mj.body_mass))
    pin_mass = float(sum(i.mass for i in pm.inertias))
    assert abs(mj_mass - pin_mass) < 1e-6
    assert 38.5 <= mj_mass <= 38.8  # reference: 38.748904 kg with fingers


def test_limits_and_torques_come_from_the_data(mj):
    def jnt(name):
        return mj.joint(name)

    assert np.allclose(jnt("RKN").range, np.radians([-4, 149]))
    assert np.allclose(jnt("LWP").range, np.radians([-94, 90]))
    assert np.allclose(jnt("RHR").range, np.radians([-28, 28]))
    assert np.allclose(jnt("LHR").range, np.radians([-31, 31]))
    # vmax and tau in the joint user data; tau also bounds the actuator force
    assert tuple(mj.jnt_user[jnt("RSP").id][:2]) == (12.38, 35.0)
    assert tuple(mj.jnt_user[jnt("RAP").id][:2]) == (18.0, 71.0)
    assert np.allclose(mj.actuator("RKN").forcerange, [-95, 95])
    assert np.allclose(mj.actuator("RF1").forcerange, [-3.38, 3.38])  # the finger gear, 2 x the motor's stall torque


def _mj_to_pin_q(q_mj: np.ndarray) -> np.ndarray:
    q = q_mj.copy()
    q[3:7] = [q_mj[4], q_mj[5], q_mj[6], q_mj[3]]  # MuJoCo wxyz -> Pinocchio xyzw
    return q


def test_hand_and_foot_frames_agree_at_random_configurations(mj, pm):
    rng = np.random.default_rng(1)
    data = mujoco.MjData(mj)
    pdata = pm.createData()
    frame_ids = {f: pm.getFrameId(f) for f in FRAMES}
    for _ in range(20):
        q = np.zeros(mj.nq)
        q[:3] = rng.uniform(-1, 1, 3)
        quat = rng.normal(size=4)
        q[3:7] = quat / np.linalg.norm(quat)
        for j in range(1, mj.njnt):
            lo, hi = mj.jnt_range[j]
            q[mj.jnt_qposadr[j]] = rng.uniform(lo, hi)
        data.qpos[:] = q
        mujoco.mj_kinematics(mj, data)
        pin.framesForwardKinematics(pm, pdata, _mj_to_pin_q(q))
        for name, fid in frame_ids.items():
            assert np.linalg.norm(data.body(name).xpos - pdata.oMf[fid].translation) < 1e-6, name
            assert np.allclose(data.body(name).xmat.reshape(3, 3), pdata.oMf[fid].rotation, atol=1e-6), name


def test_sensors_and_head_camera(mj):
    names = {mj.sensor(i).name for i in range(mj.nsensor)}
    for needed in (
        "imu_acc",
        "imu_gyro",
        "rightFootFT_force",
        "leftFootFT_torque",
        "rightPalmFT_force",
        "leftPalmFT_torque",
        "rightFootAcc",
        "leftFootAcc",
        "q_RKN",
        "dq_LF3",
    ):
        assert needed in names
    cam = mj.camera("head_camera")
    assert mj.body(cam.bodyid[0]).name == "Body_NK2"  # moves with the neck
    assert abs(float(cam.fovy[0]) - 58.0) < 1e-9
    assert tuple(mj.cam_resolution[cam.id]) == (640, 480)


def test_joint_names_are_hubo_ach_names():
    text = ROBOT_MJCF.read_text()
    joints = set(re.findall(r'<joint name="([A-Z0-9_]+)"', text))
    for old in ("RKP", "LKP", "REP", "LEP", "TSY"):
        assert old not in joints
    assert {"RKN", "LKN", "REB", "LEB", "WST", "NKY"} <= joints
