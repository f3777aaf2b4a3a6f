"""``quadftc controller --px4`` trusts only what a frame says it carries.

The test is the simulator: a TCP server on 127.0.0.1 speaking PX4's simulator protocol, sending
only what each case needs (HIL_SENSOR with the ``fields_updated`` bits of the sensors it has,
the other fields 0; HIL_GPS; HIL_STATE_QUATERNION), and reading what the autopilot answers.
What the law saw is read back from its commands: the motor commands through the vehicle's
mixer give thrust and the three torques (paper frame), so a wrong altitude shows in the
thrust, a wrong heading or rate in a torque.

Bits (MAVLink HIL_SENSOR_UPDATED_FLAGS, PX4's ``SensorSource``): accelerometer 0-2, gyro 3-5,
magnetometer 6-8, abs_pressure 9, pressure_alt 11, temperature 12.
"""
from __future__ import annotations

import math
import socket
import subprocess
import time

import pytest
from pymavlink.dialects.v20 import common as M

from quadftc_sitl.core import sensors as sn
from quadftc_sitl.core import wire
from quadftc_sitl.core.vehicle import Mixer
from quadftc_sitl.vehicle_file import DEFAULT_VEHICLE
from quadftc_sitl.vehicle_file import load_vehicle

from _sitl import CLI

G = 9.80665
RATE_HZ = 250.0
DT_US = 4000
HOME_ALT = 498.0            # m MSL: 488 m home + 10 m (the scenario's start altitude)
FIELD = (0.21, 0.0, 0.43)   # the paper vehicle's field (gauss NED), no declination
ACC_GYRO = sn.ACCEL_BITS | sn.GYRO_BITS
PRESS_ALT = (1 << 11) | (1 << 12)
ABS_PRESS = (1 << 9) | (1 << 12)
VEHICLE = load_vehicle(DEFAULT_VEHICLE)
MIXER = Mixer(VEHICLE)

SCENARIO = """
name = "standin"
duration_s = 10.0
dt_s = 0.001
vehicle = "{vehicle}"
[reference]
altitude_m = 10.0
"""


def wrench(controls):
    """(thrust, tau_roll, tau_pitch, tau_yaw), paper frame, of HIL_ACTUATOR_CONTROLS."""
    u = wire.decode_motors(controls, VEHICLE.u_min, VEHICLE.u_max)
    return MIXER.forward(u)


def mag_body(yaw_ned):
    """The field in the body of a level vehicle heading ``yaw_ned`` (FRD)."""
    n, e, d = FIELD
    c, s = math.cos(yaw_ned), math.sin(yaw_ned)
    return (c * n + s * e, -s * n + c * e, d)


class StandIn:
    """A PX4-style simulator on a TCP port; the autopilot process connects to it."""

    def __init__(self, tmp_path, *args, state="estimate"):
        sc = tmp_path / "standin.toml"
        sc.write_text(SCENARIO.format(vehicle=DEFAULT_VEHICLE.as_posix()))
        self.srv = socket.socket()
        self.srv.bind(("127.0.0.1", 0))
        self.srv.listen(1)
        self.srv.settimeout(60)
        port = self.srv.getsockname()[1]
        self.err_path = tmp_path / "autopilot.stderr"
        self.err = open(self.err_path, "w")
        self.p = subprocess.Popen([*CLI, "controller", "--law", "smc", "--px4",
                                   f"tcp:127.0.0.1:{port}", "--scenario", str(sc),
                                   "--rate-hz", str(RATE_HZ), "--state", state, *args],
                                  stdout=subprocess.DEVNULL, stderr=self.err)
        self.conn, _ = self.srv.accept()
        self.conn.settimeout(10)
        self.rx = M.MAVLink(None)
        self.rx.robust_parsing = True
        self.tx = M.MAVLink(None, srcSystem=1, srcComponent=51)
        self.got: list = []

    def send(self, msg) -> None:
        self.conn.sendall(msg.pack(self.tx))

    def answer(self, t_us: int):
        """Read until the HIL_ACTUATOR_CONTROLS answering the frame at ``t_us``."""
        end = time.monotonic() + 20
        while time.monotonic() < end:
            for m in self.rx.parse_buffer(self.conn.recv(4096)) or []:
                self.got.append(m)
                if m.get_type() == "HIL_ACTUATOR_CONTROLS" and m.time_usec == t_us:
                    return m
        raise AssertionError(f"no answer to the frame at {t_us} us")

    def frame(self, k, flags, gyro=(0.0, 0.0, 0.0), mag=(0.0, 0.0, 0.0), alt=HOME_ALT,
              gps_alt=None, gps_fix=3, truth=None):
        """Frame ``k``: HIL_GPS (10 Hz, if ``gps_alt``) and HIL_STATE_QUATERNION (``truth``
        = (q, rates, alt_m)) first, then HIL_SENSOR with ``flags``; returns the answer."""
        t = k * DT_US
        if gps_alt is not None and k % 25 == 0:
            self.send(M.MAVLink_hil_gps_message(
                t, gps_fix, 473977420, 85455940, int(round(gps_alt * 1000)), 30, 40, 0, 0, 0, 0,
                65535, 10, 0, 0))
        if truth is not None:
            q, rates, talt = truth
            self.send(M.MAVLink_hil_state_quaternion_message(
                t, list(q), *rates, 473977420, 85455940, int(round(talt * 1000)), 0, 0, 0, 0, 0,
                0, 0, -1000))
        p_hpa = sn.baro(alt)[0]
        b = bool(flags & (1 << 9)), bool(flags & (1 << 11))
        self.send(M.MAVLink_hil_sensor_message(
            t, 0.0, 0.0, -G, *gyro, *(mag if flags & sn.MAG_BITS else (0.0,) * 3),
            p_hpa if b[0] else 0.0, 0.0, alt if b[1] else 0.0,
            15.0 if flags & (1 << 12) else 0.0, flags, 0))
        return self.answer(t)

    def texts(self) -> str:
        return " | ".join(m.text for m in self.got if m.get_type() == "STATUSTEXT")

    def heartbeats(self):
        return [m for m in self.got if m.get_type() == "HEARTBEAT"]

    def close(self) -> str:
        self.p.terminate()
        assert self.p.wait(timeout=20) == 0
        self.conn.close()
        self.srv.close()
        self.err.close()
        return self.err_path.read_text()


