"""What crosses the vehicle <-> controller link, as pure functions (no sockets here).

The vehicle sends ``HIL_STATE_QUATERNION`` and the controller answers ``HIL_ACTUATOR_CONTROLS``,
PX4's simulator convention. MAVLink carries floats as float32 and position/velocity as scaled
integers, so the controller never sees the plant's float64 state. The in-process simulation
passes the state through exactly these functions too, which is why a run over UDP and a run in
process give the same trajectory to the bit.

Frames: the plant uses the paper's frame (world x, y, z up; body x forward, y left, z up). MAVLink
uses NED / FRD. The two differ by a half turn about x:
    north = x, east = -y, down = -z;  roll = φ, pitch = -θ, yaw = -ψ;
    rollspeed = φ', pitchspeed = -θ', yawspeed = -ψ'
(Eq. 8 takes its Euler-angle rates for the body rates, and its vehicle sends them as such; the
rigid-body plant sends its true quaternion and body rates, which the controller turns into
Euler-angle rates with :func:`euler_rates_into`; docs/derivations.md, "Plant and frames" and
"The rigid-body plant").

The arithmetic is compiled (``*_into`` functions over small arrays, named indices below), and is
exactly what pymavlink puts on the wire: float32 rounding of the float fields (``np.float32``,
round to nearest even, as ``struct.pack('<f')``), integers rounded half to even like Python's
``round()`` and clamped to the field's range. The Python functions (``encode_state`` ...) are the
shell the link processes call; the in-process flight loop calls the compiled ones.
"""
from __future__ import annotations

import math
import struct
from typing import NamedTuple

import numpy as np

from .frames import (HOME_ALT_M, HOME_LAT_DEG, HOME_LON_DEG, _DEG_PER_M_EAST,  # noqa: F401
                     _DEG_PER_M_NORTH, _EARTH_R_M)
from .frames import quaternion_to_euler_ as _quaternion_to_euler_python
from .jit import Fast, njit
from .tap_layout import T_COUNTS, T_OVERFLOW, T_POS, T_SIM  # noqa: F401


class HilState(NamedTuple):
    """The fields of HIL_STATE_QUATERNION, already at the precision MAVLink carries.

    (A NamedTuple, not a dataclass: it is built every step and a frozen dataclass costs 5x.)"""
    time_usec: int
    attitude_quaternion: tuple[float, float, float, float]   # w, x, y, z (NED/FRD)
    rollspeed: float
    pitchspeed: float
    yawspeed: float
    lat: int            # degE7
    lon: int            # degE7
    alt: int            # mm above MSL
    vx: int             # cm/s north
    vy: int             # cm/s east
    vz: int             # cm/s down
    ind_airspeed: int = 0
    true_airspeed: int = 0
    xacc: int = 0       # mG
    yacc: int = 0
    zacc: int = 0

    def fields(self) -> tuple:
        """Positional arguments for pymavlink's ``hil_state_quaternion_send``."""
        return (self.time_usec, list(self.attitude_quaternion), self.rollspeed, self.pitchspeed,
                self.yawspeed, self.lat, self.lon, self.alt, self.vx, self.vy, self.vz,
                self.ind_airspeed, self.true_airspeed, self.xacc, self.yacc, self.zacc)

    @classmethod
    def from_message(cls, m) -> "HilState":
        return cls(m.time_usec, tuple(m.attitude_quaternion), m.rollspeed, m.pitchspeed,
                   m.yawspeed, m.lat, m.lon, m.alt, m.vx, m.vy, m.vz, m.ind_airspeed,
                   m.true_airspeed, m.xacc, m.yacc, m.zacc)


class Observation(NamedTuple):
    """What a controller knows of the vehicle (paper frame): attitude, rates, altitude."""
    t_s: float
    attitude: tuple[float, float, float]    # φ, θ, ψ
    rates: tuple[float, float, float]       # φ', θ', ψ'
    altitude_m: float                       # z, up
    climb_m_s: float                        # z'


# indices of the encoded state: floats (already float32) and integers of HIL_STATE_QUATERNION
F_QW, F_QX, F_QY, F_QZ, F_ROLLSPEED, F_PITCHSPEED, F_YAWSPEED = range(7)
I_LAT, I_LON, I_ALT, I_VX, I_VY, I_VZ, I_ZACC = range(7)
# ... and the integer fields the plant leaves at 0 (a frame carries them: N_INTS in all)
I_XACC, I_YACC, I_IND_AIRSPEED, I_TRUE_AIRSPEED = range(7, 11)
N_INTS = 11
# the observation a controller gets (paper frame)
O_T, O_PHI, O_THETA, O_PSI, O_DPHI, O_DTHETA, O_DPSI, O_Z, O_VZ = range(9)
N_OBS = 9
N_CONTROLS = 16


@njit
def euler_to_quaternion_(roll, pitch, yaw):
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


# (ok, roll, pitch, yaw); ok is False for a quaternion with no usable norm (core/frames.py)
quaternion_to_euler_ = njit(_quaternion_to_euler_python)


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """ZYX Euler angles -> unit quaternion (w, x, y, z)."""
    return euler_to_quaternion_(float(roll), float(pitch), float(yaw))


def quaternion_to_euler(q) -> tuple[float, float, float]:
    """Unit quaternion (w, x, y, z) -> ZYX Euler angles (roll, pitch, yaw)."""
    w, x, y, z = (float(v) for v in q)
    ok, roll, pitch, yaw = quaternion_to_euler_(w, x, y, z)
    if not ok:
        raise ValueError(f"not a usable quaternion: {tuple(q)}")
    return roll, pitch, yaw


