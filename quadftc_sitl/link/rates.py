"""The vehicle's streamed telemetry rates (the one table): link/telemetry.py streams them,
``quadftc replay`` regenerates a lockstep flight's ground-station stream at them; this module
imports only pymavlink's dialect, so a log reader does not load the flight core."""
from __future__ import annotations

from pymavlink.dialects.v20 import common as M

# Streamed telemetry, wall-clock intervals in seconds.
DEFAULT_INTERVALS = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 0.04,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 0.04,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.1,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.2,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 0.1,
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 0.1,      # relayed from the controller
    M.MAVLINK_MSG_ID_NAMED_VALUE_INT: 1.0,      # link counters: late, refused, resends, stale
}
