"""The world file: its schema, defaults, ranges and loading, in one place.

A world file (YAML) fully determines a simulated world: the valve, what it is mounted on, the
robot's start pose, lighting, distractors, sensor noise, bus faults and disturbances (pushes on
the robot's bodies, at a time or when a node of the mission starts). Every default and every
range lives in the models below (the README's table is checked against them by a test); every
number is finite; nothing may overlap the robot at its start, and the valve must be within its
reach (`sim_worlds.start_clearance` measures both). This module only describes and validates;
building the scene is `sim_worlds.scene`'s job.
"""

from __future__ import annotations

import functools
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, model_validator

from lowlevel.board_map import is_board
from lowlevel.config_files import ConfigError, KeyPath, KeyProblems, LoadedYaml, parse_yaml, read_yaml, validate
from sim_worlds.start_clearance import ARENA_HALF_M, start_problems

Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Rgb = Annotated[list[Annotated[float, Field(ge=0.0, le=1.0)]], Field(min_length=3, max_length=3)]
DISTRACTOR_HEIGHT_M = (0.0, 3.0)
VALVE_HEIGHT_M = (0.5, 1.6)


def _in_arena(position: list[float]) -> list[float]:
    for axis, value in zip("xy", position[:2], strict=True):
        if not -ARENA_HALF_M <= value <= ARENA_HALF_M:
            raise ValueError(
                f"{axis} {value:g} m is off the floor; x and y are within {-ARENA_HALF_M:g} to {ARENA_HALF_M:g} m"
            )
    return position


def _distractor_height(position: list[float]) -> list[float]:
    lo, hi = DISTRACTOR_HEIGHT_M
    if not lo <= position[2] <= hi:
        raise ValueError(f"z {position[2]:g} m is outside {lo:g} to {hi:g} m (the floor is at z = 0)")
    return position


Position = Annotated[Vec3, AfterValidator(_in_arena)]
Length = Annotated[float, Field(ge=0.01, le=3.0)]


class _Strict(BaseModel):
    # strict: a quoted "1.5" or `yes` is a mistake in a world file, not a number or a flag;
    # no nan or inf: every number of a world is finite.
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)


def _valve_height(position: list[float]) -> list[float]:
    lo, hi = VALVE_HEIGHT_M
    if not lo <= position[2] <= hi:
        raise ValueError(
            f"the valve's height z {position[2]:g} m is outside {lo:g} to {hi:g} m (within the robot's reach)"
        )
    return position


class Valve(_Strict):
    type: Literal["wheel", "lever"] = "wheel"
    position: Annotated[Position, AfterValidator(_valve_height)] = Field(default_factory=lambda: [1.6, 0.0, 1.02])
    yaw_deg: Annotated[float, Field(ge=-180.0, le=180.0)] = 180.0
    radius_m: Annotated[float, Field(ge=0.10, le=0.20)] = 0.19
    handle_length_m: Annotated[float, Field(ge=0.15, le=0.50)] = 0.33
    resistance_n: Annotated[float, Field(ge=0.0, le=60.0)] = 15.0
    color: Rgb = Field(default_factory=lambda: [0.80, 0.08, 0.06])
    mount: Literal["wall", "stand"] = "wall"
    spokes: Annotated[int, Field(ge=2, le=6)] = 3
    rim_tube_radius_m: Annotated[float, Field(ge=0.008, le=0.025)] = 0.014


class Start(_Strict):
    x: Annotated[float, Field(ge=-ARENA_HALF_M, le=ARENA_HALF_M)] = 0.0
    y: Annotated[float, Field(ge=-ARENA_HALF_M, le=ARENA_HALF_M)] = 0.0
    yaw_deg: Annotated[float, Field(ge=-180.0, le=180.0)] = 0.0


class Robot(_Strict):
    start: Start = Field(default_factory=Start)


class Lighting(_Strict):
    scale: Annotated[float, Field(ge=0.3, le=2.0)] = 1.0


class _Distractor(_Strict):
    position: Annotated[Position, AfterValidator(_distractor_height)]
    yaw_deg: Annotated[float, Field(ge=-180.0, le=180.0)] = 180.0
    color: Rgb = Field(default_factory=lambda: [0.1, 0.3, 0.8])


