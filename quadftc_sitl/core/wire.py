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
(the paper's model uses Euler-angle rates as body rates; so do we).
"""
from __future__ import annotations

import math
import struct
from typing import NamedTuple

_F4 = struct.Struct("<4f")
_F3 = struct.Struct("<3f")
_F16 = struct.Struct("<16f")

# Home of the simulated flight (PX4 SITL's default, Zurich), for lat/lon/alt in HIL_STATE.
HOME_LAT_DEG = 47.397742
HOME_LON_DEG = 8.545594
HOME_ALT_M = 488.0
_EARTH_R_M = 6378137.0
# flat earth around home: metres north/east to degrees
_DEG_PER_M_NORTH = math.degrees(1.0 / _EARTH_R_M)
_DEG_PER_M_EAST = math.degrees(1.0 / (_EARTH_R_M * math.cos(math.radians(HOME_LAT_DEG))))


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


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """ZYX Euler angles -> unit quaternion (w, x, y, z)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def quaternion_to_euler(q) -> tuple[float, float, float]:
    """Unit quaternion (w, x, y, z) -> ZYX Euler angles (roll, pitch, yaw)."""
    w, x, y, z = q
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not n > 0 or not math.isfinite(n):
        raise ValueError(f"not a usable quaternion: {tuple(q)}")
    w, x, y, z = w / n, x / n, y / n, z / n
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    sp = 2 * (w * y - z * x)
    pitch = math.asin(1.0 if sp > 1 else -1.0 if sp < -1 else sp)
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


_F1 = struct.Struct("<f")


def f32_decimal(v: float) -> float:
    """The shortest decimal that a float32 ``v`` is the rounding of (0.2f -> 0.2).

    MAVLink carries command and parameter values as float32, so a loss of 0.2 arrives as
    0.20000000298. Reading it back as the decimal a person (or a scenario file) wrote keeps a
    fault injected over MAVLink identical to the scenario's float64 value, hence a flight over
    UDP identical to ``core.sim.simulate``."""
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


def _i16(v: float) -> int:
    return max(-32768, min(32767, int(round(v))))


def _i32(v: float) -> int:
    return max(-2**31, min(2**31 - 1, int(round(v))))


def encode_state(time_usec: int, s, specific_force_z_m_s2: float = 0.0) -> HilState:
    """Plant state (paper frame, 12 floats) -> HIL_STATE_QUATERNION fields at wire precision."""
    x, y, z, phi, th, psi, vx, vy, vz, dphi, dth, dpsi = s
    q = _F4.unpack(_F4.pack(*euler_to_quaternion(phi, -th, -psi)))
    rates = _F3.unpack(_F3.pack(dphi, -dth, -dpsi))
    lat = HOME_LAT_DEG + x * _DEG_PER_M_NORTH
    lon = HOME_LON_DEG - y * _DEG_PER_M_EAST
    return HilState(int(time_usec), q, rates[0], rates[1], rates[2],
                    _i32(lat * 1e7), _i32(lon * 1e7), _i32((HOME_ALT_M + z) * 1000.0),
                    _i16(vx * 100), _i16(-vy * 100), _i16(-vz * 100),
                    zacc=_i16(-specific_force_z_m_s2 / 9.80665 * 1000))


def decode_state(h: HilState) -> Observation:
    """HIL_STATE_QUATERNION fields -> the controller's observation (paper frame)."""
    roll, pitch, yaw = quaternion_to_euler(h.attitude_quaternion)
    return Observation(h.time_usec * 1e-6, (roll, -pitch, -yaw),
                       (h.rollspeed, -h.pitchspeed, -h.yawspeed),
                       h.alt / 1000.0 - HOME_ALT_M, -h.vz / 100.0)


def state_is_finite(h: HilState) -> bool:
    vals = (*h.attitude_quaternion, h.rollspeed, h.pitchspeed, h.yawspeed)
    return all(math.isfinite(v) for v in vals)


def encode_motors(u, u_min: float, u_max: float, speed: bool = False) -> tuple[float, ...]:
    """Motor commands -> HIL_ACTUATOR_CONTROLS.controls (16 float32, motors in [0, 1] first).

    ``speed`` False: controls[i] = (u_i - u_min) / (u_max - u_min) (PX4's SIH and the paper's
    vehicle: the command is linear in thrust). ``speed`` True: the rotor speed √u is linear in
    the command, controls[i] = (√u_i - √u_min) / (√u_max - √u_min) (Gazebo's motor model,
    ω = ω_min + c (ω_max - ω_min), thrust = K ω²). Clipped to [0, 1].
    """
    c = [0.0] * 16
    if speed:
        lo, hi = math.sqrt(u_min), math.sqrt(u_max)
        for i, ui in enumerate(u):
            v = (math.sqrt(ui) - lo) / (hi - lo) if ui > 0 else -1.0
            c[i] = 0.0 if v < 0 else 1.0 if v > 1 else v
    else:
        span = u_max - u_min
        for i, ui in enumerate(u):
            v = (ui - u_min) / span
            c[i] = 0.0 if v < 0 else 1.0 if v > 1 else v
    return _F16.unpack(_F16.pack(*c))


def decode_motors(controls, u_min: float, u_max: float, n: int = 4,
                  speed: bool = False) -> tuple[float, ...] | None:
    """HIL_ACTUATOR_CONTROLS.controls -> motor commands, or None if any motor value is unusable.

    A NaN, an infinity or a value outside [0, 1] is refused here, before it can reach the plant.
    ``speed``: the inverse of :func:`encode_motors`'s speed mapping.
    """
    out = []
    if speed:
        lo, hi = math.sqrt(u_min), math.sqrt(u_max)
        for c in controls[:n]:
            if not (0.0 <= c <= 1.0):  # also False for NaN
                return None
            w = lo + c * (hi - lo)
            out.append(w * w)
        return tuple(out)
    span = u_max - u_min
    for c in controls[:n]:
        if not (0.0 <= c <= 1.0):  # also False for NaN
            return None
        out.append(u_min + c * span)
    return tuple(out)
