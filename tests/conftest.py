"""Test session set-up: render off-screen on the CPU (EGL), as on a machine with no display or GPU."""

from __future__ import annotations

import os

# Before anything imports mujoco: without it MuJoCo tries a windowing system and aborts headless.
os.environ.setdefault("MUJOCO_GL", "egl")


import uuid  # noqa: E402
from collections.abc import Iterator  # noqa: E402

import pytest  # noqa: E402

from lowlevel.channel import MemoryNamespace, ShmNamespace  # noqa: E402
from sim_worlds.scene import ROBOT_MJCF  # noqa: E402
from supervisor.robot_model import RobotModel  # noqa: E402
from supervisor.self_collision import SelfCollisionGuard  # noqa: E402
from tests.channel_helpers import Namespace, unlink_all  # noqa: E402


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """The slow end-to-end runs first, in their files' order, then the rest: a mission of minutes
    that starts last is the whole suite's tail, while the many short tests fill in around the long
    ones. The Makefile runs two workers with xdist's work stealing: the first worker is dealt the
    first half of this order (every slow test), the second the rest, and a worker that runs dry
    takes half of what the other has left from its end, so the slow tests end up split between
    both. xdist's default `load` never moves a test once dealt and leaves all of them on one."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    """The Hubo2+ model the supervisor and skills use (Pinocchio, from the MJCF)."""
    return RobotModel(ROBOT_MJCF)


@pytest.fixture(scope="module")
def guard(robot: RobotModel) -> SelfCollisionGuard:
    """The supervisor's self-collision guard on that model."""
    return SelfCollisionGuard(robot)


@pytest.fixture
def shm_ns() -> Iterator[ShmNamespace]:
    """A shared-memory channel namespace of its own (a fresh prefix), emptied afterwards."""
    ns = ShmNamespace(prefix=f"test-{uuid.uuid4().hex[:12]}-")
    yield ns
    unlink_all(ns)


@pytest.fixture(params=["shm", "memory"])
def ns(request: pytest.FixtureRequest, shm_ns: ShmNamespace) -> Namespace:
    """Each channel backing in turn: shared memory, then in-process memory."""
    return shm_ns if request.param == "shm" else MemoryNamespace()