class Disk(_Distractor):
    kind: Literal["disk"]
    radius_m: Annotated[float, Field(ge=0.03, le=0.4)] = 0.15
    thickness_m: Annotated[float, Field(ge=0.005, le=0.1)] = 0.02


class Ring(_Distractor):
    kind: Literal["ring"]
    radius_m: Annotated[float, Field(ge=0.05, le=0.4)] = 0.15
    tube_radius_m: Annotated[float, Field(ge=0.005, le=0.03)] = 0.012


class Pipe(_Distractor):
    kind: Literal["pipe"]
    radius_m: Annotated[float, Field(ge=0.01, le=0.2)] = 0.04
    length_m: Annotated[float, Field(ge=0.1, le=3.0)] = 1.0
    vertical: bool = False


class Ball(_Distractor):
    kind: Literal["ball"]
    radius_m: Annotated[float, Field(ge=0.02, le=0.4)] = 0.1


class Box(_Distractor):
    kind: Literal["box"]
    size_m: Annotated[list[Length], Field(min_length=3, max_length=3)] = Field(default_factory=lambda: [0.2, 0.2, 0.2])


Distractor = Annotated[Disk | Ring | Pipe | Ball | Box, Field(discriminator="kind")]


class Sensors(_Strict):
    imu_gyro_noise_rad_s: Annotated[float, Field(ge=0.0, le=0.5)] = 0.002
    imu_acc_noise_m_s2: Annotated[float, Field(ge=0.0, le=2.0)] = 0.02
    ft_force_noise_n: Annotated[float, Field(ge=0.0, le=20.0)] = 0.5
    ft_torque_noise_nm: Annotated[float, Field(ge=0.0, le=5.0)] = 0.05
    depth_noise_m_at_1m: Annotated[float, Field(ge=0.0, le=0.05)] = 0.001
    color_noise: Annotated[float, Field(ge=0.0, le=50.0)] = 2.0


def _board_ranges() -> str:
    numbers = [n for n in range(64) if is_board(n)]
    runs: list[list[int]] = []
    for n in numbers:
        if runs and n == runs[-1][-1] + 1:
            runs[-1].append(n)
        else:
            runs.append([n])
    return ", ".join(f"0x{r[0]:02X}" if len(r) == 1 else f"0x{r[0]:02X}-0x{r[-1]:02X}" for r in runs)


_BOARD_RANGES = _board_ranges()


class Bus(_Strict):
    drop_rate: Annotated[float, Field(ge=0.0, le=0.5)] = 0.0
    corrupt_rate: Annotated[float, Field(ge=0.0, le=0.5)] = 0.0
    silent_boards: list[Annotated[int, Field(ge=0, le=63)]] = Field(default_factory=list)
    bus_off: Literal["none", "lower", "upper"] = "none"

    @model_validator(mode="after")
    def _boards_exist(self) -> Bus:
        problems: list[tuple[KeyPath, str]] = []
        for i, number in enumerate(self.silent_boards):
            if not is_board(number):
                problems.append((("silent_boards", i), f"no board 0x{number:02X}; the boards are {_BOARD_RANGES}"))
            elif number in self.silent_boards[:i]:
                problems.append((("silent_boards", i), f"board 0x{number:02X} is listed twice"))
        if problems:
            raise KeyProblems(problems)
        return self


ROBOT_MJCF = Path(__file__).with_name("robots") / "hubo2plus.xml"
PUSH_FORCE_MAX_N = 500.0


@functools.cache
def robot_bodies() -> tuple[str, ...]:
    """The robot model's body names (read from its MJCF: no MuJoCo needed to check a world file)."""
    return tuple(b.get("name") for b in ET.parse(ROBOT_MJCF).iter("body") if b.get("name"))