# the largest finite float32: a float field's bound (struct.pack('<f') refuses a double past it)
FLT_MAX = 3.4028234663852886e38
# MAVLink's degE7 ranges of latitude and longitude
LAT_E7_MAX, LON_E7_MAX = 900000000.0, 1800000000.0


@njit
def f32(v):
    """The float32 nearest ``v`` (round to nearest even), as a float: what a MAVLink float
    field carries. Saturated at ±FLT_MAX (a vehicle spinning up without bound still gets a
    finite number, never inf); NaN stays NaN (callers refuse it first)."""
    if v > FLT_MAX:
        return FLT_MAX
    if v < -FLT_MAX:
        return -FLT_MAX
    return float(np.float32(v))


def finite_f32(v: float) -> float:
    """A telemetry float for pymavlink (which packs float32): clamped to ±FLT_MAX."""
    return FLT_MAX if v > FLT_MAX else -FLT_MAX if v < -FLT_MAX else float(v)


@njit
def wrap_pi(a):
    """An angle into [-π, π]: ``a`` itself if it is there already (bit for bit), else the
    angle 2πk away."""
    if -math.pi <= a <= math.pi:
        return a
    return (a + math.pi) % (2 * math.pi) - math.pi


@njit
def attitude_ned_(phi, theta, psi):
    """The plant's Euler state (paper frame, never wrapped: Eq. 8 integrates the angles as
    they come) -> MAVLink ATTITUDE's angles (NED/FRD): roll and yaw in [-π, π], pitch in
    [-π/2, π/2], the same rotation (ZYX) as the state and HIL_STATE_QUATERNION's quaternion.
    An attitude already there is returned as it is. Past ±π/2 of pitch the triple
    (roll + π, ±π - pitch, yaw + π) is the same rotation."""
    r, p, y = phi, -theta, -psi
    p = wrap_pi(p)
    if p > 0.5 * math.pi:
        p, r, y = math.pi - p, r + math.pi, y + math.pi
    elif p < -0.5 * math.pi:
        p, r, y = -math.pi - p, r + math.pi, y + math.pi
    return wrap_pi(r), p, wrap_pi(y)


def attitude_ned(state) -> tuple[float, float, float]:
    """(roll, pitch, yaw) NED/FRD in MAVLink's ranges from a plant state (paper frame)."""
    return attitude_ned_(float(state[3]), float(state[4]), float(state[5]))


@njit
def i16(v):
    return int(max(-32768.0, min(32767.0, np.rint(v))))


@njit
def i32(v):
    return int(max(-2147483648.0, min(2147483647.0, np.rint(v))))


@njit
def encode_state_into(s, specific_force_z_m_s2, f, i):
    """Plant state (paper frame, 12 floats) -> HIL_STATE_QUATERNION's float fields ``f``
    (float32 values) and integer fields ``i`` (named indices F_*, I_*). False (nothing written)
    if a state value is not finite: there is no integer for it. The attitude is made from the
    Euler angles s[3..5] (Eq. 8's state); see :func:`encode_state_q_into` for a quaternion."""
    if not math.isfinite(specific_force_z_m_s2):
        return False
    for k in range(12):
        if not math.isfinite(s[k]):
            return False
    q = euler_to_quaternion_(s[3], -s[4], -s[5])
    for k in range(4):
        f[F_QW + k] = f32(q[k])
    _encode_rest_into(s, specific_force_z_m_s2, f, i)
    return True


@njit
def encode_state_q_into(s, qw, qx, qy, qz, specific_force_z_m_s2, f, i):
    """As :func:`encode_state_into`, the attitude from the body -> world quaternion of the
    paper's frames (the rigid-body plant's own, core/rigid_body.py) instead of the angles:
    FLU/z-up -> FRD/NED is a half turn about x on both sides, so q_NED = (w, x, -y, -z)."""
    if not (math.isfinite(specific_force_z_m_s2) and math.isfinite(qw) and math.isfinite(qx)
            and math.isfinite(qy) and math.isfinite(qz)):
        return False
    for k in range(12):
        if not math.isfinite(s[k]):
            return False
    f[F_QW] = f32(qw)
    f[F_QX] = f32(qx)
    f[F_QY] = f32(-qy)
    f[F_QZ] = f32(-qz)
    _encode_rest_into(s, specific_force_z_m_s2, f, i)
    return True


@njit
def _encode_rest_into(s, specific_force_z_m_s2, f, i):
    """The rates (s[9..11], FLU -> FRD), position, velocity and z acceleration fields."""
    f[F_ROLLSPEED] = f32(s[9])
    f[F_PITCHSPEED] = f32(-s[10])
    f[F_YAWSPEED] = f32(-s[11])
    lat = HOME_LAT_DEG + s[0] * _DEG_PER_M_NORTH
    lon = HOME_LON_DEG - s[1] * _DEG_PER_M_EAST
    i[I_LAT] = i32(max(-LAT_E7_MAX, min(LAT_E7_MAX, lat * 1e7)))
    i[I_LON] = i32(max(-LON_E7_MAX, min(LON_E7_MAX, lon * 1e7)))
    i[I_ALT] = i32((HOME_ALT_M + s[2]) * 1000.0)
    i[I_VX] = i16(s[6] * 100)
    i[I_VY] = i16(-s[7] * 100)
    i[I_VZ] = i16(-s[8] * 100)
    i[I_ZACC] = i16(-specific_force_z_m_s2 / 9.80665 * 1000)


# |cos θ| below this is taken as this in the Euler-rate map (θ = ±90° has no Euler rates; the
# map stays finite there, and the angles themselves stay exact)
MIN_COS_PITCH = 1e-6


