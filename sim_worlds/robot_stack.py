"""The simulated robot's low level in lock-step: channels, two CAN buses, the boards and hubo-daemon.

Wires, on one `LockstepRunner`, within each 1 ms tick:
  daemon.send_phase (200 Hz) -> boards answer (1 kHz) -> daemon.receive_phase (200 Hz)
  -> [supervisor / executive] -> boards drive the actuators (1 kHz) -> physics.
Channels live in a `MemoryNamespace` (one process); the buses are `hubosim` buses on a hub whose
clock is the simulated clock, with the world file's faults. Everything above the daemon talks to
the robot only through `hubo-ref`, `hubo-state` and `hubo-board-cmd`, exactly as in real time.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lowlevel import board_map as bm
from lowlevel.channel import Channel, MemoryNamespace
from lowlevel.daemon import DaemonConfig, HuboDaemon, create_channels
from lowlevel.joint_limits import read_joint_limits
from lowlevel.joints import JOINT_SLOTS
from lowlevel.messages import HUBO_BOARD_CMD, HUBO_REF, HUBO_REF_DTYPE, HUBO_STATE, REF_FILTER, to_bytes
from lowlevel.simcan import BusFaults, SimCanBus, SimCanHub
from sim_worlds.boards import BoardRack
from sim_worlds.lockstep import ORDER_ACTUATION, ORDER_LOWLEVEL, LockstepRunner
from sim_worlds.physics import Physics
from sim_worlds.scene import ROBOT_MJCF
from sim_worlds.sensors import SensorSuite
from sim_worlds.world_file import World

CONTROL_PERIOD_S = 0.005


def bus_faults(world: World, bus_index: int) -> BusFaults:
    b = world.bus
    return BusFaults(
        drop_rate=b.drop_rate,
        corrupt_rate=b.corrupt_rate,
        silent_boards=frozenset(n for n in b.silent_boards if n in _boards_on(bus_index)),
        bus_off=b.bus_off == ("lower", "upper")[bus_index],
        seed=world.seed * 2 + bus_index,
    )


def _boards_on(bus_index: int) -> set[int]:
    return {b.number for b in bm.boards_on_bus(bus_index)} | {s.number for s in bm.sensors_on_bus(bus_index)}


class _Phase:
    def __init__(self, name: str, fn):
        self.name, self.step = name, fn


@dataclass
class LowLevelChannels:
    ref: Channel
    state: Channel
    board_cmd: Channel


class SimulatedLowLevel:
    """hubo-daemon, the boards and the buses of one simulated robot, stepped by `runner`."""

    def __init__(
        self,
        world: World,
        physics: Physics,
        runner: LockstepRunner,
        boards_ready: bool = True,
        daemon_config: DaemonConfig = DaemonConfig(),
    ):
        self.namespace = MemoryNamespace()
        self.channels = LowLevelChannels(*create_channels(self.namespace))
        self.hub = SimCanHub(clock=lambda: runner.now_s, cycle_period_s=CONTROL_PERIOD_S)
        sensors = SensorSuite(physics.model, physics.data, world.sensors, seed=world.seed)
        daemon_buses, self.racks = {}, []
        for index, name in enumerate(bm.BUS_NAMES):
            faults = bus_faults(world, index)
            daemon_buses[index] = SimCanBus(channel=name, hub=self.hub, faults=faults)
            rack_bus = SimCanBus(channel=name, hub=self.hub)
            self.racks.append(BoardRack(rack_bus, index, physics, sensors, ready=boards_ready))
        self.buses = daemon_buses
        self.daemon = HuboDaemon(
            daemon_buses,
            self.channels.ref,
            self.namespace.open(HUBO_STATE),
            self.namespace.open(HUBO_BOARD_CMD),
            read_joint_limits(ROBOT_MJCF),
            daemon_config,
        )
        runner.add(_Phase("daemon-send", self.daemon.send_phase), CONTROL_PERIOD_S, ORDER_LOWLEVEL)
        for rack in self.racks:
            runner.add(_Phase(f"{rack.name}-service", rack.service), physics.timestep_s, ORDER_LOWLEVEL + 1)
        runner.add(_Phase("daemon-receive", self.daemon.receive_phase), CONTROL_PERIOD_S, ORDER_LOWLEVEL + 2)
        for rack in self.racks:
            runner.add(_Phase(f"{rack.name}-actuate", rack.actuate), physics.timestep_s, ORDER_ACTUATION)

    def close(self) -> None:
        for bus in [*self.buses.values(), *(r.bus for r in self.racks)]:
            bus.shutdown()

    def open_channels(self) -> LowLevelChannels:
        """Fresh handles (own reader cursors) on the three channels, for a client of the low level."""
        return LowLevelChannels(*(self.namespace.open(n) for n in (HUBO_REF, HUBO_STATE, HUBO_BOARD_CMD)))


class PostureReference:
    """Writes one posture to hubo-ref every cycle: the stand-in for the supervisor when standing."""

    name = "posture_reference"

    def __init__(self, ref_channel: Channel, posture: dict[str, float], mode: int = REF_FILTER):
        self._ch = ref_channel
        self._msg = np.zeros((), dtype=HUBO_REF_DTYPE)
        for joint, value in posture.items():
            self._msg["ref"][JOINT_SLOTS[joint]] = value
        self._msg["mode"][:] = mode

    def step(self, now_s: float) -> None:
        self._msg["seq"] += 1
        self._msg["time"] = now_s
        self._ch.put(to_bytes(self._msg))
