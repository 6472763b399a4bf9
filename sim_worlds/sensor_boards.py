"""The robot's simulated sensor boards: FT, IMU and foot-accelerometer requests answered on the CAN bus.

A sensor board answers a request with the noisy reading of its sensor (`sim_worlds.sensors`),
clipped at the end of its frame's range as a real sensor clips, and packed straight into the
frame's compiled layout; a NULL request re-zeroes it (an FT keeps the load it carries). It reads
the simulation only through the sensor suite; `sim_worlds.boards` puts it on a bus.
"""

from __future__ import annotations

import math

import can
import numpy as np

from lowlevel import can_protocol as cp
from lowlevel.board_map import SensorBoard, SensorKind
from lowlevel.can_dbc import layout
from lowlevel.can_protocol import SensorRequestKind
from sim_worlds.sensors import SensorSuite

SENSOR_SITES = {
    0x30: "rightFootFT",
    0x31: "leftFootFT",
    0x35: "rightPalmFT",
    0x36: "leftPalmFT",
    0x33: "rightFootAcc",
    0x34: "leftFootAcc",
}


class SensorBoardSim:
    def __init__(self, board: SensorBoard, sensors: SensorSuite):
        self.board, self._sensors = board, sensors
        self._offset = np.zeros(3)
        base = cp.FT_BASE if board.kind is SensorKind.FT else cp.IMU_BASE
        self._reply_id = base + board.sensor_no
        self._layout = layout(self._reply_id)
        # Where each signal saturates, in DBC order (the order the reply packs them).
        self._limits = [(s.minimum, s.maximum) for s in self._layout.signals]

    def on_request(self, req: cp.SensorRequest) -> list[can.Message]:
        n = self.board.number
        if req.request is SensorRequestKind.NULL:
            self._offset = np.asarray(self._raw())
            if self.board.kind is SensorKind.FT:
                self._offset[2] = 0.0  # nulling an FT keeps the load it carries: only moments re-zero
            return []
        if self.board.kind is SensorKind.IMU:
            imu = self._sensors.imu()
            values = [imu.tilt_x, imu.tilt_y, imu.rate_x, imu.rate_y]
        else:
            raw, offset = self._raw(), self._offset
            values = [raw[0] - float(offset[0]), raw[1] - float(offset[1]), raw[2] - float(offset[2])]
        clipped = self._saturate(values)
        if not all(math.isfinite(v) for v in clipped):
            reply = {SensorKind.FT: cp.ft_reply, SensorKind.ACCEL: cp.accel_reply, SensorKind.IMU: cp.imu_reply}
            return [reply[self.board.kind](n, *clipped)]  # raises, naming the signal that is not finite
        raws = [s.to_raw(v) for s, v in zip(self._layout.signals, clipped, strict=True)]
        return [cp.frame_message(self._reply_id, self._layout.pack(raws))]

    def _saturate(self, values: list[float]) -> list[float]:
        """A real sensor clips at the end of its range; so does this one, at the frame's."""
        return [min(max(v, lo), hi) for (lo, hi), v in zip(self._limits, values, strict=True)]

    def _raw(self) -> tuple[float, float, float]:
        if self.board.kind is SensorKind.FT:
            r = self._sensors.ft(SENSOR_SITES[self.board.number])
            return (r.mx, r.my, r.fz)
        if self.board.kind is SensorKind.ACCEL:
            return self._sensors.foot_accelerometer(SENSOR_SITES[self.board.number])
        return (0.0, 0.0, 0.0)