@njit
def euler_rates_(phi, theta, p, q, r):
    """Body rates (p, q, r) -> the ZYX Euler-angle rates (φ', θ', ψ') at attitude (φ, θ):
        φ' = p + tan θ (q sin φ + r cos φ),  θ' = q cos φ - r sin φ,
        ψ' = (q sin φ + r cos φ) / cos θ
    (docs/derivations.md, "The rigid-body plant"). The same form holds in the paper's frames
    and in NED/FRD."""
    sphi, cphi = math.sin(phi), math.cos(phi)
    cth = math.cos(theta)
    if abs(cth) < MIN_COS_PITCH:
        cth = MIN_COS_PITCH if cth >= 0 else -MIN_COS_PITCH
    a = q * sphi + r * cphi
    return p + math.sin(theta) / cth * a, q * cphi - r * sphi, a / cth


@njit
def euler_rates_into(obs):
    """An observation whose rates are body rates (the rigid-body plant's HIL_STATE_QUATERNION
    carries them, as MAVLink defines the fields) -> the paper's Euler-angle rates, in place.
    The one conversion every controller path applies (closedloop, sim.controller_step, the PX4
    autopilot); Eq. 8's vehicle needs none (its model takes the Euler-angle rates for body
    rates)."""
    a, b, c = euler_rates_(obs[O_PHI], obs[O_THETA], obs[O_DPHI], obs[O_DTHETA], obs[O_DPSI])
    obs[O_DPHI], obs[O_DTHETA], obs[O_DPSI] = a, b, c


@njit
def decode_state_into(time_usec, qw, qx, qy, qz, rollspeed, pitchspeed, yawspeed, alt, vz, obs):
    """HIL_STATE_QUATERNION fields -> the controller's observation ``obs`` (paper frame, O_*).
    False (``obs`` untouched) if the quaternion is unusable or a rate is not finite."""
    if not (math.isfinite(rollspeed) and math.isfinite(pitchspeed) and math.isfinite(yawspeed)):
        return False
    ok, roll, pitch, yaw = quaternion_to_euler_(qw, qx, qy, qz)
    if not ok:
        return False
    obs[O_T] = time_usec * 1e-6
    obs[O_PHI], obs[O_THETA], obs[O_PSI] = roll, -pitch, -yaw
    obs[O_DPHI], obs[O_DTHETA], obs[O_DPSI] = rollspeed, -pitchspeed, -yawspeed
    obs[O_Z] = alt / 1000.0 - HOME_ALT_M
    obs[O_VZ] = -vz / 100.0
    return True


@njit
def encode_motors_into(u, u_min, u_max, c):
    """Motor commands -> HIL_ACTUATOR_CONTROLS.controls ``c`` (16 float32, motors first):
    c_i = (u_i - u_min) / (u_max - u_min) clipped to [0, 1] (PX4 simulators read motor channels
    as normalised thrust in [0, 1]); a NaN command becomes 0 (never sent as NaN)."""
    span = u_max - u_min
    for k in range(c.shape[0]):
        c[k] = 0.0
    for k in range(u.shape[0]):
        v = (u[k] - u_min) / span
        c[k] = f32(1.0 if v > 1 else v if v >= 0 else 0.0)


@njit
def decode_motors_into(c, n, u_min, u_max, u):
    """HIL_ACTUATOR_CONTROLS.controls -> ``n`` motor commands ``u``; False (``u`` untouched) if
    any motor value is NaN, infinite or outside [0, 1]."""
    for k in range(n):
        if not (0.0 <= c[k] <= 1.0):   # also False for NaN
            return False
    span = u_max - u_min
    for k in range(n):
        u[k] = u_min + c[k] * span
    return True


@njit
def encode_controls_into(u, u_min, u_max, speed, scratch, c):
    """:func:`encode_motors_into` of the motor commands ``u``; with ``speed`` (the vehicle's
    ``command = "speed"``, Gazebo's motor model) of their rotor speeds √u against √u_min, √u_max
    instead (``scratch``: ``u``'s size). What :func:`encode_motors` and the in-process flight
    loop both send."""
    if not speed:
        encode_motors_into(u, u_min, u_max, c)
        return
    for k in range(u.shape[0]):
        v = u[k]
        scratch[k] = math.sqrt(v) if v > 0.0 else 0.0   # (a NaN command encodes as 0 either way)
    encode_motors_into(scratch, math.sqrt(u_min), math.sqrt(u_max), c)


@njit
def decode_controls_into(c, n, u_min, u_max, speed, u):
    """:func:`decode_motors_into`; with ``speed`` the inverse of :func:`encode_controls_into`'s
    speed map (u = ω², ω linear in the control between √u_min and √u_max)."""
    if not speed:
        return decode_motors_into(c, n, u_min, u_max, u)
    if not decode_motors_into(c, n, math.sqrt(u_min), math.sqrt(u_max), u):
        return False
    for k in range(n):
        u[k] = u[k] * u[k]
    return True


# the shells below call the compiled functions through their entry points (core/jit.py: Fast)
_encode_state = Fast(encode_state_into, lambda: (np.zeros(12), 0.0, np.zeros(7),
                                                 np.zeros(7, dtype=np.int64)))
_decode_state = Fast(decode_state_into, lambda: (0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, 0,
                                                 np.zeros(N_OBS)))
_euler_rates = Fast(euler_rates_into, lambda: (np.zeros(N_OBS),))
_encode_controls = Fast(encode_controls_into, lambda: (np.zeros(4), 0.0, 1.0, False,
                                                       np.zeros(4), np.zeros(N_CONTROLS)))
