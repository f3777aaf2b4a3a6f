"""The pure flight core against math: mixer, integrator, faults, wire model, determinism."""
import math
import struct

import numpy as np
import pytest

from quadftc_sitl.core import wire
from quadftc_sitl.core.faults import Disturbance, FaultEvent, FaultSchedule, FaultValueError
from quadftc_sitl.core.faults_jit import FaultState
from quadftc_sitl.core.plant import Plant
from quadftc_sitl.core.vehicle import Mixer


# -- mixer (Eq. 7) ------------------------------------------------------------------------------
def test_mixer_round_trip(vehicle):
    mx = Mixer(vehicle)
    rng = np.random.default_rng(1)
    for _ in range(200):
        u = tuple(rng.uniform(0, 1200, 4))
        back = mx.inverse(mx.forward(u))
        assert np.allclose(back, u, rtol=0, atol=1e-9)
    w = (17.0, 0.3, -0.2, 0.05)
    assert np.allclose(mx.forward(mx.inverse(w)), w, atol=1e-12)


def test_mixer_follows_geometry(vehicle):
    """Hover needs u = m g / (4 K_th) on every motor; raising the left pair rolls right side down
    (positive φ about x forward in FLU); raising the rear pair pitches nose down (positive θ);
    the clockwise pair (M1, M3) yaws the body counter-clockwise (positive ψ)."""
    mx = Mixer(vehicle)
    h = vehicle.hover_u
    assert h == pytest.approx(500.6, abs=0.1)
    ut, r, p, y = mx.forward((h, h, h, h))
    assert ut == pytest.approx(vehicle.mass_kg * vehicle.gravity_m_s2)
    assert abs(r) < 1e-12 and abs(p) < 1e-12 and abs(y) < 1e-12
    L, kth, kd = vehicle.arm_length_m, vehicle.thrust_coefficient, vehicle.drag_coefficient
    assert mx.forward((0, 1, 1, 0))[1] == pytest.approx(2 * L * kth)     # M2, M3 on the left
    assert mx.forward((0, 0, 1, 1))[2] == pytest.approx(2 * L * kth)     # M3, M4 at the rear
    assert mx.forward((1, 0, 1, 0))[3] == pytest.approx(2 * kd)          # M1, M3 clockwise


def test_saturation(vehicle):
    mx = Mixer(vehicle)
    assert mx.saturate((-5, 0, 600, 5000)) == (0.0, 0, 600, 1200.0)


# -- integrator (Eq. 8): RK4 vs DOP853 on all 12 states, against an independent formulation of
# Eq. 8, lives in tests/test_model_by_hand.py with the hand-worked cases of the derivative.


# -- faults ---------------------------------------------------------------------------------
def test_fault_state_and_schedule():
    st = FaultState()
    st.set(4, 0.2)
    st.set(3, 0.25)
    assert st.apply((100, 100, 100, 100)) == [100, 100, 75, 80]
    st.clear(0)
    assert st.snapshot() == (0, 0, 0, 0)
    st.set(0, 1.0)
    assert st.apply((5, 5, 5, 5)) == [0, 0, 0, 0]
    sch = FaultSchedule((FaultEvent(62, 4, 0.4), FaultEvent(22, 4, 0.4), FaultEvent(42, 4, 0.0),
                         FaultEvent(82, 4, 0.0)))
    assert [e.t_s for e in sch.events] == [22, 42, 62, 82]
    assert sch.losses_at(21.999) == (0, 0, 0, 0)
    assert sch.losses_at(22.0) == (0, 0, 0, 0.4)
    assert sch.losses_at(50) == (0, 0, 0, 0)
    assert sch.losses_at(70) == (0, 0, 0, 0.4)
    assert sch.onsets() == [22, 42, 62, 82]


@pytest.mark.parametrize("motor,loss", [(5, 0.1), (-1, 0.1), (1, 1.5), (1, -0.1),
                                        (1, float("nan")), (1, float("inf")), (True, 0.1)])