@pytest.fixture
def standin(tmp_path):
    made = []

    def make(*args, **kw):
        d = tmp_path / str(len(made))
        d.mkdir()
        s = StandIn(d, *args, **kw)
        made.append(s)
        return s
    yield make
    for s in made:
        if s.p.poll() is None:
            s.p.kill()
            s.p.wait()


def _fly(s, n, **kw):
    return [s.frame(k, **kw) for k in range(n)]


def test_accel_gyro_only_refuses_to_arm_and_says_so(standin):
    """No magnetometer, barometer or altitude bits, no HIL_GPS: no altitude source. The
    autopilot says so at the first frame (STATUSTEXT and stderr) and answers every frame
    disarmed (controls 0, no SAFETY_ARMED), as PX4 does, never stepping the law."""
    s = standin()
    answers = _fly(s, 30, flags=ACC_GYRO)
    first = s.got.index(answers[0])
    said = [m for m in s.got[:first] if m.get_type() == "STATUSTEXT"]
    assert said and said[0].severity == M.MAV_SEVERITY_CRITICAL
    text = s.texts()
    assert "Preflight Fail" in text and "no altitude source" in text, text
    for a in answers:
        assert not a.mode & M.MAV_MODE_FLAG_SAFETY_ARMED and list(a.controls) == [0.0] * 16
        assert a.flags & 1                          # still lockstep: every frame answered
    assert not any(h.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED for h in s.heartbeats())
    err = s.close()
    assert "Preflight Fail" in err and "not arming" in err
    assert "30 frames, 0 law steps" in err


def test_gps_without_3d_fix_is_no_altitude_source(standin):
    s = standin()
    answers = _fly(s, 30, flags=ACC_GYRO, gps_alt=HOME_ALT, gps_fix=1)
    assert all(list(a.controls) == [0.0] * 16 for a in answers)
    assert "no HIL_GPS 3D fix" in s.texts()
    s.close()


def _thrust_after_drop(s, drop_at, **kw):
    """Fly 100 frames; the altitude source reads 2 m lower from ``drop_at`` on (alt/gps_alt/
    truth in ``kw`` as a function of k). Returns the last answer's thrust."""
    last = None
    for k in range(100):
        z = HOME_ALT - (2.0 if k >= drop_at else 0.0)
        args = {key: (f(z) if callable(f) else f) for key, f in kw.items()}
        last = s.frame(k, **args)
    return wrench(last.controls)[0]


@pytest.mark.slow   # 2-4 autopilot processes (about 10 s of a loaded machine each)
@pytest.mark.parametrize("baro", [PRESS_ALT, ABS_PRESS], ids=["pressure_alt", "abs_pressure"])
def test_barometer_alone_gives_altitude(standin, baro):
    """Accelerometer, gyro and barometer (either of its altitude fields): armed at the first
    frame; the vehicle 2 m lower by the barometer asks for more thrust than one held level."""
    hover = VEHICLE.mass_kg * VEHICLE.gravity_m_s2
    steady = standin()
    t_steady = _thrust_after_drop(steady, 10 ** 6, flags=ACC_GYRO | baro, alt=lambda z: z)
    assert not [m for m in steady.got if m.get_type() == "STATUSTEXT"]
    err = steady.close()
    assert "armed at t=0.000s" in err and "altitude from barometer" in err
    assert "heading from gyro alone" in err
    dropped = standin()
    t_drop = _thrust_after_drop(dropped, 25, flags=ACC_GYRO | baro, alt=lambda z: z)
    dropped.close()
    assert t_steady == pytest.approx(hover, rel=0.02)
    assert t_drop > 1.05 * t_steady, (t_drop, t_steady)


