"""Attitude from HIL_SENSOR: a complementary filter on gyro, accelerometer and magnetometer.

State: Euler angles in NED/FRD (roll, pitch, yaw). Per sensor frame (dt):

1. propagate with the gyro: angles += gyro dt. The plant's model uses Euler-angle rates as its
   body rates (docs/model.md, "Frames"), and so the simulated gyro reports them; integrating them is
   exact for this model (a real gyro would need the kinematic map first);
2. tilt from the accelerometer, *corrected for the vehicle's own acceleration*: a multirotor's
   accelerometer measures thrust and drag, not gravity, so the plain accelerometer tilt says
   "level" whenever the vehicle is in steady flight. With a_NED the acceleration from the last
   two GPS velocity fixes, g_body = R(angles)ᵀ a_NED - f_meas points along gravity, and
   roll_m = atan2(g_y, g_z), pitch_m = atan2(-g_x, √(g_y² + g_z²));
3. heading from the magnetometer, tilt-compensated with the current roll and pitch, relative
   to the field's declination, on the frames that carry it (HIL_SENSOR's ``fields_updated``:
   a magnetometer may run slower than the IMU, or be absent). The first magnetometer sample
   sets the heading outright; without one the yaw is the gyro's integral alone, from 0 at the
   first frame (the heading relative to power-on, as any autopilot without a compass);
4. blend: angle += (dt / τ) · wrap(measured - angle), τ = ``tau_s`` (5 s): the gyro for the
   fast part, the references for the drift.

Per-step compiled code in the core's style (``core/jit.py``): :func:`update_into` works on the
filter's state array (F_* indices) in place; :func:`update` is the Python shell over the
:class:`FilterState` named tuple.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..core.jit import entry, njit

# the filter's state array
F_ROLL, F_PITCH, F_YAW, F_STARTED, F_HEADED = range(5)
N_FILTER = 5


class FilterState(NamedTuple):
    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    started: bool = False
    headed: bool = False     # a magnetometer sample has set the heading


@njit
def wrap(a):
    """An angle into [-π, π)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


@njit
def tilt_from_gravity_(gx, gy, gz):
    """(roll, pitch) of the body whose FRD axes see gravity as (gx, gy, gz) (step 2)."""
    return math.atan2(gy, gz), math.atan2(-gx, math.sqrt(gy * gy + gz * gz))


@njit
def heading_from_mag_(mx, my, mz, roll, pitch, declination):
    """Tilt-compensated heading from the magnetometer (step 3)."""
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    xh = mx * cp + my * sr * sp + mz * cr * sp
    yh = my * cr - mz * sr
    return wrap(math.atan2(-yh, xh) + declination)


@njit
def update_into(s, gyro, acc, mag, has_mag, a_ned, dt, tau_s, declination):
    """One frame (steps 1-4) on the state array ``s`` in place. ``has_mag`` False: no heading
    correction this frame (``mag`` is then not read)."""
    if s[F_STARTED] == 0.0:   # first frame: the references alone
        roll, pitch = tilt_from_gravity_(-acc[0], -acc[1], -acc[2])
        s[F_ROLL], s[F_PITCH] = roll, pitch
        s[F_YAW] = heading_from_mag_(mag[0], mag[1], mag[2], roll, pitch, declination) \
            if has_mag else 0.0
        s[F_STARTED] = 1.0
        s[F_HEADED] = 1.0 if has_mag else 0.0
        return
    roll = s[F_ROLL] + gyro[0] * dt
    pitch = s[F_PITCH] + gyro[1] * dt
    yaw = s[F_YAW] + gyro[2] * dt
    k = min(1.0, dt / tau_s)
    # R(roll, pitch, yaw)ᵀ a_NED (NED -> body FRD, ZYX)
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    a0, a1, a2 = a_ned[0], a_ned[1], a_ned[2]
    ab0 = cp * cy * a0 + cp * sy * a1 + -sp * a2
    ab1 = (sr * sp * cy - cr * sy) * a0 + (sr * sp * sy + cr * cy) * a1 + sr * cp * a2
    ab2 = (cr * sp * cy + sr * sy) * a0 + (cr * sp * sy - sr * cy) * a1 + cr * cp * a2
    rm, pm = tilt_from_gravity_(ab0 - acc[0], ab1 - acc[1], ab2 - acc[2])
    roll += k * wrap(rm - roll)
    pitch += k * wrap(pm - pitch)
    if has_mag:
        heading = heading_from_mag_(mag[0], mag[1], mag[2], roll, pitch, declination)
        # the first magnetometer sample (a compass that starts late): the heading outright
        yaw = yaw + k * wrap(heading - yaw) if s[F_HEADED] != 0.0 else heading
        s[F_HEADED] = 1.0
    s[F_ROLL], s[F_PITCH], s[F_YAW] = roll, pitch, wrap(yaw)