_decode_controls = Fast(decode_controls_into, lambda: (np.zeros(N_CONTROLS), 4, 0.0, 1.0, False,
                                                       np.zeros(4)))


def encode_state(time_usec: int, s, specific_force_z_m_s2: float = 0.0) -> HilState:
    """Plant state (paper frame, 12 floats) -> HIL_STATE_QUATERNION fields at wire precision."""
    x = np.ascontiguousarray(s, dtype=np.float64)
    f, i = np.empty(7), np.empty(7, dtype=np.int64)
    if x.shape != (12,) or not _encode_state(x, float(specific_force_z_m_s2), f, i):
        raise ValueError("plant state must be 12 finite numbers")
    return hil_state_of(time_usec, f, i)


def hil_state_of(time_usec: int, f: np.ndarray, i: np.ndarray) -> HilState:
    """The encoded fields ``f``, ``i`` (F_*, I_*) as a :class:`HilState`."""
    fl, il = f.tolist(), i.tolist()
    return HilState(int(time_usec), tuple(fl[:4]), fl[4], fl[5], fl[6], il[0], il[1], il[2],
                    il[3], il[4], il[5], zacc=il[6])


def decode_state_into_obs(h: HilState, obs: np.ndarray) -> None:
    """HIL_STATE fields into an observation array; ValueError if they are unusable."""
    q = h.attitude_quaternion
    if not _decode_state(int(h.time_usec), float(q[0]), float(q[1]), float(q[2]),
                         float(q[3]), float(h.rollspeed), float(h.pitchspeed),
                         float(h.yawspeed), int(h.alt), int(h.vz), obs):
        raise ValueError(f"not a usable state: quaternion {tuple(q)}, rates "
                         f"{(h.rollspeed, h.pitchspeed, h.yawspeed)}")


def euler_rates(phi: float, theta: float, p: float, q: float,
                r: float) -> tuple[float, float, float]:
    """Body rates -> ZYX Euler-angle rates at (φ, θ) (:func:`euler_rates_`)."""
    return euler_rates_(float(phi), float(theta), float(p), float(q), float(r))


def body_rates_to_euler(obs: np.ndarray) -> None:
    """:func:`euler_rates_into` on an observation array (the Python shells' entry)."""
    _euler_rates(obs)


def observation_of(obs: np.ndarray) -> Observation:
    o = obs.tolist()
    return Observation(o[O_T], (o[O_PHI], o[O_THETA], o[O_PSI]),
                       (o[O_DPHI], o[O_DTHETA], o[O_DPSI]), o[O_Z], o[O_VZ])


def decode_state(h: HilState) -> Observation:
    """HIL_STATE_QUATERNION fields -> the controller's observation (paper frame)."""
    obs = np.empty(N_OBS)
    decode_state_into_obs(h, obs)
    return observation_of(obs)


def state_is_finite(h: HilState) -> bool:
    vals = (*h.attitude_quaternion, h.rollspeed, h.pitchspeed, h.yawspeed)
    return all(math.isfinite(v) for v in vals)


def encode_motors(u, u_min: float, u_max: float, speed: bool = False) -> tuple[float, ...]:
    """Motor commands -> HIL_ACTUATOR_CONTROLS.controls (16 float32, motors in [0, 1] first).

    controls[i] = (u_i - u_min) / (u_max - u_min), clipped to [0, 1]: PX4 simulators read motor
    channels as normalised thrust commands in [0, 1] (PX4's SIH, the paper's vehicle).
    ``speed``: the rotor speed √u is linear in the command instead (Gazebo's motor model,
    ω = ω_min + c (ω_max - ω_min), thrust = K ω²): the same map on √u, √u_min, √u_max.
    """
    c = np.empty(N_CONTROLS)
    u = np.ascontiguousarray(u, dtype=np.float64)
    _encode_controls(u, float(u_min), float(u_max), bool(speed), np.empty(u.shape[0]), c)
    return tuple(c.tolist())


