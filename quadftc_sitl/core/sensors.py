"""The sensors a PX4-style simulator reports (HIL_SENSOR, HIL_GPS), from the plant's truth.

Pure functions over small float tuples: the truth goes in, with the noise draws (standard
normal samples, drawn by the caller from a seeded generator) and the :class:`SensorModel`; the
measurement comes out, in PX4's units and frames (body FRD, NED; m/s², rad/s, gauss, hPa,
degE7, mm, cm/s). No I/O and no randomness here, so the same draws give the same
measurements, compiled or not.

Noise: a white-noise density ND (unit/√Hz) sampled at f Hz has per-sample standard deviation
ND·√f (the discrete-time convention of Kalibr and PX4's SIH). Biases are constant per axis.
``SensorModel.zero_noise()`` gives exact measurements (what the tests of determinism and the
truth-state comparison use).
"""
from __future__ import annotations

import math
from typing import NamedTuple

from .wire import (HOME_ALT_M, HOME_LAT_DEG, HOME_LON_DEG, _DEG_PER_M_EAST, _DEG_PER_M_NORTH,
                   euler_to_quaternion)

# HIL_SENSOR.fields_updated bits (MAVLink common.xml; PX4's SensorSource groups)
ACCEL_BITS = 0b111
GYRO_BITS = 0b111 << 3
MAG_BITS = 0b111 << 6
BARO_BITS = (1 << 9) | (1 << 11) | (1 << 12)    # abs_pressure, pressure_alt, temperature
ALL_BITS = ACCEL_BITS | GYRO_BITS | MAG_BITS | BARO_BITS

# ISA troposphere
P0_HPA, T0_K, LAPSE_K_M = 1013.25, 288.15, 0.0065
BARO_EXP = 5.25588   # g M / (R L)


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


# draws a frame needs: accel 3, gyro 3, mag 3, baro 1; a fix: position 3, velocity 3
N_IMU_DRAWS, N_GPS_DRAWS = 10, 6


class Imu(NamedTuple):
    acc: tuple        # m/s², body FRD (at rest: (0, 0, -g))
    gyro: tuple       # rad/s, body FRD
    mag: tuple        # gauss, body FRD
    abs_pressure_hpa: float
    pressure_alt_m: float
    temperature_c: float


class Gps(NamedTuple):
    lat: int          # degE7
    lon: int
    alt: int          # mm MSL
    vn: int           # cm/s
    ve: int
    vd: int
    vel: int          # ground speed cm/s
    cog: int          # cdeg, 65535 unknown


def _rot(phi: float, th: float, psi: float):
    """Body -> world rotation of the paper's ZYX angles (rows)."""
    cphi, sphi, cth, sth, cpsi, spsi = (math.cos(phi), math.sin(phi), math.cos(th),
                                        math.sin(th), math.cos(psi), math.sin(psi))
    return ((cth * cpsi, sphi * sth * cpsi - cphi * spsi, cphi * sth * cpsi + sphi * spsi),
            (cth * spsi, sphi * sth * spsi + cphi * cpsi, cphi * sth * spsi - sphi * cpsi),
            (-sth, sphi * cth, cphi * cth))


def specific_force_frd(state, thrust_n: float, mass_kg: float, drag_k123) -> tuple:
    """What an accelerometer measures (m/s², body FRD): the non-gravitational force per unit
    mass of Eq. 8, thrust along body z and the linear drag, rotated into the body."""
    _, _, _, phi, th, psi, vx, vy, vz = state[:9]
    r = _rot(phi, th, psi)
    k1, k2, k3 = drag_k123
    fw = (thrust_n * r[0][2] - k1 * vx, thrust_n * r[1][2] - k2 * vy,
          thrust_n * r[2][2] - k3 * vz)
    fb = [(r[0][i] * fw[0] + r[1][i] * fw[1] + r[2][i] * fw[2]) / mass_kg for i in range(3)]
    return (fb[0], -fb[1], -fb[2])   # FLU -> FRD


def _quat_rot_t(q, v):
    """R(q)^T v: a NED vector in body FRD, q = (w, x, y, z) body -> NED."""
    w, x, y, z = q
    r = ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
         (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
         (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))
    return tuple(r[0][i] * v[0] + r[1][i] * v[1] + r[2][i] * v[2] for i in range(3))


def baro(alt_msl_m: float) -> tuple[float, float]:
    """ISA pressure (hPa) and temperature (°C) at ``alt_msl_m``."""
    t = T0_K - LAPSE_K_M * alt_msl_m
    return P0_HPA * (t / T0_K) ** BARO_EXP, t - 273.15


def pressure_altitude(p_hpa: float) -> float:
    """The inverse of :func:`baro`'s pressure: altitude (m MSL) from pressure (hPa)."""
    return T0_K / LAPSE_K_M * (1.0 - (p_hpa / P0_HPA) ** (1.0 / BARO_EXP))


