"""The PX4-style autopilot's fused climb rate (controllers/estimator.py ClimbFilter, ``controller
--px4 --climb-source fused``): the accelerometer's vertical specific force integrated at the
sensor rate, pulled toward the GPS climb rate at each fix. Checked against the kinematics: a
vehicle accelerating up, level and tilted, a step in thrust seen at once (where the GPS alone
is held until its next fix), an accelerometer bias held to bias x tau by the fixes."""
import math

import numpy as np

from quadftc_sitl.controllers.estimator import ClimbFilter

G = 9.81
DT = 0.004            # PX4's 250 Hz
FIX_EVERY = 25        # GPS at 10 Hz


def fly(accel_up, seconds, roll=0.0, pitch=0.0, bias=0.0, v0=0.0, tau_s=0.5):
    """Climb-rate estimates over ``seconds`` of a vehicle whose true vertical acceleration is
    ``accel_up(t)`` (m/s²), attitude fixed (the filter's own angles: NED/FRD), the GPS exact at
    10 Hz; returns (t, truth, estimate)."""
    f = ClimbFilter(tau_s)
    n = int(round(seconds / DT))
    t = np.arange(n) * DT
    truth = np.zeros(n)
    est = np.zeros(n)
    v = v0
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    for k in range(n):
        a = accel_up(t[k])
        # the specific force the accelerometer reads: f_down = a_down - g = -a - g, along the
        # body axes (FRD) of a body at (roll, pitch): f_body = R_nbᵀ (0, 0, f_down) + bias on z
        f_down = -a - G
        acc = (-sp * f_down, sr * cp * f_down, cr * cp * f_down + bias)
        fix = (t[k], v) if k % FIX_EVERY == 0 else None
        est[k] = f.update(acc, roll, pitch, G, DT, fix)
        v += a * DT
        truth[k] = v   # the frame's sample integrated over its dt: the climb at its end
    return t, truth, est


def test_hover_is_zero_and_a_constant_climb_is_followed():
    _, truth, est = fly(lambda t: 0.0, 2.0, v0=1.5)
    assert np.abs(est - truth).max() < 1e-9
    _, truth, est = fly(lambda t: 0.8, 3.0)
    assert np.abs(est - truth).max() < 0.8 * DT + 1e-9   # one step of integration


def test_tilted_body_reads_the_vertical_through_its_attitude():
    _, truth, est = fly(lambda t: 1.0 if t > 0.5 else 0.0, 2.0, roll=0.4, pitch=-0.3)
    assert np.abs(est - truth).max() < 1.0 * DT + 1e-9


def test_a_thrust_step_is_seen_at_once_the_gps_alone_a_fix_later():
    """A complete motor loss at hover: the vehicle starts falling at 2.5 m/s² at t = 1.01 s,
    between two GPS fixes. 20 ms later the fused climb rate reads the fall within 5 %;
    the GPS still says 0 until its fix at 1.1 s."""
    t, truth, est = fly(lambda t: -2.5 if t >= 1.01 else 0.0, 1.2)
    k = int(round(1.03 / DT))
    assert truth[k] < -0.04 and abs(est[k] - truth[k]) < 0.05 * abs(truth[k]) + 1e-9
    held = truth[int(round(1.0 / DT)) - 1]   # what the last fix before (t = 1.0 s) said
    assert held == 0.0


def test_an_accelerometer_bias_stays_bounded_by_the_fixes():
    bias = 0.2   # m/s² along body z
    _, truth, est = fly(lambda t: 0.0, 20.0, bias=bias)
    err = np.abs(est - truth)
    assert err[-500:].max() < bias * 0.5 * 1.5   # about bias x tau, never a drift
    assert err[-500:].max() > 0.01               # the bias is there: the filter is not exact
