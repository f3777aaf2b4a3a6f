"""A vehicle file's ``[sensors]`` table as the core reads it (the data of ``sensors.py``, which
compiles the measurements from it). Loads without numba: ``quadftc report`` rebuilds a
scenario, and with it its vehicle, from a flight log alone."""
from __future__ import annotations

import math
from typing import NamedTuple


class SensorModel(NamedTuple):
    """The ``[sensors]`` table of a vehicle file (all optional; defaults: zero noise, a frame
    every plant step). ``imu_rate_hz`` 0 = every plant step (1 kHz for the scenarios here: the
    rate the laws' gains were chosen for; PX4 itself runs its IMU at 250 Hz)."""
    imu_rate_hz: float = 0.0
    gps_rate_hz: float = 10.0
    accel_noise_density: float = 0.0     # m/s²/√Hz
    accel_bias_m_s2: tuple = (0.0, 0.0, 0.0)
    gyro_noise_density: float = 0.0      # rad/s/√Hz
    gyro_bias_rad_s: tuple = (0.0, 0.0, 0.0)
    mag_noise_gauss: float = 0.0         # per sample
    mag_field_ned_gauss: tuple = (0.21, 0.0, 0.43)   # no declination (an assumption)
    baro_noise_hpa: float = 0.0          # per sample
    gps_pos_noise_m: float = 0.0         # per fix, horizontal and vertical
    gps_vel_noise_m_s: float = 0.0
    seed: int = 0

    def rate_hz(self, dt: float) -> float:
        """The frame rate for a plant step ``dt``."""
        return self.imu_rate_hz if self.imu_rate_hz > 0 else 1.0 / dt

    def accel_sigma(self, dt: float) -> float:
        return self.accel_noise_density * math.sqrt(self.rate_hz(dt))

    def gyro_sigma(self, dt: float) -> float:
        return self.gyro_noise_density * math.sqrt(self.rate_hz(dt))

    @classmethod
    def zero_noise(cls, **rates) -> "SensorModel":
        return cls(**rates)
