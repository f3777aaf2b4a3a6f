"""Frames and angles that need no compiler: the simulated home and the flat-earth map around
it, and the quaternion -> Euler angle conversion, as plain Python.

``core/wire.py`` compiles :func:`quaternion_to_euler_` for the flight core (numba, the same
function: one source); readers of a flight log (``quadftc replay``, which regenerates the
ground-station stream from the recorded quaternions) call it from here without loading numba.
"""
from __future__ import annotations

import math

# Home of the simulated flight (PX4 SITL's default, Zurich), for lat/lon/alt in HIL_STATE.
HOME_LAT_DEG = 47.397742
HOME_LON_DEG = 8.545594
HOME_ALT_M = 488.0
_EARTH_R_M = 6378137.0
# flat earth around home: metres north/east to degrees
_DEG_PER_M_NORTH = math.degrees(1.0 / _EARTH_R_M)
_DEG_PER_M_EAST = math.degrees(1.0 / (_EARTH_R_M * math.cos(math.radians(HOME_LAT_DEG))))


def quaternion_to_euler_(w, x, y, z):
    """(ok, roll, pitch, yaw); ok is False for a quaternion with no usable norm."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not (n > 0 and math.isfinite(n)):
        return False, 0.0, 0.0, 0.0
    w, x, y, z = w / n, x / n, y / n, z / n
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    sp = 2 * (w * y - z * x)
    pitch = math.asin(1.0 if sp > 1 else -1.0 if sp < -1 else sp)
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return True, roll, pitch, yaw
