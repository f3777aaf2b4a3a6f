"""The sensors a PX4-style simulator reports (HIL_SENSOR, HIL_GPS), from the plant's truth.

Per-step compiled code in the core's style (``core/jit.py``): the truth state (12 floats),
the noise draws (standard normal samples, drawn by the caller from a seeded numpy Generator,
so the randomness stays in Python and a seed gives one flight) and the constants of
:class:`SensorConst` go in; the measurement comes out into a small array, in PX4's units and
frames (body FRD, NED; m/s², rad/s, gauss, hPa, degE7, mm, cm/s). No I/O and no randomness in
the compiled part; ``imu_sample`` / ``gps_fix`` are the Python shells returning named tuples.

Noise: a white-noise density ND (unit/√Hz) sampled at f Hz has per-sample standard deviation
ND·√f (the discrete-time convention of Kalibr and PX4's SIH). Biases are constant per axis.
``SensorModel.zero_noise()`` gives exact measurements (what the tests of determinism and the
truth-state comparison use).
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from . import wire
from .jit import entry, njit
from .plant import encode_plant_into
from .sensor_model import SensorModel
from .wire import (HOME_ALT_M, HOME_LAT_DEG, HOME_LON_DEG, _DEG_PER_M_EAST, _DEG_PER_M_NORTH,
                   euler_to_quaternion_)

# HIL_SENSOR.fields_updated bits (MAVLink common.xml; PX4's SensorSource groups)
ACCEL_BITS = 0b111
GYRO_BITS = 0b111 << 3
MAG_BITS = 0b111 << 6
BARO_BITS = (1 << 9) | (1 << 11) | (1 << 12)    # abs_pressure, pressure_alt, temperature
ALL_BITS = ACCEL_BITS | GYRO_BITS | MAG_BITS | BARO_BITS

# ISA troposphere
P0_HPA, T0_K, LAPSE_K_M = 1013.25, 288.15, 0.0065
BARO_EXP = 5.25588   # g M / (R L)


# draws a frame needs: accel 3, gyro 3, mag 3, baro 1; a fix: position 3, velocity 3
N_IMU_DRAWS, N_GPS_DRAWS = 10, 6


class SensorConst(NamedTuple):
    """What the compiled sensor functions read of a :class:`SensorModel` at a plant step: the
    per-sample standard deviations and the constant biases and field."""
    accel_sigma: float
    gyro_sigma: float
    accel_bias: tuple
    gyro_bias: tuple
    mag_sigma: float
    mag_field_ned: tuple
    baro_sigma_hpa: float
    gps_pos_sigma_m: float
    gps_vel_sigma_m_s: float

    @classmethod
    def of(cls, model: SensorModel, dt: float) -> "SensorConst":
        f3 = lambda v: tuple(float(x) for x in v)   # noqa: E731
        return cls(float(model.accel_sigma(dt)), float(model.gyro_sigma(dt)),
                   f3(model.accel_bias_m_s2), f3(model.gyro_bias_rad_s),
                   float(model.mag_noise_gauss), f3(model.mag_field_ned_gauss),
                   float(model.baro_noise_hpa), float(model.gps_pos_noise_m),
                   float(model.gps_vel_noise_m_s))


# the HIL_SENSOR frame as imu_sample_into writes it (floats) ...
S_ACC, S_GYRO, S_MAG, S_ABS_PRESSURE, S_PRESSURE_ALT, S_TEMPERATURE = 0, 3, 6, 9, 10, 11
N_IMU_OUT = 12
# ... and the HIL_GPS fix as gps_fix_into writes it (int64)
G_LAT, G_LON, G_ALT, G_VN, G_VE, G_VD, G_VEL, G_COG = range(8)
N_GPS_OUT = 8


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


@njit
def rot_into(phi, th, psi, r):
    """Body -> world rotation of the paper's ZYX angles, into the (3, 3) ``r``."""
    cphi, sphi, cth, sth, cpsi, spsi = (math.cos(phi), math.sin(phi), math.cos(th),
                                        math.sin(th), math.cos(psi), math.sin(psi))
    r[0, 0], r[0, 1], r[0, 2] = cth * cpsi, sphi * sth * cpsi - cphi * spsi, \
        cphi * sth * cpsi + sphi * spsi
    r[1, 0], r[1, 1], r[1, 2] = cth * spsi, sphi * sth * spsi + cphi * cpsi, \
        cphi * sth * spsi - sphi * cpsi
    r[2, 0], r[2, 1], r[2, 2] = -sth, sphi * cth, cphi * cth


