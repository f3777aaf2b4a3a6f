"""PX4's simulator protocol over TCP, both ways, with real processes on 127.0.0.1:
``quadftc vehicle --px4`` (the simulator side) and ``quadftc controller --px4`` (the autopilot
side), each also against the test playing the other side with raw MAVLink on a socket."""
import math
import signal
import socket
import subprocess
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from _sitl import CLI, drain, free_udp_port, ready_urls, recv, start_vehicle

from quadftc_sitl.core import sensors as sn
from quadftc_sitl.vehicle_file import DEFAULT_VEHICLE

NOISY = """
[sensors]
imu_rate_hz = 1000.0
accel_noise_density = 0.004
gyro_noise_density = 0.0003
mag_noise_gauss = 0.001
baro_noise_hpa = 0.01
gps_pos_noise_m = 0.3
gps_vel_noise_m_s = 0.05
seed = {seed}
"""

SCENARIO = """
name = "px4"
duration_s = 2.0
dt_s = 0.001
vehicle = "{vehicle}"
[reference]
altitude_m = 10.0
roll  = {{ amplitude_rad = 0.2,  frequency_hz = 0.1,  phase_rad = 0.0 }}
pitch = {{ amplitude_rad = 0.15, frequency_hz = 0.07, phase_rad = 1.0472 }}
yaw   = {{ amplitude_rad = 0.3,  frequency_hz = 0.04, phase_rad = 0.0 }}
"""


def _scenario(d, seed=None, name="px4"):
    text = DEFAULT_VEHICLE.read_text()
    if seed is not None:   # the paper's vehicle with noisy sensors
        text = text.split("[sensors]")[0] + NOISY.format(seed=seed)
    v = d / f"{name}_vehicle.toml"
    v.write_text(text)
    s = d / f"{name}.toml"
    s.write_text(SCENARIO.format(vehicle=v.as_posix()))
    return s


def _gcs():
    port = free_udp_port()
    return port, mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                            source_component=190)


def _autopilot(url, scenario, *extra, stdout=subprocess.DEVNULL):
    return subprocess.Popen([*CLI, "controller", "--law", "nn_anftsmc", "--quiet", "--px4",
                             url.replace("tcpin:", "tcp:"), "--scenario", str(scenario),
                             *extra], stdout=stdout, text=True)


def _fly_to(scenario, pause_s, *ctl_args):
    """Vehicle --px4 and controller --px4 flown to ``pause_s``: the ATTITUDE there."""
    port, gcs = _gcs()
    v, urls = start_vehicle("--px4", "tcpin:127.0.0.1:0", "--scenario", str(scenario),
                            "--pause-at", str(pause_s), gcs=f"udpout:127.0.0.1:{port}")
    c = _autopilot(urls["sim"], scenario, *ctl_args)
    try:
        k = round(pause_s * 1000)
        m = recv(gcs, "NAMED_VALUE_INT", 60, lambda m: m.name == "paused")
        assert m is not None and m.value == k
        drain(gcs)
        gcs.mav.command_long_send(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0,
                                  M.MAVLINK_MSG_ID_ATTITUDE, 0, 0, 0, 0, 0, 0)
        a = recv(gcs, "ATTITUDE", 5, lambda m: m.time_boot_ms == k)
        assert a is not None
        return a
    finally:
        for p in (v, c):
            p.terminate()
        for p in (v, c):
            assert p.wait(timeout=10) == 0
        gcs.close()


def _att(a):
    return (a.roll, a.pitch, a.yaw, a.rollspeed, a.pitchspeed, a.yawspeed)


@pytest.mark.slow
def test_pair_flies_and_is_deterministic_for_a_seed(tmp_path):
    sc7 = _scenario(tmp_path, seed=7, name="s7")
    a = _fly_to(sc7, 1.0)
    b = _fly_to(sc7, 1.0)
    assert _att(a) == _att(b)                      # bit for bit, over TCP, same seed
    c = _fly_to(_scenario(tmp_path, seed=8, name="s8"), 1.0)
    assert _att(c) != _att(a)                      # another seed: other noise
    # it flies: the reference at t = 1 s is roll 0.118, pitch (NED) -0.135, yaw (NED) -0.075
    for x, ref in zip(_att(a)[:3], (0.1176, -0.1348, -0.0753)):
        assert abs(x - ref) < 0.05, (_att(a), ref)
    assert max(abs(x) for x in _att(a)[3:]) < 1.0


