"""Real-time scheduling: a control thread asks for SCHED_FIFO and gets it or a reason, never an error."""

from __future__ import annotations

import os
import threading

import pytest

from lowlevel.realtime import enter_realtime, leave_realtime


def _in_thread(fn):
    out: list = []
    t = threading.Thread(target=lambda: out.append(fn()))
    t.start()
    t.join()
    return out[0]


def test_priority_zero_asks_for_nothing():
    got = _in_thread(lambda: (enter_realtime(0), os.sched_getscheduler(0)))
    assert got[0].policy == "SCHED_OTHER" and got[0].refused == "" and got[1] == os.SCHED_OTHER


@pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="no POSIX real-time scheduling here")
def test_fifo_is_granted_or_refused_with_a_reason_and_a_helper_thread_can_leave_it():
    def ask():
        got = enter_realtime(50)
        policy = os.sched_getscheduler(0)
        leave_realtime()
        return got, policy, os.sched_getscheduler(0)

    got, policy, after = _in_thread(ask)
    if got.policy == "SCHED_FIFO":
        assert got.priority == 50 and got.refused == "" and policy == os.SCHED_FIFO
    else:  # no CAP_SYS_NICE: the thread runs on, unprotected, and says why
        assert got.priority == 0 and "SCHED_FIFO 50" in got.refused and policy == os.SCHED_OTHER
    assert after == os.SCHED_OTHER