@njit
def specific_force_frd_into(x, thrust_n, mass_kg, k1, k2, k3, out):
    """What an accelerometer measures (m/s², body FRD): the non-gravitational force per unit
    mass of Eq. 8, thrust along body z and the linear drag K1..K3, rotated into the body."""
    r = np.empty((3, 3))
    rot_into(x[3], x[4], x[5], r)
    fw0 = thrust_n * r[0, 2] - k1 * x[6]
    fw1 = thrust_n * r[1, 2] - k2 * x[7]
    fw2 = thrust_n * r[2, 2] - k3 * x[8]
    for i in range(3):
        fb = (r[0, i] * fw0 + r[1, i] * fw1 + r[2, i] * fw2) / mass_kg
        out[i] = fb if i == 0 else -fb     # FLU -> FRD


@njit
def baro_(alt_msl_m):
    """ISA pressure (hPa) and temperature (°C) at ``alt_msl_m``."""
    t = T0_K - LAPSE_K_M * alt_msl_m
    return P0_HPA * (t / T0_K) ** BARO_EXP, t - 273.15


@njit
def pressure_altitude_(p_hpa):
    """The inverse of :func:`baro_`'s pressure: altitude (m MSL) from pressure (hPa)."""
    return T0_K / LAPSE_K_M * (1.0 - (p_hpa / P0_HPA) ** (1.0 / BARO_EXP))


@njit
def imu_sample_into(x, accel_frd, c, n, out):
    """One HIL_SENSOR frame into ``out`` (S_* indices) from the state ``x``, the specific force
    ``accel_frd``, :class:`SensorConst` ``c`` and N_IMU_DRAWS standard normal draws ``n``."""
    for i in range(3):
        out[S_ACC + i] = accel_frd[i] + c.accel_bias[i] + c.accel_sigma * n[i]
    # Euler-angle rates as body rates (the plant's model), FLU -> FRD
    out[S_GYRO] = x[9] + c.gyro_bias[0] + c.gyro_sigma * n[3]
    out[S_GYRO + 1] = -x[10] + c.gyro_bias[1] + c.gyro_sigma * n[4]
    out[S_GYRO + 2] = -x[11] + c.gyro_bias[2] + c.gyro_sigma * n[5]
    # the NED field in body FRD: R(q)ᵀ m, q body -> NED
    w, qx, qy, qz = euler_to_quaternion_(x[3], -x[4], -x[5])
    m = c.mag_field_ned
    r00, r01, r02 = 1 - 2 * (qy * qy + qz * qz), 2 * (qx * qy - w * qz), 2 * (qx * qz + w * qy)
    r10, r11, r12 = 2 * (qx * qy + w * qz), 1 - 2 * (qx * qx + qz * qz), 2 * (qy * qz - w * qx)
    r20, r21, r22 = 2 * (qx * qz - w * qy), 2 * (qy * qz + w * qx), 1 - 2 * (qx * qx + qy * qy)
    out[S_MAG] = r00 * m[0] + r10 * m[1] + r20 * m[2] + c.mag_sigma * n[6]
    out[S_MAG + 1] = r01 * m[0] + r11 * m[1] + r21 * m[2] + c.mag_sigma * n[7]
    out[S_MAG + 2] = r02 * m[0] + r12 * m[1] + r22 * m[2] + c.mag_sigma * n[8]
    p, temp = baro_(HOME_ALT_M + x[2])
    p += c.baro_sigma_hpa * n[9]
    out[S_ABS_PRESSURE] = p
    out[S_PRESSURE_ALT] = pressure_altitude_(p)
    out[S_TEMPERATURE] = temp


@njit
def mavlink_int(v, lo, hi):
    """A MAVLink integer field: rounded (half to even, as Python) and clamped to its range (a
    vehicle that fell out of the sky at 400 m/s still gets a frame, never an exception);
    NaN -> 0."""
    if v != v:
        return 0
    if v <= lo:
        return lo
    if v >= hi:
        return hi
    return int(round(v))


I16, I32 = (-32768, 32767), (-2**31, 2**31 - 1)


@njit
def gps_fix_into(x, c, n, out):
    """One HIL_GPS fix into the int64 ``out`` (G_* indices). ``n``: N_GPS_DRAWS standard normal
    draws."""
    sp, sv = c.gps_pos_sigma_m, c.gps_vel_sigma_m_s
    north, east, up = x[0] + sp * n[0], -x[1] + sp * n[1], x[2] + sp * n[2]
    vn, ve, vd = x[6] + sv * n[3], -x[7] + sv * n[4], -x[8] + sv * n[5]
    speed = math.hypot(vn, ve)
    out[G_LAT] = mavlink_int((HOME_LAT_DEG + north * _DEG_PER_M_NORTH) * 1e7, -2**31, 2**31 - 1)
    out[G_LON] = mavlink_int((HOME_LON_DEG + east * _DEG_PER_M_EAST) * 1e7, -2**31, 2**31 - 1)
    out[G_ALT] = mavlink_int((HOME_ALT_M + up) * 1000, -2**31, 2**31 - 1)
    out[G_VN] = mavlink_int(vn * 100, -32768, 32767)
    out[G_VE] = mavlink_int(ve * 100, -32768, 32767)
    out[G_VD] = mavlink_int(vd * 100, -32768, 32767)
    out[G_VEL] = mavlink_int(speed * 100, 0, 65534)
    out[G_COG] = mavlink_int(math.degrees(math.atan2(ve, vn)) % 360 * 100, 0, 35999) \
        if speed > 0.05 else 65535


