"""What the vehicle tells ground stations: one builder per MAVLink message, and the schedule.

Each builder takes the vehicle node and returns the message (or a list of them) for its
current state; :data:`BUILDERS` maps message ids to builders (what REQUEST_MESSAGE may ask
for). :class:`Telemetry` keeps the streamed messages' wall-clock intervals
(MAV_CMD_SET_MESSAGE_INTERVAL changes them: µs, 0 = the default, -1 = off) and says which are
due. Values are the plant's truth at the current step, in NED/FRD (``core.wire``), each in the
range MAVLink gives its field whatever the vehicle does (a vehicle tumbling out of control
included): angles wrapped (``core.wire.attitude_ned``: the plant's Euler state itself is never
wrapped), floats finite, integers clamped, headings in [0, 35999] cdeg.
"""
from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from ..sim import vehicle_observation
from ..core.wire import HOME_ALT_M, HOME_LAT_DEG, HOME_LON_DEG, attitude_ned, encode_motors, \
    finite_f32, i32
from . import guard as link_guard
from .rates import DEFAULT_INTERVALS  # the one table (replay reads it too)

M = mavlink
BASE_MODE = M.MAV_MODE_FLAG_SAFETY_ARMED | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
CUSTOM_FLYING, CUSTOM_PAUSED = 0, 1
CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET)
SENSORS = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
           | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
           | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
           | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)

MIN_INTERVAL_S = 0.001


def _package_version() -> str:
    try:
        from importlib.metadata import version
        return version("quadftc-sitl")
    except Exception:
        return "0.1.0"