# -- the climb rate: the accelerometer, corrected by the GPS velocity -------------------------------
# What PX4's EKF2 does for its vertical velocity, in its simplest form: integrate the
# accelerometer's specific force along the vertical (rotated by the attitude just estimated)
# at the sensor rate, and pull the integral toward the GPS climb rate at each fix (a first-order
# complementary filter, time constant tau_s). The FDI's vertical residual needs a climb rate as
# fresh as its thrust command; the GPS alone gives one 10 times a second, held between fixes.
V_CLIMB, V_STARTED = 0, 1
N_CLIMB = 2


@njit
def climb_into(v, acc, roll, pitch, gravity, dt, measured, gain):
    """One frame on the climb state ``v`` in place: ``acc`` the specific force (FRD, m/s²),
    ``roll``/``pitch`` (NED/FRD, rad) the attitude estimate; ``measured`` a climb rate (m/s,
    up) that came with this frame, weighed ``gain`` (0: none came; the shell gives the time
    since the last one over tau_s). Until the first measurement the climb rate is 0 (at rest);
    the first one sets it outright."""
    if gain > 0.0 and v[V_STARTED] == 0.0:
        v[V_CLIMB] = measured
        v[V_STARTED] = 1.0
        return
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    f_down = -sp * acc[0] + sr * cp * acc[1] + cr * cp * acc[2]   # (R_nb f)_down
    climb = v[V_CLIMB] - (f_down + gravity) * dt                    # a_down = f_down + g
    if gain > 0.0:
        climb += min(1.0, gain) * (measured - climb)
    v[V_CLIMB] = climb


class ClimbFilter:
    """The climb rate of one flight (:func:`climb_into`) on its state array, the compiled entry
    found once (the PX4-style autopilot calls it every sensor frame)."""

    def __init__(self, tau_s: float = 0.5):
        self.tau_s = float(tau_s)
        self.v = np.zeros(N_CLIMB)
        self._acc = np.zeros(3)
        self._t_fix: float | None = None
        self._step = entry(climb_into, self.v, self._acc, 0.0, 0.0, 9.81, 0.001, 0.0, 0.0,
                           key=ClimbFilter)

    def update(self, acc, roll: float, pitch: float, gravity: float, dt: float,
               fix=None) -> float:
        """One frame; ``fix``: (t_s, climb m/s up) of a GPS fix that came since the last frame,
        or None. Returns the climb rate."""
        gain, measured = 0.0, 0.0
        if fix is not None:
            t, measured = fix
            gain = 1.0 if self._t_fix is None else min(1.0, (t - self._t_fix) / self.tau_s)
            self._t_fix = t
        self._acc[:] = acc
        self._step(self.v, self._acc, float(roll), float(pitch), float(gravity), float(dt),
                   float(measured), float(gain))
        return float(self.v[V_CLIMB])

    @property
    def started(self) -> bool:
        return self.v[V_STARTED] != 0.0


# -- the Python shell ---------------------------------------------------------------------------

def _wrap(a: float) -> float:
    return wrap(float(a))


def tilt_from_gravity(g_body) -> tuple[float, float]:
    gx, gy, gz = (float(v) for v in g_body)
    return tilt_from_gravity_(gx, gy, gz)


def heading_from_mag(mag, roll: float, pitch: float, declination: float) -> float:
    mx, my, mz = (float(v) for v in mag)
    return heading_from_mag_(mx, my, mz, float(roll), float(pitch), float(declination))


class Filter:
    """The filter of one flight: its state array and preallocated inputs, the compiled entry
    point found once (the PX4-style autopilot calls this every sensor frame)."""

    def __init__(self):
        self.s = np.zeros(N_FILTER)
        self._in = np.zeros((4, 3))    # gyro, acc, mag, a_ned
        self._update = entry(update_into, self.s, self._in[0], self._in[1], self._in[2], True,
                             self._in[3], 0.001, 1.0, 0.0, key=Filter)

    def update(self, gyro, acc, mag, a_ned, dt: float, tau_s: float,
               declination: float) -> FilterState:
        """One frame; ``mag`` None: no heading correction this frame."""
        i = self._in
        i[0], i[1], i[3] = gyro, acc, a_ned
        if mag is not None:
            i[2] = mag
        self._update(self.s, i[0], i[1], i[2], mag is not None, i[3], float(dt), float(tau_s),
                     float(declination))
        return self.state

    @property
    def state(self) -> FilterState:
        r, p, y, st, hd = self.s.tolist()
        return FilterState(r, p, y, st != 0.0, hd != 0.0)


def update(s: FilterState, gyro, acc, mag, a_ned, dt: float, tau_s: float,
           declination: float) -> FilterState:
    """One frame from the named-tuple state (a new state). ``mag`` None: no heading correction
    this frame."""
    arr = np.array([s.roll, s.pitch, s.yaw, 1.0 if s.started else 0.0,
                    1.0 if s.headed else 0.0])
    v = np.zeros((4, 3))
    v[0], v[1], v[3] = gyro, acc, a_ned
    if mag is not None:
        v[2] = mag
    update_into(arr, v[0], v[1], v[2], mag is not None, v[3], float(dt), float(tau_s),
                float(declination))
    r, p, y, st, hd = arr.tolist()
    return FilterState(r, p, y, st != 0.0, hd != 0.0)
