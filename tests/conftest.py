"""Test session set-up: render off-screen on the CPU (EGL), as on a machine with no display or GPU."""

from __future__ import annotations

import os

# Before anything imports mujoco: without it MuJoCo tries a windowing system and aborts headless.
os.environ.setdefault("MUJOCO_GL", "egl")


import pytest  # noqa: E402

from sim_worlds.scene import ROBOT_MJCF  # noqa: E402
from supervisor.robot_model import RobotModel  # noqa: E402
from supervisor.self_collision import SelfCollisionGuard  # noqa: E402


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    """The Hubo2+ model the supervisor and skills use (Pinocchio, from the MJCF)."""
    return RobotModel(ROBOT_MJCF)


@pytest.fixture(scope="module")
def guard(robot: RobotModel) -> SelfCollisionGuard:
    """The supervisor's self-collision guard on that model."""
    return SelfCollisionGuard(robot)
