"""The robot commanded only through hubo-ref -> hubo-daemon -> CAN -> boards -> actuators, in lock-step."""

from __future__ import annotations

import numpy as np
import pytest

from executive.sim_session import SimSession
from lowlevel.joints import HOME_POSTURE, JOINT_SLOTS
from lowlevel.messages import HUBO_BOARD_CMD_DTYPE, ALL_JOINTS, BoardCommand, JointStatus, to_bytes
from sim_worlds.lockstep import ORDER_SUPERVISOR
from lowlevel.messages import read_state
from sim_worlds.robot_stack import CONTROL_PERIOD_S, PostureReference, SimulatedLowLevel
from sim_worlds.world_file import World, world_from_text


@pytest.fixture
def stack():
    sessions = []

    def make(world: World | None = None, boards_ready: bool = True, reference: dict | None = HOME_POSTURE):
        s = SimSession(world or world_from_text("seed: 0\n"))
        sessions.append(s)
        ll = s.attach_low_level(boards_ready=boards_ready)
        writer = None
        if reference is not None:
            writer = PostureReference(ll.channels.ref, reference)
            s.runner.add(writer, CONTROL_PERIOD_S, ORDER_SUPERVISOR)
        return s, ll, writer

    yield make
    for s in sessions:
        s.close()


def board_cmd(ll: SimulatedLowLevel, seq: int, command: BoardCommand, joint: str | None = None) -> None:
    msg = np.zeros((), dtype=HUBO_BOARD_CMD_DTYPE)
    msg["seq"], msg["command"] = seq, int(command)
    msg["joint"] = JOINT_SLOTS[joint] if joint else ALL_JOINTS
    ll.channels.board_cmd.put(to_bytes(msg))


@pytest.mark.slow  # over 20 s of wall time: in make test-all (CI), not make test
def test_stands_10_s_through_the_whole_low_level(stack):
    s, ll, _ = stack()
    s.run(10.0)
    st = read_state(ll.open_channels().state)
    assert not s.falls.fell and s.falls.max_tilt_seen_deg < 5.0
    assert st["loop"]["cycles"] == 2000  # 200 Hz for 10 s
    knee = JOINT_SLOTS["RKN"]
    assert abs(st["joint"]["pos"][knee] - HOME_POSTURE["RKN"]) < 0.01
    assert st["joint"]["status"][knee] & JointStatus.HOME_FLAG
    feet = st["ft"]["fz"][2] + st["ft"]["fz"][3]
    assert 330 < feet < 420  # the robot's weight less its feet, on the foot FT sensors
    assert 0.5 < st["bus"]["utilisation"][0] < 0.9


@pytest.mark.slow
def test_stands_30_s_through_the_whole_low_level(stack):
    s, ll, _ = stack()
    s.run(30.0)
    assert not s.falls.fell and s.falls.max_tilt_seen_deg < 5.0


def test_a_joint_moves_when_hubo_ref_says_so(stack):
    s, ll, writer = stack()
    s.run(1.0)
    target = dict(HOME_POSTURE, RSP=-0.6)
    s.runner.remove(writer)
    s.runner.add(PostureReference(ll.channels.ref, target), CONTROL_PERIOD_S, ORDER_SUPERVISOR)
    s.run(2.0)
    assert s.physics.data.joint("RSP").qpos[0] == pytest.approx(-0.6, abs=0.02)


def test_watchdog_holds_the_robot_when_hubo_ref_stops(stack):
    s, ll, writer = stack()
    s.run(1.5)
    s.runner.remove(writer)  # the process writing hubo-ref dies
    s.run(3.0)
    st = read_state(ll.open_channels().state)
    assert not s.falls.fell
    assert st["loop"]["ref_wait_cycles"] > 500  # 3 s of held cycles, less the 0.1 s grace
    assert ll.daemon.filter.stale


def test_board_commands_run_exactly_once_in_order(stack):
    s, ll, _ = stack()
    s.run(1.0)
    board_cmd(ll, 1, BoardCommand.BEEP, "RSP")
    board_cmd(ll, 2, BoardCommand.ZERO, "NKY")
    board_cmd(ll, 3, BoardCommand.CTRL_OFF, "LWY")
    s.run(0.5)
    done = [(c.seq, c.command, c.joint, c.outcome) for c in ll.daemon.commands]
    assert done == [(1, "BEEP", "RSP", "sent"), (2, "ZERO", "NKY", "sent"), (3, "CTRL_OFF", "LWY", "sent")]
    st = read_state(ll.open_channels().state)
    assert not st["joint"]["status"][JOINT_SLOTS["LWY"]] & JointStatus.CTRL_ON