@pytest.mark.slow
def test_ground_truth_mode_flies(tmp_path):
    a = _fly_to(_scenario(tmp_path), 1.0, "--state", "truth")
    for x, ref in zip(_att(a)[:3], (0.1176, -0.1348, -0.0753)):
        assert abs(x - ref) < 0.02, (_att(a), ref)


# -- the test as the autopilot: what the simulator sends, and bad input on the TCP link -------
class RawAutopilot:
    def __init__(self, url):
        host, port = url.split(":")[1:]
        self.sock = socket.create_connection((host, int(port)), timeout=5)
        self.mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
        self.rx = M.MAVLink(None)
        self.rx.robust_parsing = True

    def raw(self, data: bytes):
        self.sock.sendall(data)

    def pack(self, msg) -> bytes:
        b = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) & 255
        return b

    def send(self, msg):
        self.raw(self.pack(msg))

    def heartbeat(self):
        self.send(M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 129, 0,
                                              M.MAV_STATE_ACTIVE, 3))

    def recv(self, want, timeout=5.0, cond=lambda m: True):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.sock.settimeout(max(0.01, end - time.monotonic()))
            try:
                data = self.sock.recv(65536)
            except socket.timeout:
                break
            if not data:
                return None
            for m in self.rx.parse_buffer(data) or []:
                if m.get_type() == want and cond(m):
                    return m
        return None

    def close(self):
        self.sock.close()


@pytest.mark.slow
def test_vehicle_px4_frames_and_bad_input(tmp_path):
    sc = _scenario(tmp_path)
    port, gcs = _gcs()
    v, urls = start_vehicle("--px4", "tcpin:127.0.0.1:0", "--scenario", str(sc),
                            gcs=f"udpout:127.0.0.1:{port}")
    try:
        # garbage, a frame split across two writes and a truncated frame, then the peer goes:
        # nothing is simulated (no HEARTBEAT completed), nothing crashes
        bad = RawAutopilot(urls["sim"])
        bad.raw(b"\x00garbage\xfd\x01\x02" * 50)
        bad.raw(bad.pack(M.MAVLink_param_request_list_message(1, 1))[:7])
        bad.close()
        ap = RawAutopilot(urls["sim"])
        hb = ap.pack(M.MAVLink_heartbeat_message(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, 129,
                                                 0, M.MAV_STATE_ACTIVE, 3))
        ap.raw(hb[:5])
        time.sleep(0.05)
        ap.raw(hb[5:])                                       # the HEARTBEAT, in two reads
        s0 = ap.recv("HIL_SENSOR")
        assert s0 is not None and s0.time_usec == 0 and s0.id == 0
        assert s0.fields_updated == sn.ALL_BITS == 0x1BFF
        assert s0.zacc == pytest.approx(-9.81, abs=0.01)     # hovering level: -g on body z
        assert abs(s0.xacc) < 1e-6 and abs(s0.ygyro) < 1e-6
        assert s0.pressure_alt == pytest.approx(498.0, abs=0.01)   # home 488 m + 10 m
        assert s0.abs_pressure == pytest.approx(sn.baro(498.0)[0], rel=1e-6)
        assert s0.xmag > 0 and s0.zmag > 0                   # facing north, field down
        # ground truth comes with every frame until asked otherwise (PX4 asks 5000 us)
        ap.send(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                               M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION, -1,
                                               0, 0, 0, 0, 0))
        ack = ap.recv("COMMAND_ACK")
        assert ack.result == M.MAV_RESULT_ACCEPTED
        hover = [0.4171] * 4 + [0.0] * 12
        ap.send(M.MAVLink_hil_actuator_controls_message(0, hover, 129, 1))
        s1 = ap.recv("HIL_SENSOR")
        assert s1.time_usec == 1000                         # 1 kHz frames (the vehicle file)
        # a NaN command is refused by the plant, never flown; the frame after still comes
        nan = [math.nan] + [0.5] * 15
        ap.send(M.MAVLink_hil_actuator_controls_message(1000, nan, 129, 1))
        s2 = ap.recv("HIL_SENSOR")
        assert s2.time_usec == 2000
        assert ap.recv("HIL_STATE_QUATERNION", timeout=0.3) is None   # off as asked
        # the peer disconnects mid-flight: lost (lockstep holds), then a new one resumes
        ap.close()
        assert recv(gcs, "STATUSTEXT", 5, lambda m: "Controller lost" in m.text) is not None
        hbm = recv(gcs, "HEARTBEAT", 3, lambda m: m.get_srcComponent() == 1
                   and m.system_status == M.MAV_STATE_CRITICAL)
        assert hbm is not None
        ap2 = RawAutopilot(urls["sim"])
        ap2.heartbeat()
        again = ap2.recv("HIL_SENSOR")
        assert again is not None and again.time_usec == 2000     # the frame it never answered
        assert again.zacc == s2.zacc
        assert recv(gcs, "STATUSTEXT", 5, lambda m: "reconnected" in m.text) is not None
        ap2.send(M.MAVLink_hil_actuator_controls_message(2000, hover, 129, 1))
        assert ap2.recv("HIL_SENSOR").time_usec == 3000
        ap2.close()
        assert v.poll() is None
    finally:
        v.terminate()
        assert v.wait(timeout=10) == 0
        gcs.close()