def test_fault_refused(motor, loss):
    st = FaultState()
    with pytest.raises(FaultValueError):
        st.set(motor, loss)
    assert st.snapshot() == (0, 0, 0, 0)


def test_fault_applied_in_plant_on_time(vehicle):
    """A 100 % loss of M1 at hover rolls and pitches the vehicle; healthy it stays put."""
    pl = Plant(vehicle, 0.001, altitude_m=10)
    h = vehicle.hover_u
    for _ in range(200):
        pl.step((h, h, h, h))
    assert max(abs(v) for v in pl.state[3:6]) < 1e-9
    pl.faults.set(1, 1.0)
    for _ in range(200):
        pl.step((h, h, h, h))
    assert abs(pl.state[3]) > 1e-3 and abs(pl.state[4]) > 1e-3


def test_disturbance():
    d = Disturbance(offset_rad_s2=(0.1, 0.1, 0.1))
    assert d.zeta(5.0) == (0, 0, 0, 0.1, 0.1, 0.1)
    d = Disturbance(amplitude_rad_s2=(1, 0, 0), frequency_hz=1.0)
    assert d.zeta(0.25)[3] == pytest.approx(1.0)


# -- the plant never takes a non-finite command -------------------------------------------------
@pytest.mark.parametrize("bad", [(float("nan"), 1, 1, 1), (1, float("inf"), 1, 1),
                                 (1, 1, -float("inf"), 1), None, (1, 2, 3)])
def test_plant_refuses_non_finite(vehicle, bad):
    pl = Plant(vehicle, 0.001, altitude_m=10)
    good = (500.0, 501.0, 502.0, 503.0)
    pl.step(good)
    assert pl.accept(bad) is False
    pl.step()
    assert pl.rejected_commands == 1
    assert pl.applied_u == good
    assert all(math.isfinite(v) for v in pl.state)


# -- wire model -----------------------------------------------------------------------------------
def test_wire_state_round_trip():
    s = [1.0, -2.0, 10.0, 0.2, -0.15, 0.3, 0.5, -0.4, 0.1, 0.05, -0.02, 0.01]
    h = wire.encode_state(123456, s)
    # every float is already float32: packing again changes nothing
    q = h.attitude_quaternion
    assert struct.unpack("<4f", struct.pack("<4f", *q)) == q
    o = wire.decode_state(h)
    assert np.allclose(o.attitude, s[3:6], atol=1e-6)
    assert np.allclose(o.rates, s[9:12], atol=1e-6)
    assert o.altitude_m == pytest.approx(10.0, abs=1e-3)
    assert o.climb_m_s == pytest.approx(0.1, abs=0.01)
    assert o.t_s == pytest.approx(0.123456)


def test_wire_frames_ned():
    """Paper frame (z up, FLU) to NED/FRD: roll kept, pitch and yaw negated."""
    h = wire.encode_state(0, [0, 0, 0, 0.0, 0.1, 0.0] + [0] * 6)
    roll, pitch, yaw = wire.quaternion_to_euler(h.attitude_quaternion)
    assert pitch == pytest.approx(-0.1, abs=1e-7)
    h = wire.encode_state(0, [0, 0, 0, 0.0, 0.0, 0.3] + [0] * 6)
    assert wire.quaternion_to_euler(h.attitude_quaternion)[2] == pytest.approx(-0.3, abs=1e-7)


def test_wire_motors(vehicle):
    c = wire.encode_motors((0, 600, 1200, 5000), 0, 1200)
    assert c[:4] == (0.0, 0.5, 1.0, 1.0) and len(c) == 16
    assert wire.decode_motors(c, 0, 1200)[:3] == (0.0, 600.0, 1200.0)
    assert wire.decode_motors([float("nan"), 0, 0, 0], 0, 1200) is None
    assert wire.decode_motors([1.5, 0, 0, 0], 0, 1200) is None
    assert wire.decode_motors([0, 0, 0, -0.01], 0, 1200) is None
