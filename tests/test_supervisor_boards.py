"""A silent motor board (world file `bus.silent_boards`) on the real lock-step stack: the supervisor
refuses motions of its joints naming the board, and nothing of the refused group moves."""

from __future__ import annotations

import numpy as np
import pytest

from executive.sim_session import SimSession
from lowlevel.joints import HOME_POSTURE, HUBO2PLUS_JOINTS
from sim_worlds.world_file import world_from_text
from supervisor.client import SupervisorClient
from supervisor.loop import SupervisorConfig
from supervisor.requests import GROUPS, Guarantee, Verdict

ARM = GROUPS["right_arm"]


@pytest.fixture
def silent_shoulder():
    s = SimSession(world_from_text("seed: 0\nbus: {silent_boards: [0x08]}\n"))  # JMC8: RSP, RSR
    sup = s.attach_supervisor(SupervisorConfig(ankle_balance=False))
    client = SupervisorClient.open("test", s.namespace, clock=lambda: s.runner.now_s)
    s.run(1.0)  # the daemon's startup hold; the board is flagged silent within 0.1 s
    yield s, sup, client
    s.close()


def answers_to(client: SupervisorClient, s: SimSession, seq: int):
    for _ in range(10):
        s.run(0.005)
        for a in client.answers():
            if a.request_seq == seq:
                return a
    raise AssertionError(f"no answer to request {seq}")


def arm_joints(s: SimSession) -> np.ndarray:
    return np.array([s.physics.data.joint(j).qpos[0] for j in ARM])


def test_motions_of_a_silent_boards_joints_are_refused_naming_it_and_nothing_moves(silent_shoulder):
    s, sup, client = silent_shoulder
    before, reference = arm_joints(s), sup.reference
    assert reference is not None
    seq = client.target("right_arm", {j: HOME_POSTURE.get(j, 0.0) - 0.3 * (j == "REB") for j in ARM}, lease_s=5.0)
    answer = answers_to(client, s, seq)
    assert answer.verdict is Verdict.REFUSED and answer.guarantee is Guarantee.BOARD
    assert answer.subject == "JMC8 (0x08)"
    assert "board JMC8 (0x08) is silent (no encoder for RSP): right_arm holds" in answer.detail
    s.run(1.0)
    np.testing.assert_allclose(arm_joints(s), before, atol=0.01)  # the elbow on its live board did not move
    idx = [HUBO2PLUS_JOINTS.index(j) for j in ARM]
    now = sup.reference
    assert now is not None
    np.testing.assert_array_equal(now[idx], reference[idx])
    # The boards that answer still move their joints.
    seq = client.target("left_arm", {j: HOME_POSTURE.get(j, 0.0) - 0.3 * (j == "LEB") for j in GROUPS["left_arm"]})
    assert answers_to(client, s, seq).verdict is Verdict.ACCEPTED
    assert not s.falls.fell