def imu_sample(state, accel_frd, model: SensorModel, n, dt: float = 0.001) -> Imu:
    """One HIL_SENSOR frame. ``n``: N_IMU_DRAWS standard normal draws; ``dt`` the plant step
    (for the frame rate when the model gives none)."""
    sa, sg = model.accel_sigma(dt), model.gyro_sigma(dt)
    ba, bg = model.accel_bias_m_s2, model.gyro_bias_rad_s
    acc = tuple(accel_frd[i] + ba[i] + sa * n[i] for i in range(3))
    rates = (state[9], -state[10], -state[11])   # Euler-angle rates as body rates (the model's)
    gyro = tuple(rates[i] + bg[i] + sg * n[3 + i] for i in range(3))
    q = euler_to_quaternion(state[3], -state[4], -state[5])
    mb = _quat_rot_t(q, model.mag_field_ned_gauss)
    mag = tuple(mb[i] + model.mag_noise_gauss * n[6 + i] for i in range(3))
    alt = HOME_ALT_M + state[2]
    p, temp = baro(alt)
    p += model.baro_noise_hpa * n[9]
    return Imu(acc, gyro, mag, p, pressure_altitude(p), temp)


def _int(v: float, lo: int, hi: int) -> int:
    """A MAVLink integer field: rounded and clamped to its range (a vehicle that fell out of the
    sky at 400 m/s still gets a frame, never an exception); NaN -> 0."""
    if v != v:
        return 0
    return lo if v <= lo else hi if v >= hi else int(round(v))


I16, I32 = (-32768, 32767), (-2**31, 2**31 - 1)


def gps_fix(state, model: SensorModel, n) -> Gps:
    """One HIL_GPS fix. ``n``: N_GPS_DRAWS standard normal draws."""
    sp, sv = model.gps_pos_noise_m, model.gps_vel_noise_m_s
    north, east, up = state[0] + sp * n[0], -state[1] + sp * n[1], state[2] + sp * n[2]
    vn, ve, vd = state[6] + sv * n[3], -state[7] + sv * n[4], -state[8] + sv * n[5]
    speed = math.hypot(vn, ve)
    cog = _int(math.degrees(math.atan2(ve, vn)) % 360 * 100, 0, 35999) \
        if speed > 0.05 else 65535
    return Gps(_int((HOME_LAT_DEG + north * _DEG_PER_M_NORTH) * 1e7, *I32),
               _int((HOME_LON_DEG + east * _DEG_PER_M_EAST) * 1e7, *I32),
               _int((HOME_ALT_M + up) * 1000, *I32), _int(vn * 100, *I16),
               _int(ve * 100, *I16), _int(vd * 100, *I16), _int(speed * 100, 0, 65534), cog)


def sensor_model(vehicle) -> SensorModel:
    """The vehicle file's ``[sensors]`` table (every key optional; none: zero noise), read from
    the file's text the Vehicle keeps; a typo or a bad value is a ConfigError."""
    import tomllib
    from ..config import ConfigError, Table
    try:
        data = tomllib.loads(vehicle.source).get("sensors") if vehicle.source else None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"vehicle {vehicle.name}: {e}") from None
    if data is None:
        return SensorModel()
    if not isinstance(data, dict):
        raise ConfigError(f"vehicle {vehicle.name}: [sensors] must be a table")
    t = Table(data, vehicle.name, "sensors")
    d = SensorModel()
    pos = dict(lo=0.0, hi=1e3)
    m = SensorModel(
        imu_rate_hz=t.number("imu_rate_hz", d.imu_rate_hz, lo=0.0, hi=10000.0),
        gps_rate_hz=t.number("gps_rate_hz", d.gps_rate_hz, lo=0.1, hi=1000.0),
        accel_noise_density=t.number("accel_noise_density", 0.0, **pos),
        accel_bias_m_s2=tuple(t.numbers("accel_bias_m_s2", 3, d.accel_bias_m_s2)),
        gyro_noise_density=t.number("gyro_noise_density", 0.0, **pos),
        gyro_bias_rad_s=tuple(t.numbers("gyro_bias_rad_s", 3, d.gyro_bias_rad_s)),
        mag_noise_gauss=t.number("mag_noise_gauss", 0.0, **pos),
        mag_field_ned_gauss=tuple(t.numbers("mag_field_ned_gauss", 3, d.mag_field_ned_gauss)),
        baro_noise_hpa=t.number("baro_noise_hpa", 0.0, **pos),
        gps_pos_noise_m=t.number("gps_pos_noise_m", 0.0, **pos),
        gps_vel_noise_m_s=t.number("gps_vel_noise_m_s", 0.0, **pos),
        seed=t.integer("seed", 0, lo=0, hi=2**32 - 1))
    t.done()
    return m
