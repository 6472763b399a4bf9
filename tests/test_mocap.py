"""Motion capture: the shipped BVH clip read with bvhio, mapped onto the arms, filtered by the
supervisor's checks, and played by the play_mocap skill on the lock-step stack and by the
`hubo-drc mocap` command."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import rerun.chunk as rc

from executive.cli import main

from lowlevel.joints import HOME_POSTURE
from motion.body_checks import Stand
from motion.mocap_retarget import MocapError, MocapRetargeter, load_bvh, resample
from sim_worlds.lockstep import ORDER_OBSERVER
from sim_worlds.referee import Referee
from sim_worlds.scene import ROBOT_MJCF
from sim_worlds.world_file import world_from_text
from skills.play_mocap import PlayMocap
from supervisor.otg import limits_from_mjcf
from supervisor.robot_model import RobotModel

CLIP = Path(__file__).resolve().parents[1] / "mocap" / "wave.bvh"


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return RobotModel(ROBOT_MJCF)


@pytest.fixture(scope="module")
def motion(robot):
    stand = Stand({j: HOME_POSTURE.get(j, 0.0) for j in robot.joints})
    return MocapRetargeter(robot).retarget(load_bvh(CLIP), stand)


def test_the_clip_is_read_in_the_robots_axes():
    clip = load_bvh(CLIP)
    assert clip.frames == 120 and clip.frame_s == pytest.approx(1 / 30)
    # at rest the arms hang; half-way through the right upper arm points out to the robot's right
    assert clip.directions["right"][0, 0] == pytest.approx([0, 0, -1], abs=1e-6)
    assert clip.directions["right"][45, 0, 1] < -0.9


def test_the_rest_pose_maps_to_home_and_the_raised_arm_away_from_it(motion):
    names = motion.joint_names
    home = np.array([HOME_POSTURE.get(j, 0.0) for j in names])
    assert np.allclose(motion.mapped[0], home, atol=1e-3)
    assert np.allclose(motion.mapped[-1], home, atol=0.05)
    assert motion.mapped[45, names.index("RSR")] < -1.2  # out to the side (negative roll for the right arm)
    assert np.allclose(motion.mapped[:, names.index("LSR")], 0.0, atol=1e-3)  # the left arm stays down


def test_the_played_motion_keeps_the_joints_limits_and_ends_at_rest(robot, motion):
    limits = limits_from_mjcf(robot.mjcf_path, motion.joint_names)
    samples = resample(motion, 0.005)
    v = np.diff(samples, axis=0) / 0.005
    assert np.all(np.abs(v) <= limits.v_max)
    assert np.all(samples >= limits.q_min) and np.all(samples <= limits.q_max)
    assert np.max(np.abs(v[-1])) < 0.05
    report = motion.report.as_dict()
    assert report["frames"] == 120 and report["frames_refused"] == 0
    assert set(report["rms_error_deg_by_joint"]) == set(motion.joint_names)


def test_a_file_that_is_not_bvh_is_a_clear_error(tmp_path):
    bad = tmp_path / "clip.bvh"
    bad.write_text("HIERARCHY\nROOT Hips\n{\n")  # cut off before its MOTION section
    with pytest.raises(MocapError, match="clip.bvh"):
        load_bvh(bad)
    with pytest.raises(MocapError, match="no such file"):
        load_bvh(tmp_path / "missing.bvh")


@pytest.mark.slow
def test_play_mocap_plays_the_clip_balanced_and_free_of_self_collision(skill_sim):
    sim = skill_sim(world_from_text("valve: null\n"), settle_s=0.5)
    referee = Referee(sim.session.physics)
    sim.session.runner.add(referee, 0.005, ORDER_OBSERVER)
    run = sim.run(PlayMocap(sim.ctx, {}), timeout_s=30.0)
    assert run.succeeded, run.reason
    assert run.refusals == []
    assert referee.self_collision_cycles == 0 and referee.min_cop_margin_m > 0.0
    assert run.outputs["mocap"]["frames"] == 120


@pytest.mark.slow
def test_the_mocap_command_plays_the_clip_standing_with_the_person_in_the_recording(tmp_path):
    out = tmp_path / "mocap"
    assert main(["mocap", str(CLIP), "--out", str(out)]) == 0
    result = json.loads((out / "result.json").read_text())
    assert result["outcome"] == "success" and result["fell"] is False, result["reason"]
    referee = result["referee"]
    assert referee["torque_limit_cycles"] == 0 and referee["self_collision_cycles"] == 0
    assert result["supervisor"]["refusals"] == {}
    figures = result["attempts"][0]["figures"]  # the skill's: frames, RMS error per joint, why shaped
    assert figures["frames"] == 120 and figures["frames_refused"] == 0 and "rms_error_deg_REB" in figures
    # the person is drawn in the run's one recording, in the 3D world beside the robot
    entities = {chunk.entity_path for chunk in rc.RrdReader(out / "recording.rrd").stream()}
    assert "/world/human/skeleton" in entities and "/world/bodies/Body_Hip" in entities
    assert sorted(p.name for p in out.glob("*.rrd")) == ["recording.rrd"]
