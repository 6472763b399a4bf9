"""What the robot's sensors would read: MuJoCo's sensor values with the world file's noise added.

The sensor boards (`sim_worlds.boards`) report these over the bus. Noise is Gaussian, drawn from the
world's seeded generator, so a run is repeatable. Readings are in the sensor's own frame, as the
hardware gives them. It reads the simulation and never changes it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from sim_worlds.world_file import Sensors

FT_SITES = ("rightPalmFT", "leftPalmFT", "rightFootFT", "leftFootFT")
FOOT_ACCELEROMETERS = ("leftFootAcc", "rightFootAcc")


@dataclass(frozen=True)
class FTReading:
    mx: float  # N m, about the sensor's x
    my: float  # N m
    fz: float  # N, along the sensor's z (positive: load pressing the foot onto the ground)


@dataclass(frozen=True)
class ImuReading:
    tilt_x: float  # rad, roll of the pelvis from upright
    tilt_y: float  # rad, pitch
    rate_x: float  # rad/s
    rate_y: float  # rad/s
    acc: tuple[float, float, float]  # m/s^2, specific force in the IMU frame


class SensorSuite:
    """Noisy readings of the robot's FT sensors, IMU and foot accelerometers."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, noise: Sensors, seed: int):
        self._m, self._d, self._noise = model, data, noise
        self._rng = np.random.default_rng(seed)
        self._adr = {model.sensor(i).name: (model.sensor_adr[i], model.sensor_dim[i]) for i in range(model.nsensor)}

    def _read(self, name: str) -> np.ndarray:
        adr, dim = self._adr[name]
        return self._d.sensordata[adr : adr + dim]

    def _n(self, sigma: float, size: int | None = None):
        if sigma <= 0.0:
            return 0.0 if size is None else np.zeros(size)
        return self._rng.normal(0.0, sigma, size)

    def ft(self, site: str) -> FTReading:
        # MuJoCo reports the force the child (foot, palm) exerts on its parent, in the site frame;
        # for a foot on the ground that is the ground reaction pushing up: +z. Hubo's FT reads
        # the same sign for a loaded foot.
        f = self._read(f"{site}_force")
        t = self._read(f"{site}_torque")
        n = self._noise
        return FTReading(
            float(t[0] + self._n(n.ft_torque_noise_nm)),
            float(t[1] + self._n(n.ft_torque_noise_nm)),
            float(-f[2] + self._n(n.ft_force_noise_n)),
        )

    def imu(self) -> ImuReading:
        q = self._read("imu_quat")
        w, x, y, z = (float(c) for c in q)
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        gyro = self._read("imu_gyro")
        acc = self._read("imu_acc") + self._n(self._noise.imu_acc_noise_m_s2, 3)
        g = self._noise.imu_gyro_noise_rad_s
        # A tilt estimate filtered on the board drifts far less than the raw rate: its noise is a
        # tenth of the rate noise (documented in the README with the other sensor figures).
        return ImuReading(
            roll + self._n(g / 10),
            pitch + self._n(g / 10),
            float(gyro[0] + self._n(g)),
            float(gyro[1] + self._n(g)),
            (float(acc[0]), float(acc[1]), float(acc[2])),
        )

    def foot_accelerometer(self, site: str) -> tuple[float, float, float]:
        a = self._read(site) + self._n(self._noise.imu_acc_noise_m_s2, 3)
        return (float(a[0]), float(a[1]), float(a[2]))