def decode_motors(controls, u_min: float, u_max: float, n: int = 4,
                  speed: bool = False) -> tuple[float, ...] | None:
    """HIL_ACTUATOR_CONTROLS.controls -> motor commands, or None if any motor value is unusable.

    A NaN, an infinity or a value outside [0, 1] is refused here, before it can reach the plant.
    ``speed``: the inverse of :func:`encode_motors`'s speed map (u = ω²).
    """
    try:
        c = np.ascontiguousarray(controls, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    if c.ndim != 1 or c.shape[0] < n:
        return None
    u = np.empty(n)
    if not _decode_controls(c, int(n), float(u_min), float(u_max), bool(speed), u):
        return None
    return tuple(u.tolist())


# -- MAVLink 2 frames of the two per-step messages ----------------------------------------------
# A frame is built in and read from a preallocated uint8 buffer: header (10 bytes: magic 0xFD,
# payload length, incompat flags, compat flags, seq, sysid, compid, msgid 24 bit), the payload
# with its trailing zero bytes cut (at least one kept), CRC-16/MCRF4XX over header (without the
# magic) and payload, then the message's crc_extra. Exactly pymavlink's ``msg.pack(mav)``
# (unsigned) and what its parser accepts; tests/test_link_fastmav.py checks both directions.
# Signed frames are not built or read here (the shells keep pymavlink for a signed link).
MAV_STX2 = 0xFD
MAV_HEADER_LEN = 10
MAV_MAX_FRAME = MAV_HEADER_LEN + 255 + 2
HIL_STATE_QUATERNION_ID, HIL_STATE_QUATERNION_CRC, HIL_STATE_QUATERNION_LEN = 115, 4, 64
HIL_ACTUATOR_CONTROLS_ID, HIL_ACTUATOR_CONTROLS_CRC, HIL_ACTUATOR_CONTROLS_LEN = 93, 47, 81
# what :func:`parse_state_frame` / :func:`parse_controls_frame` read of a frame besides the
# fields (a uint64 as two 32-bit halves: int64 cannot hold every uint64)
H_TIME_LO, H_TIME_HI, H_SEQ, H_SYS, H_COMP, H_LEN, H_CRC, H_COMPAT, H_FLAGS_LO, H_FLAGS_HI, \
    H_MODE = range(11)
N_HDR = 11


@njit
def crc_x25(buf, start, end, crc):
    """MAVLink's CRC-16/MCRF4XX of ``buf[start:end]``, continuing from ``crc`` (0xFFFF to
    start): MAVLink's ``crc_accumulate`` byte by byte."""
    for k in range(start, end):
        tmp = (np.int64(buf[k]) ^ (crc & 0xFF)) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


@njit(inline="always")   # a few lines: typed in its callers, not compiled on its own
def _crc_byte(crc, b):
    tmp = (b ^ (crc & 0xFF)) & 0xFF
    tmp = (tmp ^ (tmp << 4)) & 0xFF
    return ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF


@njit(inline="always")   # a few lines: typed in its callers, not compiled on its own
def put_int(buf, off, v, nbytes):
    """``v`` (an integer, two's complement if negative) little-endian into ``nbytes`` bytes."""
    for k in range(nbytes):
        buf[off + k] = (v >> (8 * k)) & 0xFF


@njit(inline="always")   # a few lines: typed in its callers, not compiled on its own
def get_uint(buf, off, nbytes):
    v = np.int64(0)
    for k in range(nbytes):
        v |= np.int64(buf[off + k]) << (8 * k)
    return v


@njit
def finish_frame(buf, msgid, full_len, crc_extra, seq, sysid, compid):
    """The payload is at ``buf[10:10 + full_len]``: cut its trailing zeros (one kept), write
    the header and the CRC. Returns the frame's length."""
    plen = full_len
    while plen > 1 and buf[MAV_HEADER_LEN + plen - 1] == 0:
        plen -= 1
    buf[0] = MAV_STX2
    buf[1] = plen
    buf[2] = 0
    buf[3] = 0
    buf[4] = seq & 0xFF
    buf[5] = sysid & 0xFF
    buf[6] = compid & 0xFF
    put_int(buf, 7, msgid, 3)
    end = MAV_HEADER_LEN + plen
    crc = _crc_byte(crc_x25(buf, 1, end, 0xFFFF), crc_extra)
    put_int(buf, end, crc, 2)
    return end + 2


@njit(inline="always")   # a few lines: typed in its callers, not compiled on its own
def _payload_into(buf, pay, full_len):
    """The payload assembled in ``pay`` behind the header in ``buf``."""
    for k in range(full_len):
        buf[MAV_HEADER_LEN + k] = pay[k]


@njit
def pack_state_frame(buf, pay, seq, sysid, compid, time_usec, f, i):
    """HIL_STATE_QUATERNION (``f``: F_* float fields, ``i``: I_* integer fields, N_INTS of
    them) as a MAVLink 2 frame into ``buf``; returns its length. The payload is assembled in
    ``pay`` (256 bytes) through typed views, as :func:`parse_state_frame` reads it."""
    pu32, pf, p32 = pay.view(np.uint32), pay.view(np.float32), pay.view(np.int32)
    p16, pu16 = pay.view(np.int16), pay.view(np.uint16)
    pu32[0] = time_usec & 0xFFFFFFFF
    pu32[1] = (time_usec >> 32) & 0xFFFFFFFF
    for k in range(7):
        pf[2 + k] = f[k]        # float32, rounded to nearest even as struct.pack('<f')
    p32[9] = i[I_LAT]
    p32[10] = i[I_LON]
    p32[11] = i[I_ALT]
    p16[24] = i[I_VX]
    p16[25] = i[I_VY]
    p16[26] = i[I_VZ]
    pu16[27] = i[I_IND_AIRSPEED]
    pu16[28] = i[I_TRUE_AIRSPEED]
    p16[29] = i[I_XACC]
    p16[30] = i[I_YACC]
    p16[31] = i[I_ZACC]
    _payload_into(buf, pay, HIL_STATE_QUATERNION_LEN)
    return finish_frame(buf, HIL_STATE_QUATERNION_ID, HIL_STATE_QUATERNION_LEN,
                        HIL_STATE_QUATERNION_CRC, seq, sysid, compid)


@njit
def pack_controls_frame(buf, pay, seq, sysid, compid, time_usec, controls, mode, flags):
    """HIL_ACTUATOR_CONTROLS (16 ``controls``) as a MAVLink 2 frame into ``buf``; its length."""
    pu32, pf = pay.view(np.uint32), pay.view(np.float32)
    pu32[0] = time_usec & 0xFFFFFFFF
    pu32[1] = (time_usec >> 32) & 0xFFFFFFFF
    pu32[2] = flags & 0xFFFFFFFF
    pu32[3] = (flags >> 32) & 0xFFFFFFFF
    for k in range(16):
        pf[4 + k] = controls[k]
    pay[80] = mode & 0xFF
    _payload_into(buf, pay, HIL_ACTUATOR_CONTROLS_LEN)
    return finish_frame(buf, HIL_ACTUATOR_CONTROLS_ID, HIL_ACTUATOR_CONTROLS_LEN,
                        HIL_ACTUATOR_CONTROLS_CRC, seq, sysid, compid)


@njit
def check_frame(buf, n, msgid, full_len, crc_extra, pay, h):
    """Is ``buf[:n]`` exactly one whole unsigned MAVLink 2 frame of message ``msgid`` with a
    good CRC? If so its payload goes into ``pay`` zero-extended to ``full_len`` (MAVLink 2 cuts
    trailing zeros), its header into ``h`` (H_*), and True."""
    if n < MAV_HEADER_LEN + 3 or buf[0] != MAV_STX2 or buf[2] != 0:
        return False
    plen = np.int64(buf[1])
    if n != plen + MAV_HEADER_LEN + 2 or get_uint(buf, 7, 3) != msgid:
        return False
    if _crc_byte(crc_x25(buf, 1, n - 2, 0xFFFF), crc_extra) != get_uint(buf, n - 2, 2):
        return False
    for k in range(full_len):
        pay[k] = buf[MAV_HEADER_LEN + k] if k < plen else 0
    h[H_SEQ] = buf[4]
    h[H_SYS] = buf[5]
    h[H_COMP] = buf[6]
    h[H_LEN] = plen
    h[H_CRC] = get_uint(buf, n - 2, 2)
    h[H_COMPAT] = buf[3]
    h[H_TIME_LO] = get_uint(pay, 0, 4)
    h[H_TIME_HI] = get_uint(pay, 4, 4)
    return True


@njit
def parse_state_frame(buf, n, pay, h, f, i):
    """A HIL_STATE_QUATERNION frame (see :func:`check_frame`) -> its header ``h`` and fields
    ``f`` (F_*), ``i`` (I_*, N_INTS); False (nothing usable) for anything else. ``pay``: a
    payload buffer of a size the views below divide (256 bytes)."""
    if not check_frame(buf, n, HIL_STATE_QUATERNION_ID, HIL_STATE_QUATERNION_LEN,
                       HIL_STATE_QUATERNION_CRC, pay, h):
        return False
    # the payload's fields through typed views of ``pay`` (every field sits at a multiple of
    # its size; a little-endian machine, as numba's targets are)
    pf, p32, p16 = pay.view(np.float32), pay.view(np.int32), pay.view(np.int16)
    pu16 = pay.view(np.uint16)
    for k in range(7):
        f[k] = pf[2 + k]        # from byte 8
    i[I_LAT] = p32[9]           # bytes 36, 40, 44
    i[I_LON] = p32[10]
    i[I_ALT] = p32[11]
    i[I_VX] = p16[24]           # bytes 48 .. 62
    i[I_VY] = p16[25]
    i[I_VZ] = p16[26]
    i[I_IND_AIRSPEED] = pu16[27]
    i[I_TRUE_AIRSPEED] = pu16[28]
    i[I_XACC] = p16[29]
    i[I_YACC] = p16[30]
    i[I_ZACC] = p16[31]
    return True


@njit
def parse_controls_frame(buf, n, pay, h, controls):
    """A HIL_ACTUATOR_CONTROLS frame -> its header ``h`` (with flags and mode) and its 16
    ``controls``; False for anything else."""
    if not check_frame(buf, n, HIL_ACTUATOR_CONTROLS_ID, HIL_ACTUATOR_CONTROLS_LEN,
                       HIL_ACTUATOR_CONTROLS_CRC, pay, h):
        return False
    h[H_FLAGS_LO] = get_uint(pay, 8, 4)
    h[H_FLAGS_HI] = get_uint(pay, 12, 4)
    pf = pay.view(np.float32)
    for k in range(16):
        controls[k] = pf[4 + k]   # from byte 16
    h[H_MODE] = pay[80]
    return True


@njit(inline="always")   # a few lines: typed in its callers, not compiled on its own
def frame_time_is(h, time_usec):
    """The frame's time_usec (``h``'s two halves) equals ``time_usec`` (>= 0)."""
    return h[H_TIME_HI] == (time_usec >> 32) and h[H_TIME_LO] == (time_usec & 0xFFFFFFFF)


# -- the recording stream: records appended to a preallocated block ---------------------------
# A record is link.transport.REC_HEADER ('<BBBxqqI': kind, link, direction, pad, sim_ns,
# wall_ns, payload length) then the payload. ``tap`` is the writer's int64 state
# (core/tap_layout.py: the fill, the overflow count, the latest frame's sim time, the counts).
REC_HEADER_LEN = 24


@njit
def record_into(block, tap, kind, link, direction, sim_ns, wall_ns, data, n):
    """One record of ``data[:n]`` appended at the block's fill. False (nothing written,
    T_OVERFLOW counted) if it does not fit: the shell keeps room for a step's records."""
    pos = tap[T_POS]
    if pos + REC_HEADER_LEN + n > block.shape[0]:
        tap[T_OVERFLOW] += 1
        return False
    block[pos] = kind
    block[pos + 1] = link
    block[pos + 2] = direction
    block[pos + 3] = 0
    put_int(block, pos + 4, sim_ns, 8)
    put_int(block, pos + 12, wall_ns, 8)
    put_int(block, pos + 20, n, 4)
    pos += REC_HEADER_LEN
    for k in range(n):
        block[pos + k] = data[k]
    tap[T_POS] = pos + n
    return True


@njit
def frame_into(block, tap, keep, link, direction, sim_ns, wall_ns, data, n):
    """A frame seen on a link: counted, and with ``keep`` recorded (K_FRAME = 1)."""
    tap[T_COUNTS + 2 * link + direction] += 1
    if sim_ns > tap[T_SIM]:
        tap[T_SIM] = sim_ns
    if keep:
        record_into(block, tap, 1, link, direction, sim_ns, wall_ns, data, n)


@njit
def row_into(block, tap, sim_ns, wall_ns, row):
    """A per-step row of float64 (K_ROW = 4, the recorder reads it as '<%dd': the bytes of a
    float64 array on a little-endian machine, which every platform numba runs on is)."""
    record_into(block, tap, 4, 0, 0, sim_ns, wall_ns, row.view(np.uint8), 8 * row.shape[0])


_F1 = struct.Struct("<f")


def f32_decimal(v: float) -> float:
    """The shortest decimal that a float32 ``v`` is the rounding of (0.2f -> 0.2).

    MAVLink carries command and parameter values as float32, so a loss of 0.2 arrives as
    0.20000000298. Reading it back as the decimal a person (or a scenario file) wrote keeps a
    fault injected over MAVLink identical to the scenario's float64 value, hence a flight over
    UDP identical to ``sim.simulate``."""
    if not math.isfinite(v):
        return v
    try:
        want = _F1.pack(v)
    except OverflowError:   # not a float32 at all: nothing to undo
        return v
    for p in range(1, 10):
        d = float(f"{v:.{p}g}")
        if _F1.pack(d) == want:
            return d
    return v


# -- PX4's simulator frames over TCP: HIL_SENSOR, HIL_GPS, and the byte stream -----------------
# The same framing as the two messages above (MAVLink 2, trailing zeros cut, CRC with
# crc_extra; byte-identical to pymavlink both ways, tests/test_px4_frames.py). On TCP the frames
# come as a byte stream: :func:`stream_unit` cuts it where pymavlink's parser would, and
# :func:`take_frames` reads the run of whole frames of the four simulator messages at its head.
MAV_STX1 = 0xFE
MAV_SIGNATURE_LEN = 13
HIL_SENSOR_ID, HIL_SENSOR_CRC, HIL_SENSOR_LEN = 107, 108, 65
HIL_GPS_ID, HIL_GPS_CRC, HIL_GPS_LEN = 113, 124, 39
N_SENSOR_FLOATS = 13   # xacc, yacc, zacc, x/y/zgyro, x/y/zmag, abs_pressure, diff_pressure,
#                        pressure_alt, temperature: HIL_SENSOR's floats in wire order
# HIL_GPS's fields (int64), as pack_gps_frame takes them and parse_gps_frame gives them
(GP_FIX, GP_LAT, GP_LON, GP_ALT, GP_EPH, GP_EPV, GP_VEL, GP_VN, GP_VE, GP_VD, GP_COG, GP_SATS,
 GP_ID, GP_YAW) = range(14)
N_GPS_FIELDS = 14
# a row of take_frames' integer output: time_usec (its uint64 bits), the sender's ids, then the
# message's integer fields (HIL_SENSOR: fields_updated, id; HIL_GPS: GP_*; HIL_STATE_QUATERNION:
# I_*; HIL_ACTUATOR_CONTROLS: mode, flags)
R_TIME, R_SYS, R_COMP, R_FIELDS = 0, 1, 2, 3
N_ROW_INTS, N_ROW_FLOATS = R_FIELDS + N_GPS_FIELDS, 16
N_ROWS = 64
OTHER = -1   # a unit take_frames leaves to pymavlink
NO_STOP = -2


@njit
def pack_sensor_frame(buf, pay, seq, sysid, compid, time_usec, v, fields_updated, sensor_id):
    """HIL_SENSOR (``v``: its N_SENSOR_FLOATS floats, saturated at ±FLT_MAX as
    :func:`finite_f32`) as a MAVLink 2 frame into ``buf``; returns its length."""
    pu32, pf = pay.view(np.uint32), pay.view(np.float32)
    pu32[0] = time_usec & 0xFFFFFFFF
    pu32[1] = (time_usec >> 32) & 0xFFFFFFFF
    for k in range(N_SENSOR_FLOATS):
        pf[2 + k] = f32(v[k])    # from byte 8
    pu32[15] = fields_updated & 0xFFFFFFFF   # byte 60
    pay[64] = sensor_id & 0xFF               # the extension field
    _payload_into(buf, pay, HIL_SENSOR_LEN)
    return finish_frame(buf, HIL_SENSOR_ID, HIL_SENSOR_LEN, HIL_SENSOR_CRC, seq, sysid, compid)


@njit
def parse_sensor_frame(buf, n, pay, h, v, ints):
    """A HIL_SENSOR frame (:func:`check_frame`) -> its header ``h``, floats ``v`` and
    ``ints[0]`` fields_updated, ``ints[1]`` id; False for anything else."""
    if not check_frame(buf, n, HIL_SENSOR_ID, HIL_SENSOR_LEN, HIL_SENSOR_CRC, pay, h):
        return False
    pf = pay.view(np.float32)
    for k in range(N_SENSOR_FLOATS):
        v[k] = pf[2 + k]
    ints[0] = get_uint(pay, 60, 4)
    ints[1] = pay[64]
    return True


# HIL_GPS's integer fields after time_usec: (GP_ index, byte offset, bytes, signed), wire order
_GPS_LAYOUT = ((GP_LAT, 8, 4, True), (GP_LON, 12, 4, True), (GP_ALT, 16, 4, True),
               (GP_EPH, 20, 2, False), (GP_EPV, 22, 2, False), (GP_VEL, 24, 2, False),
               (GP_VN, 26, 2, True), (GP_VE, 28, 2, True), (GP_VD, 30, 2, True),
               (GP_COG, 32, 2, False), (GP_FIX, 34, 1, False), (GP_SATS, 35, 1, False),
               (GP_ID, 36, 1, False), (GP_YAW, 37, 2, False))


@njit
def pack_gps_frame(buf, pay, seq, sysid, compid, time_usec, g):
    """HIL_GPS (``g``: its N_GPS_FIELDS integers, GP_*, each in its field's range) as a
    MAVLink 2 frame into ``buf``; returns its length."""
    put_int(pay, 0, time_usec, 8)
    for idx, off, nb, _signed in _GPS_LAYOUT:
        put_int(pay, off, g[idx], nb)
    _payload_into(buf, pay, HIL_GPS_LEN)
    return finish_frame(buf, HIL_GPS_ID, HIL_GPS_LEN, HIL_GPS_CRC, seq, sysid, compid)


@njit
def parse_gps_frame(buf, n, pay, h, g):
    """A HIL_GPS frame -> its header ``h`` and fields ``g`` (GP_*); False for anything else."""
    if not check_frame(buf, n, HIL_GPS_ID, HIL_GPS_LEN, HIL_GPS_CRC, pay, h):
        return False
    for idx, off, nb, signed in _GPS_LAYOUT:
        v = get_uint(pay, off, nb)
        if signed and v >= np.int64(1) << (8 * nb - 1):
            v -= np.int64(1) << (8 * nb)
        g[idx] = v
    return True


@njit
def stream_unit(buf, pos, end):
    """The length of the unit at ``buf[pos:end]`` as pymavlink's parser consumes a stream: a
    MAVLink 2 frame (its length from the header, a signature's 13 bytes with incompat flag 1),
    a MAVLink 1 frame, or one byte that starts neither (garbage); 0 if it is not all there."""
    if end <= pos:
        return 0
    b = buf[pos]
    if b != MAV_STX2 and b != MAV_STX1:
        return 1
    if end - pos < 3:
        return 0
    n = np.int64(buf[pos + 1]) + (MAV_HEADER_LEN + 2 if b == MAV_STX2 else 8)
    if b == MAV_STX2 and buf[pos + 2] & 1:
        n += MAV_SIGNATURE_LEN
    return n if pos + n <= end else 0


@njit
def take_frames(buf, pos, end, one, pay, h, kinds, vals, ints, block, tap, keep, link, sim_ns,
                wall_ns, stop_id):
    """The whole frames at the head of the stream ``buf[pos:end]``, while they are unsigned
    frames of HIL_SENSOR, HIL_GPS, HIL_STATE_QUATERNION or HIL_ACTUATOR_CONTROLS with a good
    CRC: each parsed into row r (``kinds[r]`` its message id, ``vals[r]`` its floats,
    ``ints[r]`` R_* then its integers), counted and (``keep``) recorded on ``link`` rx
    (``one``: a frame's scratch of MAV_MAX_FRAME + 13 bytes). Stops after a unit that is none of
    them (its row: ``kinds`` OTHER, ``ints[r, 0]`` its offset, ``ints[r, 1]`` its length: the
    shell's general path reads it), after a frame of message ``stop_id`` (NO_STOP: none; the
    vehicle stops at the answer it waits for), before a unit not all there yet, or with the
    rows full. Returns (rows, the offset after the last unit taken)."""
    r = 0
    while r < kinds.shape[0]:
        n = stream_unit(buf, pos, end)
        if n == 0:
            break
        kind = OTHER
        if n >= MAV_HEADER_LEN + 3 and buf[pos] == MAV_STX2 and buf[pos + 2] == 0:
            for k in range(n):
                one[k] = buf[pos + k]
            msgid = get_uint(one, 7, 3)
            row_i, row_v = ints[r], vals[r]
            if msgid == HIL_SENSOR_ID:
                if parse_sensor_frame(one, n, pay, h, row_v, row_i[R_FIELDS:]):
                    kind = msgid
            elif msgid == HIL_GPS_ID:
                if parse_gps_frame(one, n, pay, h, row_i[R_FIELDS:]):
                    kind = msgid
            elif msgid == HIL_STATE_QUATERNION_ID:
                if parse_state_frame(one, n, pay, h, row_v, row_i[R_FIELDS:]):
                    kind = msgid
            elif msgid == HIL_ACTUATOR_CONTROLS_ID:
                if parse_controls_frame(one, n, pay, h, row_v):
                    row_i[R_FIELDS] = h[H_MODE]
                    row_i[R_FIELDS + 1] = h[H_FLAGS_LO] | (h[H_FLAGS_HI] << 32)
                    kind = msgid
            if kind != OTHER:
                row_i[R_TIME] = h[H_TIME_LO] | (h[H_TIME_HI] << 32)
                row_i[R_SYS] = h[H_SYS]
                row_i[R_COMP] = h[H_COMP]
                frame_into(block, tap, keep, link, 1, sim_ns, wall_ns, one, n)
        kinds[r] = kind
        if kind == OTHER:
            ints[r, 0] = pos
            ints[r, 1] = n
        pos += n
        r += 1
        if kind == OTHER or kind == stop_id:
            break
    return r, pos


@njit
def controls_frame_into(tx, pay, seq, sysid, compid, time_usec, controls, mode, flags, block,
                        tap, keep, link, sim_ns, wall_ns):
    """The PX4 autopilot's answer in one call: HIL_ACTUATOR_CONTROLS framed into ``tx``
    (:func:`pack_controls_frame`), counted and (``keep``) recorded on ``link`` tx; its length."""
    n = pack_controls_frame(tx, pay, seq, sysid, compid, time_usec, controls, mode, flags)
    frame_into(block, tap, keep, link, 0, sim_ns, wall_ns, tx, n)
    return n