# -- PX4's sensor frame on the wire (link/px4link.py) -------------------------------------------
# what HIL_GPS carries besides the fix (px4link's docstring): 3D fix, eph/epv 0.3 m/0.4 m, 10
# satellites
GPS_FIX_TYPE, GPS_EPH_CM, GPS_EPV_CM, GPS_SATELLITES = 3, 30, 40, 10


@njit
def sensor_values_into(imu, v):
    """A HIL_SENSOR frame's values (``imu``, S_*) as the message's N_SENSOR_FLOATS floats in
    wire order (``diff_pressure`` 0: no airspeed sensor)."""
    for k in range(9):
        v[k] = imu[k]
    v[9] = imu[S_ABS_PRESSURE]
    v[10] = 0.0
    v[11] = imu[S_PRESSURE_ALT]
    v[12] = imu[S_TEMPERATURE]


@njit
def gps_fields_into(fix, g):
    """A HIL_GPS fix (``fix``, G_*) as the message's integer fields (``core.wire`` GP_*)."""
    g[wire.GP_FIX] = GPS_FIX_TYPE
    g[wire.GP_LAT], g[wire.GP_LON], g[wire.GP_ALT] = fix[G_LAT], fix[G_LON], fix[G_ALT]
    g[wire.GP_EPH], g[wire.GP_EPV] = GPS_EPH_CM, GPS_EPV_CM
    g[wire.GP_VEL], g[wire.GP_COG] = fix[G_VEL], fix[G_COG]
    g[wire.GP_VN], g[wire.GP_VE], g[wire.GP_VD] = fix[G_VN], fix[G_VE], fix[G_VD]
    g[wire.GP_SATS] = GPS_SATELLITES
    g[wire.GP_ID] = 0
    g[wire.GP_YAW] = 0


@njit
def _frame_out(one, n, tx, pos, block, tap, keep, link, sim_ns, wall_ns):
    """A frame built in ``one`` appended to ``tx`` at ``pos``, counted and recorded (tx)."""
    for k in range(n):
        tx[pos + k] = one[k]
    wire.frame_into(block, tap, keep, link, 0, sim_ns, wall_ns, one, n)
    return pos + n


@njit
def sensor_frame_into(c, a, sc, n_imu, n_gps, gps_due, truth_due, time_usec, seq, sysid, compid,
                      accel, imu, fix, v, g, f, i, one, pay, tx, block, tap, keep, link, sim_ns,
                      wall_ns):
    """The simulator's sensor frame (``link/px4link.py``) in one call, from the plant
    (``core.plant`` const ``c``, arrays ``a``): HIL_GPS (``gps_due``, draws ``n_gps``), the
    ground truth HIL_STATE_QUATERNION (``truth_due``) and HIL_SENSOR (draws ``n_imu``), in that
    order, framed one after another into ``tx`` with sequence numbers from ``seq``, each
    counted and (``keep``) recorded on ``link`` tx. The thrust is Eq. 7's first row of what
    the rotors make (``a.applied``, the plant's mixer). Returns the bytes written and the
    frames; (0, 0), nothing written, if the truth is due and the state is not finite (the
    shell's path says so)."""
    if truth_due and not encode_plant_into(c, a, f, i):
        return 0, 0
    thrust = c.A[0, 0] * a.applied[0]
    for j in range(1, 4):
        thrust += c.A[0, j] * a.applied[j]
    p = c.params
    specific_force_frd_into(a.x, thrust, p.mass_kg, p.drag[0], p.drag[1], p.drag[2], accel)
    imu_sample_into(a.x, accel, sc, n_imu, imu)
    pos = 0
    nf = 0
    if gps_due:
        gps_fix_into(a.x, sc, n_gps, fix)
        gps_fields_into(fix, g)
        n = wire.pack_gps_frame(one, pay, (seq + nf) & 0xFF, sysid, compid, time_usec, g)
        pos = _frame_out(one, n, tx, pos, block, tap, keep, link, sim_ns, wall_ns)
        nf += 1
    if truth_due:
        n = wire.pack_state_frame(one, pay, (seq + nf) & 0xFF, sysid, compid, time_usec, f, i)
        pos = _frame_out(one, n, tx, pos, block, tap, keep, link, sim_ns, wall_ns)
        nf += 1
    sensor_values_into(imu, v)
    n = wire.pack_sensor_frame(one, pay, (seq + nf) & 0xFF, sysid, compid, time_usec, v,
                               ALL_BITS, 0)
    pos = _frame_out(one, n, tx, pos, block, tap, keep, link, sim_ns, wall_ns)
    return pos, nf + 1


