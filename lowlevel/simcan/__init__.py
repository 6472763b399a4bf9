"""Simulated Hubo CAN buses in user space, as a python-can interface (`hubosim`).

A bus models CAN 2.0A at 1 Mbit/s bit by bit (stuffing, arbitration by identifier), counts
utilisation per control cycle and injects faults. Two transports: in-process on a SimCanHub
(lock-step, simulated clock) and cross-process over shared memory (real time, wall clock).
Nothing here may import MuJoCo or `sim_worlds`.
"""

from lowlevel.simcan.bus import INTERFACE_NAME, SimCanBus
from lowlevel.simcan.hub import SimCanHub, default_hub
from lowlevel.simcan.wire import BusFaults, BusStats, FrameFate

__all__ = ["INTERFACE_NAME", "BusFaults", "BusStats", "FrameFate", "SimCanBus", "SimCanHub", "default_hub"]
