"""Attitude from HIL_SENSOR: a complementary filter on gyro, accelerometer and magnetometer.

State: Euler angles in NED/FRD (roll, pitch, yaw). Per sensor frame (dt):

1. propagate with the gyro: angles += gyro dt. The plant's model uses Euler-angle rates as its
   body rates (README, "Frames"), and so the simulated gyro reports them; integrating them is
   exact for this model (a real gyro would need the kinematic map first);
2. tilt from the accelerometer, *corrected for the vehicle's own acceleration*: a multirotor's
   accelerometer measures thrust and drag, not gravity, so the plain accelerometer tilt says
   "level" whenever the vehicle is in steady flight. With a_NED the acceleration from the last
   two GPS velocity fixes, g_body = R(angles)ᵀ a_NED - f_meas points along gravity, and
   roll_m = atan2(g_y, g_z), pitch_m = atan2(-g_x, √(g_y² + g_z²));
3. heading from the magnetometer, tilt-compensated with the current roll and pitch, relative
   to the field's declination;
4. blend: angle += (dt / τ) · wrap(measured - angle), τ = ``tau_s`` (5 s): the gyro for the
   fast part, the references for the drift.

Plain functions over floats and a NamedTuple (per-step code in the compiled core's style).
"""
from __future__ import annotations

import math
from typing import NamedTuple


class FilterState(NamedTuple):
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    started: bool = False


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def _rot_t(roll: float, pitch: float, yaw: float, v):
    """R(roll, pitch, yaw)ᵀ v (NED -> body FRD), ZYX."""
    cr, sr, cp, sp, cy, sy = (math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch),
                              math.cos(yaw), math.sin(yaw))
    r = ((cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy),
         (cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy),
         (-sp, sr * cp, cr * cp))
    return tuple(r[0][i] * v[0] + r[1][i] * v[1] + r[2][i] * v[2] for i in range(3))


def tilt_from_gravity(g_body) -> tuple[float, float]:
    gx, gy, gz = g_body
    return math.atan2(gy, gz), math.atan2(-gx, math.sqrt(gy * gy + gz * gz))


def heading_from_mag(mag, roll: float, pitch: float, declination: float) -> float:
    mx, my, mz = mag
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    xh = mx * cp + my * sr * sp + mz * cr * sp
    yh = my * cr - mz * sr
    return _wrap(math.atan2(-yh, xh) + declination)


def update(s: FilterState, gyro, acc, mag, a_ned, dt: float, tau_s: float,
           declination: float) -> FilterState:
    """One frame. ``mag`` None: no heading correction this frame."""
    if not s.started:   # first frame: the references alone
        roll, pitch = tilt_from_gravity(tuple(-x for x in acc))
        yaw = heading_from_mag(mag, roll, pitch, declination) if mag is not None else 0.0
        return FilterState(roll, pitch, yaw, True)
    roll = s.roll + gyro[0] * dt
    pitch = s.pitch + gyro[1] * dt
    yaw = s.yaw + gyro[2] * dt
    k = min(1.0, dt / tau_s)
    ab = _rot_t(roll, pitch, yaw, a_ned)
    rm, pm = tilt_from_gravity((ab[0] - acc[0], ab[1] - acc[1], ab[2] - acc[2]))
    roll += k * _wrap(rm - roll)
    pitch += k * _wrap(pm - pitch)
    if mag is not None:
        yaw += k * _wrap(heading_from_mag(mag, roll, pitch, declination) - yaw)
    return FilterState(roll, pitch, _wrap(yaw), True)