# -- the Python shells (named tuples in, named tuples out) -------------------------------------

def _f64(v, n: int) -> np.ndarray:
    a = np.ascontiguousarray(v, dtype=np.float64)
    if a.shape != (n,):
        raise ValueError(f"need {n} numbers, got shape {a.shape}")
    return a


def _example_const() -> SensorConst:
    return SensorConst.of(SensorModel(), 0.001)


def specific_force_frd(state, thrust_n: float, mass_kg: float, drag_k123) -> tuple:
    """What an accelerometer measures (m/s², body FRD); see :func:`specific_force_frd_into`."""
    out = np.empty(3)
    k1, k2, k3 = (float(k) for k in drag_k123)
    specific_force_frd_into(_f64(state, 12), float(thrust_n), float(mass_kg), k1, k2, k3, out)
    return tuple(out.tolist())


def baro(alt_msl_m: float) -> tuple[float, float]:
    """ISA pressure (hPa) and temperature (°C) at ``alt_msl_m``."""
    return baro_(float(alt_msl_m))


def pressure_altitude(p_hpa: float) -> float:
    """The inverse of :func:`baro`'s pressure: altitude (m MSL) from pressure (hPa)."""
    return pressure_altitude_(float(p_hpa))


def imu_of(out) -> Imu:
    v = out.tolist()
    return Imu(tuple(v[S_ACC:S_ACC + 3]), tuple(v[S_GYRO:S_GYRO + 3]),
               tuple(v[S_MAG:S_MAG + 3]), v[S_ABS_PRESSURE], v[S_PRESSURE_ALT],
               v[S_TEMPERATURE])


def gps_of(out) -> Gps:
    return Gps(*(int(v) for v in out.tolist()))


def imu_sample(state, accel_frd, model: SensorModel, n, dt: float = 0.001) -> Imu:
    """One HIL_SENSOR frame. ``n``: N_IMU_DRAWS standard normal draws; ``dt`` the plant step
    (for the frame rate when the model gives none)."""
    out = np.empty(N_IMU_OUT)
    imu_sample_into(_f64(state, 12), _f64(accel_frd, 3), SensorConst.of(model, dt),
                    _f64(n, N_IMU_DRAWS), out)
    return imu_of(out)


def gps_fix(state, model: SensorModel, n) -> Gps:
    """One HIL_GPS fix. ``n``: N_GPS_DRAWS standard normal draws."""
    out = np.empty(N_GPS_OUT, dtype=np.int64)
    gps_fix_into(_f64(state, 12), SensorConst.of(model, 0.001), _f64(n, N_GPS_DRAWS), out)
    return gps_of(out)


class SensorFrames:
    """The simulator's per-frame sensor path for one flight: :class:`SensorConst` fixed, the
    arrays preallocated, the compiled entry points found once (no per-call type dispatch)."""

    def __init__(self, model: SensorModel, dt: float):
        self.const = SensorConst.of(model, dt)
        self.accel = np.zeros(3)
        self.imu = np.zeros(N_IMU_OUT)
        self.gps = np.zeros(N_GPS_OUT, dtype=np.int64)
        x, n_imu, n_gps = np.zeros(12), np.zeros(N_IMU_DRAWS), np.zeros(N_GPS_DRAWS)
        self._sf = entry(specific_force_frd_into, x, 0.0, 1.0, 0.0, 0.0, 0.0, self.accel,
                         key=SensorFrames)
        self._imu = entry(imu_sample_into, x, self.accel, self.const, n_imu, self.imu,
                          key=SensorFrames)
        self._gps = entry(gps_fix_into, x, self.const, n_gps, self.gps, key=SensorFrames)

    def imu_frame(self, x, thrust_n: float, mass_kg: float, drag_k123, n) -> Imu:
        """Specific force and HIL_SENSOR values for the state ``x`` (float64 (12,)) and the
        draws ``n`` (float64 (N_IMU_DRAWS,))."""
        self._sf(x, float(thrust_n), float(mass_kg), float(drag_k123[0]),
                 float(drag_k123[1]), float(drag_k123[2]), self.accel)
        self._imu(x, self.accel, self.const, n, self.imu)
        return imu_of(self.imu)

    def gps_frame(self, x, n) -> Gps:
        self._gps(x, self.const, n, self.gps)
        return gps_of(self.gps)