@pytest.mark.slow
def test_controller_px4_answers_each_frame_and_retries(tmp_path):
    """The test as the simulator: the autopilot connects when we listen (retrying before),
    sends HEARTBEAT first, asks for ground truth, answers every HIL_SENSOR once."""
    sc = _scenario(tmp_path)
    lsock = socket.socket()
    lsock.bind(("127.0.0.1", 0))
    port = lsock.getsockname()[1]
    lsock.close()                                          # nobody listens yet
    c = _autopilot(f"tcp:127.0.0.1:{port}", sc, stdout=subprocess.PIPE)
    try:
        ready_urls(c, "autopilot")   # up: from now on it tries to connect, every 50 ms
        # nobody listening for 0.5 s: what is under test is that it keeps retrying meanwhile
        # (this is the time it is given, not a wait for it to reach some state)
        time.sleep(0.5)
        srv = socket.socket()
        srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        srv.bind(("127.0.0.1", port))
        srv.listen(1)
        srv.settimeout(20)
        conn, _ = srv.accept()
        conn.settimeout(5)
        rx = M.MAVLink(None)
        rx.robust_parsing = True
        got = []
        while len(got) < 2:
            got += [m for m in rx.parse_buffer(conn.recv(4096)) or [] if m.get_msgId() >= 0]
        assert got[0].get_type() == "HEARTBEAT" and got[0].autopilot == M.MAV_AUTOPILOT_PX4
        assert got[1].get_type() == "COMMAND_LONG" and got[1].param1 == 115 \
            and got[1].param2 == 5000
        tx = M.MAVLink(None, srcSystem=1, srcComponent=51)
        answers = []
        for k in range(5):
            msg = M.MAVLink_hil_sensor_message(k * 1000, 0, 0, -9.80665, 0, 0, 0, 0.21, 0, 0.43,
                                               sn.baro(498.0)[0], 0, 498.0, 11.8, sn.ALL_BITS,
                                               0)
            data = msg.pack(tx)
            conn.sendall(data[:9])                        # split across reads
            conn.sendall(data[9:])
            while True:
                ms = [m for m in rx.parse_buffer(conn.recv(4096)) or []
                      if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
                if ms:
                    answers += ms
                    break
        assert [a.time_usec for a in answers] == [0, 1000, 2000, 3000, 4000]
        for a in answers:
            assert a.flags & 1 and a.mode & M.MAV_MODE_FLAG_SAFETY_ARMED
            assert all(0.0 <= x <= 1.0 for x in a.controls[:4])
        # garbage does not kill it; a frame with NaN is answered with the last command
        conn.sendall(b"\xfe\x00junk" * 30)
        bad = M.MAVLink_hil_sensor_message(5000, math.nan, 0, -9.8, 0, 0, 0, 0.21, 0, 0.43,
                                           1013.0, 0, 498.0, 11.8, sn.ALL_BITS, 0)
        conn.sendall(bad.pack(tx))
        a = None
        while a is None:
            ms = [m for m in rx.parse_buffer(conn.recv(4096)) or []
                  if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
            a = ms[0] if ms else None
        assert a.time_usec == 5000 and list(a.controls) == list(answers[-1].controls)
        # the simulator goes away; the autopilot reconnects when one listens again
        conn.close()
        conn2, _ = srv.accept()
        conn2.settimeout(5)
        first = rx.parse_buffer(conn2.recv(4096)) or []
        assert any(m.get_type() == "HEARTBEAT" for m in first)
        conn2.close()
        srv.close()
        assert c.poll() is None
    finally:
        c.send_signal(signal.SIGTERM)
        assert c.wait(timeout=10) == 0


# -- the airframes -----------------------------------------------------------------------------
def test_airframes_from_published_parameters(root):
    from quadftc_sitl.core import wire
    from quadftc_sitl.core.vehicle import Mixer
    from quadftc_sitl.vehicle_file import load_vehicle
    sih = load_vehicle(root / "vehicles" / "px4_sih_quadx.toml")
    iris = load_vehicle(root / "vehicles" / "gazebo_iris.toml")
    for v in (sih, iris):
        w = Mixer(v).forward((v.hover_u,) * 4)
        assert w[0] == pytest.approx(v.mass_kg * v.gravity_m_s2)
        assert max(abs(x) for x in w[1:]) < 1e-12
        # PX4's quad X: 1 front-right, 2 rear-left, 3 front-left, 4 rear-right; 1, 2 CCW
        m = v.motors
        assert (m[0].x_m > 0 > m[0].y_m and m[1].x_m < 0 < m[1].y_m and m[2].x_m > 0
                and m[2].y_m > 0 and m[3].x_m < 0 and m[3].y_m < 0)
        assert [x.spin for x in m] == ["ccw", "ccw", "cw", "cw"]
    # SIH: thrust linear in the command (T = SIH_T_MAX c); Gazebo: rotor speed linear in it
    # (ω = 1000 c + 100 rad/s, thrust = K ω²)
    assert sih.command_map == "thrust" and iris.command_map == "speed"
    c = wire.encode_motors((sih.hover_u,) * 4, sih.u_min, sih.u_max)[0]
    assert 5.0 * c * 4 == pytest.approx(sih.mass_kg * sih.gravity_m_s2, rel=1e-6)
    c = wire.encode_motors((iris.hover_u,) * 4, iris.u_min, iris.u_max, speed=True)[0]
    omega = 1000 * c + 100
    assert 4 * 5.84e-6 * omega ** 2 == pytest.approx(iris.mass_kg * iris.gravity_m_s2, rel=1e-5)
    u = wire.decode_motors((0.0, 0.5, 1.0, c), iris.u_min, iris.u_max, speed=True)
    assert u[:3] == pytest.approx((100.0 ** 2, 600.0 ** 2, 1100.0 ** 2))
    assert wire.decode_motors((math.nan, 0, 0, 0), iris.u_min, iris.u_max, speed=True) is None


@pytest.mark.slow
def test_sih_airframe_flies_over_tcp_on_the_estimator(tmp_path, root):
    s = tmp_path / "sih.toml"
    s.write_text(SCENARIO.format(vehicle=(root / "vehicles" / "px4_sih_quadx.toml").as_posix()))
    # as published (rigid body, 50 ms rotor lag, 250 Hz) on its own preset: the paper vehicle's
    # gains lose it (docs/gains.md, "Rotor lag")
    a = _fly_to(s, 1.0, "--preset", "tuned_sih")
    for x, ref in zip(_att(a)[:3], (0.1176, -0.1348, -0.0753)):
        assert abs(x - ref) < 0.05, (_att(a), ref)


def test_sensor_frames_of_a_vehicle_out_of_control_still_pack():
    """A lost vehicle (here 500 m/s down, 1e6 m away) still gets HIL_GPS fields in range: the
    simulator never dies on packing a frame (it did, before the fields were clamped)."""
    state = [1e6, -1e6, -5e4, 1.0, -2.0, 3.0, 400.0, -400.0, -500.0, 9.0, -9.0, 9.0]
    g = sn.gps_fix(state, sn.SensorModel(), [0.0] * sn.N_GPS_DRAWS)
    assert g.vn == 32767 and g.ve == 32767 and g.vd == 32767 and 0 <= g.vel <= 65534
    M.MAVLink_hil_gps_message(0, 3, g.lat, g.lon, g.alt, 30, 40, g.vel, g.vn, g.ve, g.vd,
                              g.cog, 10, 0, 0).pack(M.MAVLink(None))
    imu = sn.imu_sample(state, (0.0, 0.0, -9.8), sn.SensorModel(), [0.0] * sn.N_IMU_DRAWS)
    assert all(math.isfinite(x) for x in (*imu.acc, *imu.gyro, *imu.mag))
