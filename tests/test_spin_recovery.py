"""The complete loss of one rotor at hover on the PX4 spin prototype's vehicle (rigid body,
rotor lag 50 ms, gyro noise), with the FDI and the degraded-mode supervisor (controllers/spin.py):
it keeps flying and loses less than 2 m (the prototype: 4.2 m with 0.1 s detection), settles on
the relaxed hover the analysis computes, hands back when the motor returns; without the
supervisor the same flight is lost."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from quadftc_sitl.analysis.fdi_flight import GYRO_SIGMA_RAD_S, fly_fdi
from quadftc_sitl.core.feasibility import relaxed_hover
from quadftc_sitl.core.faults import FaultEvent, FaultSchedule
from quadftc_sitl.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]
HOVER = load_scenario(ROOT / "scenarios" / "motor_loss_hover.toml")
LAW, PRESET = "nn_anftsmc", "paper"


def _flight(events, duration, supervise=True, seed=0):
    sc = dataclasses.replace(HOVER, duration_s=duration, faults=FaultSchedule(tuple(events)))
    return sc, fly_fdi(sc, LAW, PRESET, gyro_noise_rad_s=GYRO_SIGMA_RAD_S, seed=seed,
                       supervise=supervise)


def test_complete_loss_kept_within_2_m_on_the_relaxed_hover():
    sc, f = _flight([FaultEvent(1.0, 3, 1.0)], 7.0, seed=3)
    assert f.steps == sc.steps and np.isfinite(f.altitude).all()
    t, motor, _onset = f.first_detection()
    assert motor == 3 and t - 1.0 <= 0.1
    lost = f.altitude[1000] - f.altitude[1000:].min()
    assert 0.5 < lost <= 2.0
    last = f.t >= 5.0
    assert np.abs(f.altitude[last] - 10.0).max() < 0.5
    tilt = np.arccos(np.cos(f.attitude[last, 0]) * np.cos(f.attitude[last, 1]))
    assert np.degrees(tilt).max() < 20.0
    # the motors settle where the analysis puts the relaxed hover (share 0.5, the law's): within
    # 0.05 of the neighbours' and the opposite motor's commands, spinning up towards its rate
    eq = relaxed_hover(sc.vehicle, 3, 1.0, 0.5)
    u_end = f.motors[-500:].mean(axis=0)
    live = [0, 1, 3]
    assert np.abs(u_end[live] - np.array(eq.u)[live]).max() < 0.05
    spin = np.linalg.norm(f.rates[-500:], axis=1).mean()
    assert 0.8 * eq.spin_rate_rad_s < spin < 1.05 * eq.spin_rate_rad_s
    assert (f.mode[1200:] == 2).all()


def test_without_the_supervisor_it_is_lost():
    _sc, f = _flight([FaultEvent(1.0, 3, 1.0)], 3.0, supervise=False, seed=3)
    n = f.steps
    tilt = np.degrees(np.arccos(np.clip(np.cos(f.attitude[:n, 0]) * np.cos(f.attitude[:n, 1]),
                                        -1, 1)))
    assert f.first_detection() is not None          # the FDI sees it, nobody acts
    assert tilt.max() > 90.0 or f.altitude[:n].min() < 5.0


def test_intermittent_loss_handed_back_to_the_nominal_law():
    _sc, f = _flight([FaultEvent(1.0, 2, 1.0), FaultEvent(4.0, 2, 0.0)], 10.0, seed=2)
    kinds = [e[1] for e in f.events]
    assert kinds == [2, -2]
    cleared = f.events[1][0]
    assert 4.0 < cleared < 5.5
    after = f.t > cleared + 0.01
    # the de-spin first (mode 3), then the nominal law alone, never the relaxed hover again
    modes = f.mode[after]
    assert modes[0] == 3 and modes[-1] == 0
    assert set(np.unique(modes)) == {0, 3} and (np.diff(modes) <= 0).all()
    assert abs(f.rates[np.argmax(after), 2]) > 15.0   # spinning at the hand-back
    # the error is the flight controller's, against the yaw reference handed back (the
    # heading the spin left, de-spun at a bounded rate): the vehicle tracks it on every axis
    assert np.abs(f.error[after]).max() < 0.2
    last = f.t >= 9.5
    assert np.abs(f.rates[last, 2]).max() < 0.5       # de-spun
    assert np.abs(f.altitude[after] - 10.0).max() < 0.5


def test_without_a_controller_the_yaw_reference_is_not_touched():
    """The hand-back's reference reset needs the flight controller; a Supervisor without one
    (the old interface) hands back to the scenario's reference, as before."""
    from quadftc_sitl.controllers.spin import Supervisor
    sup = Supervisor(HOVER.vehicle, HOVER.dt_s)
    sup.spin = object()          # as if in the relaxed hover: the clear must not raise
    u, ev = sup.step(0.0, [0.41] * 4, (0.0, 0.0, 20.0), (0.0, 0.0, 1.0), 10.0, 0.0, 10.0,
                     (9.8, 0.0, 0.0, 0.0))
    assert u is None and ev == 0 and sup.mode == 0 and sup.despin is None