class Disturbance(_Strict):
    """A push: `force_n` (world frame) on the robot's `body` for `duration_s`, from `at_s` of
    mission time or from when the mission's node `at_node` first starts (one of the two)."""

    at_s: Annotated[float, Field(ge=0.0, le=3600.0)] | None = None
    at_node: Annotated[str, Field(min_length=1, max_length=200)] | None = None
    body: str = "Body_Torso"
    force_n: Annotated[
        list[Annotated[float, Field(ge=-PUSH_FORCE_MAX_N, le=PUSH_FORCE_MAX_N)]], Field(min_length=3, max_length=3)
    ]
    duration_s: Annotated[float, Field(gt=0.0, le=10.0)] = 0.2

    @model_validator(mode="after")
    def _when_and_where(self) -> Disturbance:
        problems: list[tuple[KeyPath, str]] = []
        if (self.at_s is None) == (self.at_node is None):
            problems.append(((), "give exactly one of at_s (seconds of mission time) or at_node (a node's name)"))
        if self.body not in robot_bodies():
            problems.append(
                (("body",), f"no body {self.body!r} on the robot; its bodies are {', '.join(robot_bodies())}")
            )
        if problems:
            raise KeyProblems(problems)
        return self


class HeldBall(_Strict):
    """A ball held in the right hand's fingers at the start (a baseball by default: 73 mm, 0.145 kg)."""

    radius_m: Annotated[float, Field(ge=0.025, le=0.045)] = 0.0365
    mass_kg: Annotated[float, Field(ge=0.05, le=0.3)] = 0.145
    friction: Annotated[float, Field(ge=0.3, le=2.0)] = 1.0
    color: Rgb = Field(default_factory=lambda: [0.95, 0.95, 0.9])


class World(_Strict):
    """A whole world. `valve: null` builds a world with no valve (for "not found" tests)."""

    name: Annotated[str, Field(min_length=1, max_length=200)] = "world"
    seed: Annotated[int, Field(ge=0, le=2**32 - 1)] = 0
    valve: Valve | None = Field(default_factory=Valve)
    robot: Robot = Field(default_factory=Robot)
    lighting: Lighting = Field(default_factory=Lighting)
    distractors: Annotated[list[Distractor], Field(max_length=16)] = Field(default_factory=list)
    sensors: Sensors = Field(default_factory=Sensors)
    bus: Bus = Field(default_factory=Bus)
    ball: HeldBall | None = None
    disturbances: Annotated[list[Disturbance], Field(max_length=32)] = Field(default_factory=list)

    @model_validator(mode="after")
    def _clear_of_the_robot(self) -> World:
        problems = start_problems(self)
        if problems:
            raise KeyProblems(problems)
        return self


def _known_keys() -> dict[KeyPath, list[str]]:
    known: dict[KeyPath, list[str]] = {}

    def walk(model: type[BaseModel], path: KeyPath) -> None:
        known[path] = list(model.model_fields)
        for name, field in model.model_fields.items():
            ann = field.annotation
            for candidate in getattr(ann, "__args__", ()) or (ann,):
                if isinstance(candidate, type) and issubclass(candidate, BaseModel):
                    walk(candidate, path + (name,))

    walk(World, ())
    # Distractors are a tagged union inside a list: their keys are those of every kind.
    known[("distractors",)] = list(dict.fromkeys(k for m in (Disk, Ring, Pipe, Ball, Box) for k in m.model_fields))
    known[("disturbances",)] = list(Disturbance.model_fields)
    return known


KNOWN_KEYS = _known_keys()

DEFAULT_WORLD_PATH = Path(__file__).with_name("worlds") / "valve_wheel.yaml"


def world_from_doc(doc: LoadedYaml) -> World:
    """Validate a parsed world document; raises ConfigError naming file, line and key."""
    return validate(doc, World, KNOWN_KEYS)


def load_world(path: str | Path) -> World:
    """Read and validate a world file."""
    return world_from_doc(read_yaml(path))


def world_from_text(text: str, source: str = "<world>") -> World:
    return world_from_doc(parse_yaml(text, source))


__all__ = [
    "World",
    "Valve",
    "Start",
    "Robot",
    "Lighting",
    "Sensors",
    "Bus",
    "Disturbance",
    "Disk",
    "Ring",
    "Pipe",
    "Ball",
    "Box",
    "Distractor",
    "HeldBall",
    "load_world",
    "world_from_text",
    "DEFAULT_WORLD_PATH",
    "ConfigError",
    "KNOWN_KEYS",
]
