"""The rotors' optional first-order lag (core/plant.py, ``[rotor] time_constant_s``).

Expected values are the textbook solution of τ ṙ = u - r from r(0) = 0 with u held: r(t) =
u (1 - e^(-t/τ)), and its mean over [t0, t1] = u (1 - τ (e^(-t0/τ) - e^(-t1/τ)) / (t1 - t0)),
written out here, not taken from the code under test. τ = 0 must leave the plant exactly as it
was (the paper's vehicle has no lag): checked against saturate, loss, Eq. 7 and RK4 composed by
hand from the core's public pieces.
"""
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from quadftc_sitl.config import ConfigError
from quadftc_sitl.controllers.closedloop import flight_arrays
from quadftc_sitl.core.dynamics import PlantParams, rk4_step
from quadftc_sitl.core.plant import Plant, RotorLag, rotor_lag_into
from quadftc_sitl.scenario import DEFAULT_SCENARIO, load_scenario
from quadftc_sitl import sim
from quadftc_sitl.vehicle_file import DEFAULT_VEHICLE, load_vehicle

REPO = Path(__file__).resolve().parents[1]
SIH = REPO / "vehicles" / "px4_sih_quadx.toml"
DT = 0.001
TAU = 0.05


def test_one_rotor_step_response_by_hand():
    """Each rotor from rest, a step command: after k steps r = u (1 - e^(-k dt/τ)); what the
    body sees during step k is the mean of that curve over the step."""
    lag = RotorLag.of(TAU, DT)
    u = np.array([1.0, 0.5, 0.0, 0.25])
    r = np.zeros(4)
    out = np.empty(4)
    for k in range(200):
        rotor_lag_into(lag, u, r, out)
        t0, t1 = k * DT, (k + 1) * DT
        mean = 1.0 - TAU * (math.exp(-t0 / TAU) - math.exp(-t1 / TAU)) / DT
        np.testing.assert_allclose(out, u * mean, rtol=0, atol=1e-12)
        np.testing.assert_allclose(r, u * (1.0 - math.exp(-t1 / TAU)), rtol=0, atol=1e-12)
    # at t = τ (50 steps) 63.2 %, at 4τ (200 steps) 98.2 %
    assert abs(r[0] - (1 - math.exp(-4.0))) < 1e-12


def test_plant_rotor_lag_through_plant_step():
    """Through Plant.step on PX4's SIH airframe on Eq. 8 (u = c in [0, 1]), τ = 50 ms: one rotor
    commanded from 0 to 1 follows 1 - e^(-t/τ); a loss of effectiveness scales what it makes."""
    v = replace(load_vehicle(SIH), rotor_time_constant_s=TAU, plant_model="paper")  # Eq. 8's lag
    p = Plant(v, DT)
    p.arrays.rotor[:] = 0.0
    p.faults.set(2, 0.5)           # motor 2 keeps half its effectiveness
    for k in range(1, 101):
        p.step([1.0, 1.0, 0.0, 0.0])
        expect = 1.0 - math.exp(-k * DT / TAU)
        assert abs(p.arrays.rotor[0] - expect) < 1e-12
        assert abs(p.arrays.rotor[1] - expect) < 1e-12      # the lag is before the loss
        assert p.arrays.rotor[2] == 0.0 and p.arrays.rotor[3] == 0.0
    prev = 1.0 - math.exp(-99 * DT / TAU)
    mean = 1.0 - TAU * (math.exp(-99 * DT / TAU) - math.exp(-100 * DT / TAU)) / DT
    assert prev < mean < p.arrays.rotor[0]
    assert abs(p.applied_u[0] - mean) < 1e-12
    assert abs(p.applied_u[1] - 0.5 * mean) < 1e-12


def test_saturation_comes_before_the_lag():
    v = replace(load_vehicle(SIH), rotor_time_constant_s=TAU, plant_model="paper")  # Eq. 8's lag
    p = Plant(v, DT)
    for _ in range(2000):
        p.step([5.0, -3.0, 0.5, 0.5])
    np.testing.assert_allclose(p.arrays.rotor, [1.0, 0.0, 0.5, 0.5], atol=1e-15)


def test_tau_zero_is_the_plant_without_lag_bit_for_bit():
    """τ = 0 (the paper's vehicle, the default): each step is saturate, loss, Eq. 7, RK4 with
    nothing between: what the rotors make is the saturated command to the bit; the state agrees
    with numpy's mixing to rounding (numpy sums A u in another order)."""
    v = load_vehicle(DEFAULT_VEHICLE)
    assert v.rotor_time_constant_s == 0.0
    p = Plant(v, DT)
    p.faults.set(3, 0.3)
    x = np.array(p.state)
    a = p.mixer.A
    params = PlantParams.from_vehicle(v)
    rng = np.random.default_rng(1)
    for _ in range(300):
        u = rng.uniform(-100.0, 1300.0, 4)
        p.step(u.tolist())
        applied = np.clip(u, v.u_min, v.u_max) * (1.0 - p.faults.loss)
        x = rk4_step(x, a @ applied, np.zeros(6), params, DT)
        assert np.array_equal(np.array(p.applied_u), applied)
    np.testing.assert_allclose(np.array(p.state), x, rtol=1e-13, atol=1e-13)


def test_vehicle_file_time_constant(tmp_path):
    text = SIH.read_text()
    assert load_vehicle(SIH).rotor_time_constant_s == 0.05           # SIH_T_TAU, as published
    assert load_vehicle(SIH).lag_lead_ratio == 0.1
    f = tmp_path / "v.toml"
    f.write_text(text.replace("time_constant_s = 0.05 ", "time_constant_s = 0.0 "))
    assert load_vehicle(f).rotor_time_constant_s == 0.0
    for bad in ("-0.01", "nan", '"fast"'):
        f.write_text(text.replace("time_constant_s = 0.05 ", f"time_constant_s = {bad} "))
        with pytest.raises(ConfigError, match="time_constant_s"):
            load_vehicle(f)
    for bad in ("0", "1.5", "nan"):
        f.write_text(text.replace("lag_lead_ratio = 0.1 ", f"lag_lead_ratio = {bad} "))
        with pytest.raises(ConfigError, match="lag_lead_ratio"):
            load_vehicle(f)


@pytest.mark.parametrize("law", ["nn_anftsmc", "smc"])
def test_lagged_flight_compiled_loop_equals_the_link_steps(law):
    """With a lag, the whole-flight compiled loop (simulate) and the per-step functions the two
    SITL processes call (sim.vehicle_observation / controller_step / vehicle_step, here in one
    process) fly the same flight to the bit; and the lag does change the flight."""
    sc = load_scenario(DEFAULT_SCENARIO)
    lagged = replace(sc, vehicle=replace(sc.vehicle, rotor_time_constant_s=0.02))
    n = 800
    log = sim.simulate(lagged, law, steps=n)
    fc = sim.assemble_controller(lagged, law, "tuned")
    plant = sim.assemble_plant(lagged)
    out = flight_arrays(n, len(fc.law.INTERNALS))
    assert sim._python_loop(lagged, fc, plant, n, out, None) == n
    assert np.array_equal(log.attitude, out.attitude[:n])
    assert np.array_equal(log.motors, out.motors[:n])
    plain = sim.simulate(sc, law, steps=n)
    assert np.max(np.abs(plain.attitude - log.attitude)) > 1e-6