def test_yaw_handback_starts_at_the_vehicle_and_stops_at_the_bounded_rate():
    from quadftc_sitl.controllers.spin import YawHandback
    # heading 3 turns and 1 rad away from a reference at 0.2 rad moving at 0.1 rad/s
    hb = YawHandback(2.0, 6 * np.pi + 1.2, 20.0, 0.2, 0.1, 5.0)
    d, dd, ddd = hb(2.0)
    assert np.isclose(np.angle(np.exp(1j * (0.2 + d))), np.angle(np.exp(1j * 1.2)))
    assert np.isclose(dd, 19.9) and np.isclose(ddd, -5.0)
    assert np.isclose(hb.t_stop, 19.9 / 5.0)
    t_end = 2.0 + hb.t_stop
    # continuous where the de-spin ends, then the heading held (rate and acceleration zero)
    before, after = hb(t_end - 1e-6), hb(t_end + 1.0)
    assert abs(before[0] - after[0]) < 1e-4 and after[1:] == (0.0, 0.0)
    assert np.isclose(after[0] - d, 19.9 ** 2 / (2 * 5.0))
    # the rate is the time derivative of the offset
    t = np.linspace(2.0, t_end, 200)
    x = np.array([hb(ti)[0] for ti in t])
    v = np.array([hb(ti)[1] for ti in t])
    assert np.allclose(np.gradient(x, t)[1:-1], v[1:-1], atol=0.05)
    # spinning the other way: decelerates the other way
    neg = YawHandback(0.0, 0.0, -10.0, 0.0, 0.0, 4.0)
    assert neg(0.0)[2] == 4.0 and neg(10.0)[1] == 0.0


def test_flight_controller_judges_against_the_shifted_yaw_reference():
    from quadftc_sitl.core.wire import O_PSI
    from quadftc_sitl.sim import build_controller
    fc = build_controller(HOVER, LAW, PRESET)
    fc.obs[:] = 0.0
    fc.obs[O_PSI] = 2.5
    fc.update_array()
    assert np.isclose(fc.last.error[2], 2.5)
    fc.yaw_shift = lambda t: (2.4, 0.3, -0.1)
    fc.update_array()
    assert np.isclose(fc.last.reference[2], 2.4) and np.isclose(fc.last.error[2], 0.1)
    fc.reset()
    assert fc.yaw_shift is None


def test_yaw_is_given_up_first_when_the_de_spin_saturates():
    from quadftc_sitl.controllers.spin import reallocate
    v = HOVER.vehicle
    a = v.mixer_matrix()
    w = np.array([v.mass_kg * v.gravity_m_s2, 0.05, -0.03, 0.0])
    # within range: the exact solution, with or without the priority
    u = reallocate(v, w + [0, 0, 0, 0.02], 2, 0.3, yaw_last=True)
    assert np.allclose(u, reallocate(v, w + [0, 0, 0, 0.02], 2, 0.3))
    assert np.allclose(a @ (u * [1, 0.7, 1, 1]), w + [0, 0, 0, 0.02])
    # a yaw torque past what the motors can make: thrust, roll and pitch kept exactly, the
    # yaw reduced to what fits, in the asked direction; plain clipping breaks thrust or roll
    big = w + [0, 0, 0, 1.0]
    u = reallocate(v, big, 2, 0.3, yaw_last=True)
    made = a @ (u * [1, 0.7, 1, 1])
    assert np.allclose(made[:3], w[:3]) and 0.0 < made[3] < 1.0
    assert ((u >= v.u_min - 1e-12) & (u <= v.u_max + 1e-12)).all()
    clipped = a @ (reallocate(v, big, 2, 0.3) * [1, 0.7, 1, 1])
    assert not np.allclose(clipped[:3], w[:3], atol=1e-3)


def test_torque_first_allocation_keeps_roll_and_pitch_and_gives_thrust_way():
    from quadftc_sitl.controllers.spin import SpinHover
    v = HOVER.vehicle
    law = SpinHover(v, 1, torque_first=True)
    w = v.mass_kg * v.gravity_m_s2
    # within range: the exact solution
    u = law.allocate(1.2 * w, 0.05, -0.02)
    assert np.allclose(law.A3 @ u, [1.2 * w, 0.05, -0.02])
    # twice the weight with a roll torque: exact torques, the thrust lowered to what fits
    u = law.allocate(2.0 * w, 0.3, 0.0)
    made = law.A3 @ u
    assert np.allclose(made[1:], [0.3, 0.0]) and w <= made[0] < 2.0 * w
    assert (u >= v.u_min - 1e-9).all() and (u <= v.u_max + 1e-9).all()
    assert np.isclose(u.max(), v.u_max) or np.isclose(u.min(), v.u_min)
    # torques no thrust makes room for: the exact solution (the caller clips it)
    u = law.allocate(w, 50.0, 0.0)
    assert np.allclose(law.A3 @ u, [w, 50.0, 0.0])