def test_a_bad_board_command_is_refused_and_named(stack):
    s, ll, _ = stack()
    s.run(0.2)
    msg = np.zeros((), dtype=HUBO_BOARD_CMD_DTYPE)
    msg["seq"], msg["command"], msg["joint"] = 7, 999, 0
    ll.channels.board_cmd.put(to_bytes(msg))
    s.run(0.1)
    (rec,) = ll.daemon.commands
    assert rec.outcome.startswith("refused") and "unknown command 999" in rec.outcome


def test_boards_refuse_motion_until_homed_and_controlled(stack):
    s, ll, _ = stack(boards_ready=False, reference=None)
    s.physics.model.opt.gravity[:] = 0  # on a gantry: homing needs the robot to hang
    writer = PostureReference(ll.channels.ref, dict(HOME_POSTURE, RSP=-0.5))
    s.runner.add(writer, CONTROL_PERIOD_S, ORDER_SUPERVISOR)
    s.run(1.5)
    assert abs(s.physics.data.joint("RSP").qpos[0]) < 0.05  # not homed: the reference is refused
    board_cmd(ll, 1, BoardCommand.CTRL_ON, "RSP")
    s.run(0.1)
    assert ll.daemon.commands[-1].outcome == "refused: RSP is not active and homed"
    board_cmd(ll, 2, BoardCommand.HOME_ALL)
    s.run(3.0)
    board_cmd(ll, 3, BoardCommand.CTRL_ALL)
    s.run(2.0)
    st = read_state(ll.open_channels().state)
    assert st["joint"]["status"][JOINT_SLOTS["RSP"]] & JointStatus.HOME_FLAG
    assert s.physics.data.joint("RSP").qpos[0] == pytest.approx(-0.5, abs=0.03)


def test_one_percent_dropped_frames_still_stands_and_drops_are_counted(stack):
    s, ll, _ = stack(world_from_text("seed: 3\nbus: {drop_rate: 0.01}\n"))
    s.run(5.0)
    st = read_state(ll.open_channels().state)
    assert not s.falls.fell
    dropped = int(st["bus"]["frames_dropped"].sum())
    sent = int(st["bus"]["frames_sent"].sum()) + dropped
    assert 0.005 < dropped / sent < 0.015
    assert sum(h.lost_replies for h in ll.daemon.health.values()) > 0


def test_a_silent_board_is_flagged_while_the_cycle_keeps_its_rate(stack):
    s, ll, _ = stack(world_from_text("seed: 0\nbus: {silent_boards: [0x21]}\n"))  # EJMC1: LWY, LWP
    s.run(2.0)
    st = read_state(ll.open_channels().state)
    assert st["loop"]["cycles"] == 400
    assert ll.daemon.health[0x21].silent
    assert st["joint"]["status"][JOINT_SLOTS["LWP"]] & JointStatus.ENC_ERROR
    assert not st["joint"]["status"][JOINT_SLOTS["RWP"]] & JointStatus.ENC_ERROR
    assert not s.falls.fell


def test_hubo_state_is_published_only_once_every_answering_board_has_reported_its_encoders(stack):
    """On a lossy bus a board's first replies can be lost; a hubo-state published before then
    reads its joints as 0, and the supervisor would take that as the robot's posture and drive
    them there (a knee straightened at the first walk). Every hubo-state published reads every
    joint where the robot stands (within 5 deg of its posture half a second later, as it settles)."""
    s, ll, _ = stack(world_from_text("seed: 0\nbus: {drop_rate: 0.3}\n"))
    ch = ll.open_channels().state
    seen = []
    for _ in range(100):  # 0.1 s: the first replies, lost or not
        s.runner.step_once()
        st = read_state(ch)
        if st is not None:
            seen.append(st["joint"]["pos"].copy())
    s.run(0.5)
    later = read_state(ch)["joint"]["pos"]
    assert seen, "no hubo-state in the first 0.1 s"
    active = read_state(ch)["joint"]["active"].astype(bool)
    worst = max(float(np.max(np.abs(p - later)[active])) for p in seen)
    assert np.degrees(worst) < 5.0, f"a published joint read {np.degrees(worst):.1f} deg off where it stood"
