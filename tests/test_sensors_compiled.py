"""The sensor model (core/sensors.py) and the complementary filter (controllers/estimator.py)
as compiled per-step code: against the same source run as plain Python (NUMBA_DISABLE_JIT=1,
another process), against values worked by hand, and the shells against the per-flight paths
the PX4 link and autopilot call."""
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

from quadftc_sitl.controllers import estimator as est
from quadftc_sitl.core import sensors as sn

REPO = Path(__file__).resolve().parents[1]
MODEL = sn.SensorModel(accel_noise_density=0.004, accel_bias_m_s2=(0.01, -0.02, 0.03),
                       gyro_noise_density=0.0003, gyro_bias_rad_s=(0.001, 0.0, -0.002),
                       mag_noise_gauss=0.002, baro_noise_hpa=0.02, gps_pos_noise_m=0.3,
                       gps_vel_noise_m_s=0.05)

RUN = r"""
import json, sys
import numpy as np
sys.path.insert(0, sys.argv[1])
import test_sensors_compiled as t
print(json.dumps(t.trace()))
"""


def trace(n=400):
    """A seeded sequence of states, sensor frames and filter updates (JSON-able)."""
    rng = np.random.default_rng(7)
    sf = sn.SensorFrames(MODEL, 0.001)
    f = est.Filter()
    out = []
    for k in range(n):
        t = k * 0.001
        x = np.array([0.1 * t, -0.2 * t, 5 + t, 0.2 * math.sin(3 * t), -0.1 * math.cos(2 * t),
                      0.5 * t, 0.1, -0.2, 1.0, 0.6 * math.cos(3 * t), 0.2 * math.sin(2 * t),
                      0.5], dtype=np.float64)
        imu = sf.imu_frame(x, 17.4, 1.776, (0.01, 0.01, 0.01), rng.standard_normal(10))
        gps = sf.gps_frame(x, rng.standard_normal(6))
        st = f.update(imu.gyro, imu.acc, imu.mag if k % 3 else None, (0.0, 0.1, -0.05), 0.001,
                      5.0, 0.05)
        out.append([*imu.acc, *imu.gyro, *imu.mag, imu.abs_pressure_hpa, imu.pressure_alt_m,
                    imu.temperature_c, *gps, st.roll, st.pitch, st.yaw])
    return out


def test_compiled_equals_plain_python():
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    r = subprocess.run([sys.executable, "-c", RUN, str(REPO / "tests")], env=env,
                       capture_output=True, text=True, timeout=120, cwd=REPO)
    assert r.returncode == 0, r.stderr
    plain = np.array(json.loads(r.stdout.strip().splitlines()[-1]))
    comp = np.array(trace())
    assert plain.shape == comp.shape
    # floats within rounding of the interpreter's math calls; GPS integers exactly
    np.testing.assert_allclose(comp[:, :12], plain[:, :12], rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(comp[:, 12:20], plain[:, 12:20])
    np.testing.assert_allclose(comp[:, 20:], plain[:, 20:], rtol=0, atol=1e-9)
    assert np.ptp(comp[:, 20]) > 0.01     # the filter did track something


def test_shells_equal_the_per_flight_paths():
    """sn.imu_sample / gps_fix / est.update (named tuples) and SensorFrames / Filter (arrays)
    are the same functions."""
    x = np.array([1.0, 2.0, 3.0, 0.1, -0.2, 0.3, 1.0, -1.0, 0.5, 0.2, 0.1, -0.3])
    n10, n6 = np.linspace(-1, 1, 10), np.linspace(-2, 2, 6)
    sf = sn.SensorFrames(MODEL, 0.001)
    a = sf.imu_frame(x, 20.0, 1.5, (0.1, 0.2, 0.3), n10)
    acc = sn.specific_force_frd(x, 20.0, 1.5, (0.1, 0.2, 0.3))
    assert sn.imu_sample(x, acc, MODEL, n10) == a
    assert sn.gps_fix(x, MODEL, n6) == sf.gps_frame(x, n6)
    f, s = est.Filter(), est.FilterState()
    for k in range(50):
        mag = a.mag if k % 2 else None
        s = est.update(s, a.gyro, a.acc, mag, (0.1, 0.0, 0.0), 0.001, 5.0, 0.0)
        assert f.update(a.gyro, a.acc, mag, (0.1, 0.0, 0.0), 0.001, 5.0, 0.0) == s


def test_by_hand_level_hover_and_rest():
    """Level at hover, no noise: the accelerometer reads -g along body z (FRD), the gyro the
    body rates with FRD's signs, the magnetometer the NED field; a level filter stays level."""
    g = 9.81
    x = np.zeros(12)
    x[9:12] = (0.1, 0.2, 0.3)
    acc = sn.specific_force_frd(x, 1.776 * g, 1.776, (0.0, 0.0, 0.0))
    assert np.allclose(acc, (0.0, 0.0, -g), atol=1e-12)
    imu = sn.imu_sample(x, acc, sn.SensorModel(), np.zeros(10))
    assert np.allclose(imu.gyro, (0.1, -0.2, -0.3), atol=1e-15)
    assert np.allclose(imu.mag, sn.SensorModel().mag_field_ned_gauss, atol=1e-15)
    # ISA at 488 m: 1013.25 (1 - 0.0065 * 488 / 288.15)^5.25588 hPa
    assert math.isclose(imu.abs_pressure_hpa, 1013.25 * (1 - 0.0065 * 488 / 288.15) ** 5.25588,
                        rel_tol=1e-12)
    assert math.isclose(imu.pressure_alt_m, 488.0, abs_tol=1e-9)
    s = est.update(est.FilterState(), (0, 0, 0), imu.acc, imu.mag, (0, 0, 0), 0.001, 5, 0.0)
    assert s.started and max(abs(s.roll), abs(s.pitch), abs(s.yaw)) < 1e-12
    # 30° right-side-down roll from the accelerometer alone: roll = atan2(g_y, g_z)
    r = math.radians(30)
    s = est.update(est.FilterState(), (0, 0, 0), (0.0, -g * math.sin(r), -g * math.cos(r)),
                   None, (0, 0, 0), 0.001, 5, 0.0)
    assert math.isclose(s.roll, r, abs_tol=1e-12) and abs(s.pitch) < 1e-12 and s.yaw == 0.0