@pytest.mark.slow   # 2-4 autopilot processes (about 10 s of a loaded machine each)
def test_gps_alone_gives_altitude(standin):
    """Accelerometer and gyro flagged, HIL_GPS (3D fix, 10 Hz): altitude from the GPS."""
    steady = standin()
    t_steady = _thrust_after_drop(steady, 10 ** 6, flags=ACC_GYRO, gps_alt=lambda z: z)
    assert "altitude from GPS" in steady.close()
    dropped = standin()
    t_drop = _thrust_after_drop(dropped, 25, flags=ACC_GYRO, gps_alt=lambda z: z)
    dropped.close()
    assert t_drop > 1.05 * t_steady, (t_drop, t_steady)


@pytest.mark.slow   # 2-4 autopilot processes (about 10 s of a loaded machine each)
def test_heading_from_the_magnetometer_when_flagged_else_from_the_gyro_alone(standin):
    """+mag: the heading the field says (±0.5 rad) is flown back to the reference's 0 (yaw
    torque of the opposite sign each way); no magnetometer and no yaw rate: no yaw torque;
    no magnetometer and a yaw rate for 0.4 s: the gyro's integral is the heading (and nothing
    corrects it), so the yaw torque stays after the rate has stopped."""
    flags = ACC_GYRO | PRESS_ALT
    tau = {}
    for name, kw in (("mag+", dict(flags=flags | sn.MAG_BITS, mag=mag_body(0.5))),
                     ("mag-", dict(flags=flags | sn.MAG_BITS, mag=mag_body(-0.5))),
                     ("none", dict(flags=flags))):
        s = standin()
        tau[name] = wrench(_fly(s, 50, **kw)[-1].controls)[3]
        err = s.close()
        assert ("heading from magnetometer" in err) == name.startswith("mag"), err
    # NED yaw +0.5 is paper yaw -0.5: the error to the reference 0 is negative
    assert tau["mag+"] > 1e-3 and tau["mag-"] < -1e-3, tau
    assert abs(tau["none"]) < 1e-9, tau
    s = standin()
    for k in range(150):   # 0.4 s at +0.25 rad/s (NED), then still: heading +0.1 rad
        last = s.frame(k, flags=flags, gyro=(0.0, 0.0, 0.25 if k < 100 else 0.0))
    s.close()
    assert wrench(last.controls)[3] > 1e-3


@pytest.mark.slow   # 2-4 autopilot processes (about 10 s of a loaded machine each)
def test_ground_truth_garbage_rates_are_not_flown(standin):
    """A simulator that sends its ground truth with rate fields in another frame (here 50
    rad/s of garbage) and no barometer or GPS: altitude from the ground truth; body rates from
    the gyro (0: no torque), on the estimator and on the ground truth's attitude alike; with
    --state truth a rolled truth attitude is flown back (roll torque)."""
    level = (1.0, 0.0, 0.0, 0.0)
    garbage = (50.0, -50.0, 50.0)
    for state in ("estimate", "truth"):
        s = standin(state=state)
        a = _fly(s, 50, flags=ACC_GYRO, truth=(level, garbage, HOME_ALT))
        err = s.close()
        assert "altitude from ground truth" in err
        w = wrench(a[-1].controls)
        assert all(abs(x) < 1e-9 for x in w[1:]), (state, w)
        assert a[-1].mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    s = standin(state="truth")
    q = wire.euler_to_quaternion(0.2, 0.0, 0.0)   # rolled right 0.2 rad (NED)
    a = _fly(s, 20, flags=ACC_GYRO, truth=(q, garbage, HOME_ALT))
    s.close()
    w = wrench(a[-1].controls)
    assert w[1] < -1e-3 and abs(w[2]) < 1e-6, w   # paper roll +0.2: a restoring negative torque
    # altitude from the truth: 2 m lower asks for more thrust
    s = standin()
    t_drop = _thrust_after_drop(s, 25, flags=ACC_GYRO, truth=lambda z: (level, garbage, z))
    s.close()
    assert t_drop > 1.05 * VEHICLE.mass_kg * VEHICLE.gravity_m_s2


def test_a_source_that_comes_late_arms_then(standin):
    """A barometer first flagged at the fifth frame (a slower sensor): refused and said at the
    first frame, armed at the fifth (said too), the law stepped from then on."""
    s = standin()
    answers = [s.frame(k, flags=ACC_GYRO | (PRESS_ALT if k >= 4 else 0)) for k in range(10)]
    assert all(not a.mode & M.MAV_MODE_FLAG_SAFETY_ARMED for a in answers[:4])
    assert all(a.mode & M.MAV_MODE_FLAG_SAFETY_ARMED for a in answers[4:])
    assert wrench(answers[-1].controls)[0] == pytest.approx(
        VEHICLE.mass_kg * VEHICLE.gravity_m_s2, rel=0.02)
    text = s.texts()
    assert "Preflight Fail" in text and "armed at t=0.016s" in text, text
    err = s.close()
    assert "10 frames, 6 law steps" in err
