"""Real-time scheduling for the processes on the wall clock: SCHED_FIFO and locked memory.

Hubo-Ach's daemon ran as a real-time task so that the 200 Hz control cycle never waits behind
the camera, the planner or the logger. On Linux the same is asked of the kernel here: the calling
thread moves to SCHED_FIFO at a priority (the daemon above the supervisor above the simulated
robot), and the daemon's pages are locked so a cycle never waits on a page fault. Where the
kernel refuses (no CAP_SYS_NICE, a container without real-time budget), the thread stays as it
was and the refusal is reported, never raised: the process still runs, only its deadlines are no
longer protected. It changes scheduling only; it starts no thread and times nothing.
"""

from __future__ import annotations

import ctypes
import dataclasses
import errno
import os
from dataclasses import dataclass
from typing import Final

#: The priorities the real-time processes start with (1-99, higher runs first): hubo-daemon's cycle
#: carries every reference to the boards, the supervisor's feeds it, and the simulated robot's
#: physics answers them (it stands in for hardware, which keeps its clock whatever the robot's
#: software does). The executive and the camera's rendering stay ordinary tasks: they plan and
#: see at their own pace and must never take the CPU from the loops below them.
DAEMON_PRIORITY: Final = 80
SUPERVISOR_PRIORITY: Final = 70
SIM_PRIORITY: Final = 60

_MCL_CURRENT: Final = 1
_MCL_FUTURE: Final = 2


@dataclass(frozen=True)
class Scheduling:
    """What the kernel granted a thread: its policy, priority and whether memory is locked."""

    policy: str  #: "SCHED_FIFO" or "SCHED_OTHER"
    priority: int
    memory_locked: bool
    refused: str = ""  #: why a request was refused, empty when all was granted

    def figures(self) -> dict[str, object]:
        return dataclasses.asdict(self)


def _lock_memory() -> str:
    """mlockall(MCL_CURRENT | MCL_FUTURE); an empty string when granted, else why not."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
    except OSError as err:
        return f"mlockall unavailable: {err}"
    if libc.mlockall(_MCL_CURRENT | _MCL_FUTURE) == 0:
        return ""
    code = ctypes.get_errno()
    return f"mlockall: {os.strerror(code)} ({errno.errorcode.get(code, code)})"


def enter_realtime(priority: int, lock_memory: bool = False) -> Scheduling:
    """Move the calling thread to SCHED_FIFO at `priority` (0 asks for nothing) and optionally lock memory."""
    if priority <= 0 or not hasattr(os, "sched_setscheduler"):
        reason = "" if priority <= 0 else "this system has no sched_setscheduler"
        return Scheduling("SCHED_OTHER", 0, False, reason)
    refusals = []
    try:
        top = os.sched_get_priority_max(os.SCHED_FIFO)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(min(priority, top)))
        policy, granted = "SCHED_FIFO", min(priority, top)
    except OSError as err:
        policy, granted = "SCHED_OTHER", 0
        refusals.append(f"SCHED_FIFO {priority}: {err.strerror or err}")
    locked = False
    if lock_memory:
        why = _lock_memory()
        locked = not why
        if why:
            refusals.append(why)
    return Scheduling(policy, granted, locked, "; ".join(refusals))


def leave_realtime() -> None:
    """Put the calling thread back to SCHED_OTHER: for helper threads of a real-time process."""
    if hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        except OSError:
            pass  # a thread that could not be raised needs no lowering