def _ms(n) -> int:
    return int(n.plant.time_usec // 1000) & 0xFFFFFFFF


# -- builders: node -> message | list | None ------------------------------------------------
def heartbeat(n):
    status = n.watch.system_status(n.lockstep)
    if n.relay.controller_status == M.MAV_STATE_EMERGENCY:
        status = M.MAV_STATE_EMERGENCY   # the controller's FDI has declared a motor failed
    return M.MAVLink_heartbeat_message(
        M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_GENERIC, BASE_MODE,
        CUSTOM_PAUSED if n.paused else CUSTOM_FLYING, status, 3)


def _rates(s) -> tuple[float, float, float]:
    """Body rates FRD (the plant's model: its Euler-angle rates), finite as float32."""
    return finite_f32(s[9]), finite_f32(-s[10]), finite_f32(-s[11])


def attitude(n):
    s = n.plant.state
    return M.MAVLink_attitude_message(_ms(n), *attitude_ned(s), *_rates(s))


def attitude_quaternion(n):
    s = n.plant.state
    q = n.plant.quaternion_ned   # the rigid body's own quaternion; Eq. 8's from its angles
    return M.MAVLink_attitude_quaternion_message(_ms(n), q[0], q[1], q[2], q[3], *_rates(s),
                                                 [0.0] * 4)


def local_position_ned(n):
    s = n.plant.state
    return M.MAVLink_local_position_ned_message(
        _ms(n), *(finite_f32(v) for v in (s[0], -s[1], -s[2], s[6], -s[7], -s[8])))


def global_position_int(n):
    s = n.plant.state
    h = vehicle_observation(n.plant)
    hdg = int(round(math.degrees(attitude_ned(s)[2]) % 360 * 100)) % 36000   # 0..35999 cdeg
    return M.MAVLink_global_position_int_message(
        _ms(n), h.lat, h.lon, h.alt, i32(s[2] * 1000), h.vx, h.vy, h.vz, hdg)


def servo_output_raw(n):
    p = n.plant
    v = p.vehicle
    c = encode_motors(p.mixer.saturate(p.last_u), v.u_min, v.u_max, v.command_map == "speed")
    pwm = [int(round(1000 + 1000 * x)) for x in c[:4]]
    return M.MAVLink_servo_output_raw_message(p.time_usec & 0xFFFFFFFF, 0, *pwm, 0, 0, 0, 0)


def sys_status(n):
    health = SENSORS
    if any(n.plant.faults.loss):
        health &= ~M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS

    def c(x):
        return x & 0xFFFF
    return M.MAVLink_sys_status_message(
        SENSORS, SENSORS, health, 0, 65535, -1, -1, 0, c(n.rx_dropped()), c(n.late),
        c(n.plant.rejected_commands), c(n.resends), c(n.stale))


def named_values(n):
    """The vehicle's counters, the real-time factor, and the drops per reason (all links)."""
    ms = _ms(n)
    out = [M.MAVLink_named_value_int_message(ms, k.encode(), v & 0x7FFFFFFF)
           for k, v in (("late", n.late), ("refused", n.plant.rejected_commands),
                        ("resends", n.resends), ("stale", n.stale),
                        ("step", n.plant.step_index))]
    out.append(M.MAVLink_named_value_float_message(ms, b"rtf", n.rtf))
    tot = dict.fromkeys(link_guard.REASONS, 0)
    for g in n.guards():
        for k, v in g.drops.items():
            tot[k] += v
    out += [M.MAVLink_named_value_int_message(ms, link_guard.NV_NAMES[k].encode(),
                                              v & 0x7FFFFFFF) for k, v in tot.items()]
    out.append(M.MAVLink_named_value_int_message(ms, b"denied", n.refusals & 0x7FFFFFFF))
    return out


def autopilot_version(n):
    major, minor, patch = (int(x) for x in (_package_version().split(".") + ["0"] * 3)[:3])
    sw = (major << 24) | (minor << 16) | (patch << 8) | 0xFF   # FIRMWARE_VERSION_TYPE_OFFICIAL
    return M.MAVLink_autopilot_version_message(
        CAPABILITIES, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0x51FDC0DE, [0] * 18)


def home_position(n):   # home = the local origin (core.wire), PX4 SITL's
    return M.MAVLink_home_position_message(
        int(round(HOME_LAT_DEG * 1e7)), int(round(HOME_LON_DEG * 1e7)),
        int(round(HOME_ALT_M * 1000)), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0,
        n.plant.time_usec)


def attitude_target(n):
    """The controller's last ATTITUDE_TARGET, as it sent it (raw bytes), or None."""
    return n.relay.last_attitude_target


BUILDERS = {
    M.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    M.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    M.MAVLINK_MSG_ID_ATTITUDE: attitude,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: attitude_quaternion,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: servo_output_raw,
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: attitude_target,
    M.MAVLINK_MSG_ID_NAMED_VALUE_INT: named_values,
    M.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
    M.MAVLINK_MSG_ID_HOME_POSITION: home_position,
}


class Telemetry:
    """The streamed messages' intervals (wall seconds; inf = off) and when each is next due."""

    def __init__(self, defaults: dict[int, float] = DEFAULT_INTERVALS):
        self.defaults = dict(defaults)
        self.intervals = dict(defaults)
        self.next_send = dict.fromkeys(defaults, 0.0)

    def streamed(self, mid: int) -> bool:
        return mid in self.intervals

    def set_interval(self, mid: int, us: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL's param2: µs, 0 = default, -1 = off."""
        if us == 0:
            iv = self.defaults[mid]
        elif us < 0:
            iv = math.inf
        else:
            iv = max(us * 1e-6, MIN_INTERVAL_S)
        self.intervals[mid] = iv
        self.next_send[mid] = 0.0

    def interval_us(self, mid: int) -> float:
        iv = self.intervals[mid]
        return -1.0 if math.isinf(iv) else iv * 1e6

    def soon(self, mid: int) -> None:
        """Send ``mid`` at the next chance (a state change a ground station should see now)."""
        self.next_send[mid] = 0.0

    def due(self, now: float) -> list[int]:
        out = []
        for mid, iv in self.intervals.items():
            if now >= self.next_send[mid] and math.isfinite(iv):
                nxt = self.next_send[mid] + iv
                self.next_send[mid] = nxt if nxt > now else now + iv
                out.append(mid)
        return out
