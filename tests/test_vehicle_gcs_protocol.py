"""The vehicle's ground-station protocol, item by item, against real vehicle and controller
processes on 127.0.0.1 with a pymavlink ground station: every command with its unused
parameters NaN, a confirmed re-send, message intervals, a write of every SIM_* parameter
(switching lockstep and real time while flying), pause / continue and what HEARTBEAT says, the
failsafe's motor output, and a fault schedule driven over a lossy command link. Assertions are
on simulated time, steps and counters, never on wall-clock windows."""
import math
import random
import re
import signal
import socket
import struct
import subprocess
import threading
import time

import pytest
from pymavlink import mavutil

from _sitl import READY_TIMEOUT_S, command, drain, free_udp_port, recv, start_controller, \
    start_vehicle, write_scenario

from quadftc_sitl.core.faults import FaultValueError, parse_inject_failure
from quadftc_sitl.core.wire import f32_decimal
from quadftc_sitl.link.commands import COMMANDS

M = mavutil.mavlink
NAN = float("nan")
A, D = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED


# -- the pure part ---------------------------------------------------------------------------
def test_parse_inject_failure_reads_only_what_the_type_uses():
    assert parse_inject_failure(101, 1, 4, NAN) == (4, 1.0, "OFF")
    assert parse_inject_failure(101, 0, 0, math.inf) == (0, 0.0, "OK")
    assert parse_inject_failure(101, 5, 2, 0.2, f32_decimal) == (2, 0.2, "SLOW")
    for bad in ((101, 5, 4, NAN), (101, 5, 4, 1.5), (NAN, 1, 4, 0), (101, NAN, 4, 0),
                (101, 1, NAN, 0), (101, 1, 4.5, 0), (101, 1, 7, 0), (55, 1, 1, 0),
                (101, 2, 1, 0)):
        with pytest.raises(FaultValueError):
            parse_inject_failure(*bad)


# -- one flying vehicle for most of the protocol ---------------------------------------------
@pytest.fixture(scope="module")
def world():
    port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                     source_component=190)
    v, urls = start_vehicle(gcs=f"udpout:127.0.0.1:{port}", cmd="udpin:127.0.0.1:0")
    c = start_controller(urls["sim"])
    script = mavutil.mavlink_connection(urls["cmd"].replace("udpin", "udpout"),
                                        source_system=254, source_component=190)
    try:
        assert recv(gcs, "HEARTBEAT", 10, lambda m: m.get_srcComponent() == 1) is not None
        assert recv(gcs, "HEARTBEAT", READY_TIMEOUT_S,   # the controller is up (a hang guard)
                lambda m: m.get_srcComponent() == 191) is not None
        yield gcs, script
    finally:
        for p in (v, c):
            p.terminate()
        for p in (v, c):
            assert p.wait(timeout=10) == 0
        gcs.close()
        script.close()


@pytest.fixture
def flight(world):
    return world[0]


@pytest.fixture
def script(world):
    return world[1]


def _ack(gcs, cmd, *params, confirmation=0, timeout=3.0):
    drain(gcs)
    command(gcs, cmd, *params, confirmation=confirmation)
    a = recv(gcs, "COMMAND_ACK", timeout, lambda m: m.command == cmd)
    assert a is not None, f"no ACK for {cmd}"
    return a.result


def _param(gcs, name, timeout=3.0):
    drain(gcs)
    gcs.mav.param_request_read_send(1, 1, name.encode(), -1)
    p = recv(gcs, "PARAM_VALUE", timeout, lambda m: m.param_id == name)
    assert p is not None, name
    return p.param_value


def _set(gcs, name, value, timeout=3.0):
    """PARAM_SET; the value the vehicle answers: the new one as soon as it comes (an older
    PARAM_VALUE of the same name may still be on its way), else the last one seen (refused)."""
    want = struct.unpack("<f", struct.pack("<f", value))[0]
    drain(gcs)
    gcs.mav.param_set_send(1, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32)
    seen = []
    p = recv(gcs, "PARAM_VALUE", timeout, lambda m: m.param_id == name and (
        seen.append(m.param_value) or m.param_value == want))
    assert seen, name
    return p.param_value if p is not None else seen[-1]


def _step(gcs, timeout=3.0):
    """The vehicle's step counter (NAMED_VALUE_INT "step", the simulated clock)."""
    m = recv(gcs, "NAMED_VALUE_INT", timeout, lambda m: m.name == "step")
    assert m is not None
    return m.value


# For each command in the table: valid values of the parameters it uses (and a cleanup).
VALID = {
    M.MAV_CMD_INJECT_FAILURE: ({0: 101, 1: M.FAILURE_TYPE_OFF, 2: 3},
                               {0: 101, 1: M.FAILURE_TYPE_OK, 2: 3}),
    M.MAV_CMD_DO_PAUSE_CONTINUE: ({0: 1}, None),
    M.MAV_CMD_REQUEST_MESSAGE: ({0: M.MAVLINK_MSG_ID_SYS_STATUS}, None),
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: ({}, None),
    M.MAV_CMD_GET_HOME_POSITION: ({}, None),
    M.MAV_CMD_SET_MESSAGE_INTERVAL: ({0: M.MAVLINK_MSG_ID_ATTITUDE, 1: 0}, None),
    M.MAV_CMD_GET_MESSAGE_INTERVAL: ({0: M.MAVLINK_MSG_ID_ATTITUDE}, None),
    M.MAV_CMD_COMPONENT_ARM_DISARM: ({0: 1}, None),
}


def _params(used: dict) -> list:
    return [used.get(i, NAN) for i in range(7)]


@pytest.mark.slow
def test_every_command_ignores_unused_nan_and_checks_used(flight):
    assert set(VALID) == set(COMMANDS)   # a new command must be added here
    for cmd, (used, cleanup) in VALID.items():
        assert set(used) == set(COMMANDS[cmd].used), cmd
        assert _ack(flight, cmd, *_params(used)) == A, COMMANDS[cmd].name
        if cleanup:
            assert _ack(flight, cmd, *_params(cleanup)) == A
        for i in used:   # each used parameter, NaN: denied, and the STATUSTEXT says which
            bad = dict(used)
            bad[i] = NAN
            assert _ack(flight, cmd, *_params(bad)) == D, (COMMANDS[cmd].name, i)
            t = recv(flight, "STATUSTEXT", 3, lambda m: f"param{i + 1} must be finite" in m.text)
            assert t is not None
    assert [_param(flight, f"SIM_MOT{i}_LOSS") for i in range(1, 5)] == [0.0] * 4


def test_confirmed_resend_is_acked_not_run_twice(flight, script):
    slow = (M.MAV_CMD_INJECT_FAILURE, 101, M.FAILURE_TYPE_SLOW, 2, 0.3)
    assert _ack(flight, *slow) == A
    assert _param(flight, "SIM_MOT2_LOSS") == pytest.approx(0.3)
    # another ground station (the script on the command link) clears the fault meanwhile
    assert _set(script, "SIM_MOT2_LOSS", 0.0) == 0.0
    # a copy of the command, as its sender re-sends it when the ACK is lost: ACKed with the
    # first result, not run again (the fault stays cleared)
    assert _ack(flight, *slow, confirmation=1) == A
    assert _ack(flight, *slow, confirmation=2) == A
    assert _param(flight, "SIM_MOT2_LOSS") == 0.0
    # the same command afresh (confirmation 0) runs
    assert _ack(flight, *slow) == A
    assert _param(flight, "SIM_MOT2_LOSS") == pytest.approx(0.3)
    # a PARAM_SET from the sender itself ends the window: what it sends next is a new command
    # even if identical and confirmed (its first copy lost), so it runs
    assert _set(flight, "SIM_MOT2_LOSS", 0.0) == 0.0
    assert _ack(flight, *slow, confirmation=1) == A
    assert _param(flight, "SIM_MOT2_LOSS") == pytest.approx(0.3)
    assert _ack(flight, M.MAV_CMD_INJECT_FAILURE, 101, M.FAILURE_TYPE_OK, 0) == A


def _interval(gcs, mid):
    assert _ack(gcs, M.MAV_CMD_GET_MESSAGE_INTERVAL, mid) == A
    m = recv(gcs, "MESSAGE_INTERVAL", 3, lambda m: m.message_id == mid)
    assert m is not None
    return m.interval_us


def _between_heartbeats(gcs, type_):
    """How many ``type_`` arrive between two consecutive vehicle HEARTBEATs (the vehicle's own
    1 s schedule, not the test's clock)."""
    def hb(m):
        return m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
    assert recv(gcs, ["HEARTBEAT"], 3, hb) is not None
    n = 0
    while True:
        m = recv(gcs, ["HEARTBEAT", type_], 3, lambda m: hb(m) or m.get_type() == type_)
        assert m is not None
        if m.get_type() == "HEARTBEAT":
            return n
        n += 1


def test_message_interval_normal_use(flight):
    att = M.MAVLINK_MSG_ID_ATTITUDE
    assert _interval(flight, att) == 40000                     # the default, 25 Hz
    assert _ack(flight, M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 250000) == A
    assert _interval(flight, att) == 250000
    assert 2 <= _between_heartbeats(flight, "ATTITUDE") <= 6   # ~4 per heartbeat
    assert _ack(flight, M.MAV_CMD_SET_MESSAGE_INTERVAL, att, -1) == A    # off
    assert _interval(flight, att) == -1
    drain(flight)
    assert _between_heartbeats(flight, "ATTITUDE") == 0
    assert _ack(flight, M.MAV_CMD_SET_MESSAGE_INTERVAL, att, 0) == A     # the default again
    assert _interval(flight, att) == 40000
    assert _between_heartbeats(flight, "ATTITUDE") >= 10
    for bad in ((att, -5), (9999, 100000), (M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 100000)):
        assert _ack(flight, M.MAV_CMD_SET_MESSAGE_INTERVAL, *bad) == D, bad


def _paused_step(gcs, timeout=5.0):
    m = recv(gcs, "NAMED_VALUE_INT", timeout, lambda m: m.name == "paused")
    assert m is not None
    return m.value


def _heartbeat(gcs, cond=lambda m: True):
    m = recv(gcs, "HEARTBEAT", 3, lambda m: m.get_srcComponent() == 1 and cond(m))
    assert m is not None
    return m


@pytest.mark.slow
def test_every_sim_parameter_set_while_flying(flight):
    from quadftc_sitl.link.params import SIM_PARAMS
    done = set()
    for i in range(1, 5):
        n = f"SIM_MOT{i}_LOSS"
        drain(flight)
        flight.mav.param_set_send(1, 1, n.encode(), 0.25, M.MAV_PARAM_TYPE_REAL32)
        assert recv(flight, "STATUSTEXT", 3, lambda m: f"motor {i} loss 25%" in m.text)
        assert recv(flight, "PARAM_VALUE", 3, lambda m: m.param_id == n).param_value == 0.25
        assert _set(flight, n, 0.0) == 0.0
        assert _set(flight, n, 1.5, timeout=1.0) == 0.0             # out of range: refused
        done.add(n)
    for n, v, back in (("SIM_SPEED", 2.0, 1.0), ("SIM_TIMEOUT_MS", 20.0, 50.0)):
        assert _set(flight, n, v) == v and _set(flight, n, back) == back
        done.add(n)
    # lockstep -> real time -> lockstep while flying: the simulated clock goes on each time
    assert _set(flight, "SIM_LOCKSTEP", 0.5, timeout=1.0) == 1.0    # 0 or 1 only
    k0 = _step(flight)
    assert _set(flight, "SIM_LOCKSTEP", 0.0) == 0.0
    k1 = _step(flight)
    assert _step(flight) > k1 > k0
    assert _set(flight, "SIM_LOCKSTEP", 1.0) == 1.0
    k2 = _step(flight)
    assert _step(flight) > k2
    done.add("SIM_LOCKSTEP")
    # SIM_PAUSE_AT: the vehicle stops before exactly that step, then continues on command
    k = _step(flight) + 2000
    assert _set(flight, "SIM_PAUSE_AT", k * 0.001) == pytest.approx(k * 0.001)
    assert _paused_step(flight, 20) == k
    assert _ack(flight, M.MAV_CMD_DO_PAUSE_CONTINUE, 1) == A
    assert _step(flight) > k
    assert _set(flight, "SIM_PAUSE_AT", -1.0) == -1.0
    done.add("SIM_PAUSE_AT")
    for n in ("SIM_TIME", "SIM_DT"):                               # read only
        drain(flight)
        before = _param(flight, n) if n == "SIM_DT" else None
        flight.mav.param_set_send(1, 1, n.encode(), 5.0, M.MAV_PARAM_TYPE_REAL32)
        assert recv(flight, "STATUSTEXT", 3, lambda m: n in m.text and "read only" in m.text)
        if before is not None:
            assert _param(flight, n) == before
        done.add(n)
    assert done == {p.name for p in SIM_PARAMS}


def test_pause_and_continue_from_a_ground_station(flight):
    assert _ack(flight, M.MAV_CMD_DO_PAUSE_CONTINUE, 0) == A
    k = _paused_step(flight)
    hb = _heartbeat(flight, lambda m: m.custom_mode == 1)            # custom_mode 1: paused
    assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED and hb.system_status == M.MAV_STATE_ACTIVE
    assert _paused_step(flight) == k                                # still there a second later
    assert _step(flight) == k
    assert _ack(flight, M.MAV_CMD_DO_PAUSE_CONTINUE, 2) == D
    assert _ack(flight, M.MAV_CMD_DO_PAUSE_CONTINUE, 1) == A
    _heartbeat(flight, lambda m: m.custom_mode == 0)
    assert _step(flight) > k


# -- the failsafe's motor output -------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.realtime
def test_failsafe_motor_output_is_hover_thrust_zero_torque():
    from quadftc_sitl.core.vehicle import Mixer
    from quadftc_sitl.scenario import DEFAULT_SCENARIO, load_scenario
    veh = load_scenario(DEFAULT_SCENARIO).plant_vehicle()
    hover = veh.hover_u
    wrench = Mixer(veh).forward((hover,) * 4)
    assert wrench[0] == pytest.approx(veh.mass_kg * veh.gravity_m_s2)
    assert max(abs(x) for x in wrench[1:]) < 1e-9                  # zero torque
    pwm = round(1000 + 1000 * (hover - veh.u_min) / (veh.u_max - veh.u_min))
    port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                     source_component=190)
    v, urls = start_vehicle(gcs=f"udpout:127.0.0.1:{port}", realtime=True)
    c = start_controller(urls["sim"])
    try:
        assert recv(gcs, "HEARTBEAT", READY_TIMEOUT_S,   # the controller is up (a hang guard)
                lambda m: m.get_srcComponent() == 191) is not None
        _step(gcs)
        c.send_signal(signal.SIGKILL)
        c.wait()
        lost = recv(gcs, "STATUSTEXT", 5, lambda m: "Controller lost" in m.text)
        assert lost is not None
        # the loss is declared at plant time t; an output stamped up to the next step may still
        # carry the last command (sent before the failsafe's first step): judge those after it
        t_lost_us = float(re.search(r"t=([0-9.]+)s", lost.text).group(1)) * 1e6
        drain(gcs)
        for _ in range(3):   # every output after the loss: hover on all four
            s = recv(gcs, "SERVO_OUTPUT_RAW", 3, lambda m: m.time_usec > t_lost_us + 1000)
            assert [s.servo1_raw, s.servo2_raw, s.servo3_raw, s.servo4_raw] == [pwm] * 4
        assert _heartbeat(gcs).system_status == M.MAV_STATE_EMERGENCY
        k = _step(gcs)
        assert _step(gcs) > k                                      # flying on it, in real time
    finally:
        v.terminate()
        assert v.wait(timeout=10) == 0
        gcs.close()


# -- a fault schedule over a lossy command link ----------------------------------------------
class LossyProxy(threading.Thread):
    """UDP between a script and the vehicle's command port, dropping a seeded fraction of the
    datagrams each way."""

    def __init__(self, target, loss, seed=11):
        super().__init__(daemon=True)
        self.target = target
        self.loss = loss
        self.rng = random.Random(seed)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.client = None
        self.passed = self.dropped = 0
        self.stop = False
        self.start()

    def run(self):
        while not self.stop:
            try:
                data, addr = self.sock.recvfrom(65536)
            except socket.timeout:
                continue
            except OSError:
                return
            if addr != self.target:
                self.client = addr
                dst = self.target
            else:
                dst = self.client
            if dst is None or self.rng.random() < self.loss:
                self.dropped += 1
                continue
            self.passed += 1
            self.sock.sendto(data, dst)

    def close(self):
        self.stop = True
        self.join(timeout=2)
        self.sock.close()


@pytest.mark.slow
def test_fault_lands_on_its_step_over_a_lossy_command_link(tmp_path):
    from quadftc_sitl.link.driver import GroundScript
    from quadftc_sitl.app.run import pause_points
    from quadftc_sitl.scenario import load_scenario
    path = write_scenario(tmp_path, duration=1.2, fault_t=0.5)
    sc = load_scenario(path)
    texts = []                # an unimpaired ground station hears every notice whole
    gsock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gsock.bind(("127.0.0.1", 0))
    gsock.settimeout(0.1)
    gport = gsock.getsockname()[1]
    listening = threading.Event()
    listening.set()

    def listen_thread():
        rx = M.MAVLink(None)
        rx.robust_parsing = True
        while listening.is_set():
            try:
                data = gsock.recv(65536)
            except (socket.timeout, OSError):
                continue
            texts.extend(m.text for m in rx.parse_buffer(data) or []
                         if m.get_type() == "STATUSTEXT")
    th = threading.Thread(target=listen_thread, daemon=True)
    th.start()
    v, urls = start_vehicle("--scenario", str(path), "--start-paused", cmd="udpin:127.0.0.1:0",
                            gcs=f"udpout:127.0.0.1:{gport}", quiet=False,
                            stderr=subprocess.PIPE)   # a few lines: read at the end
    c = start_controller(urls["sim"], "--scenario", str(path))
    port = int(urls["cmd"].rsplit(":", 1)[1])
    proxy = LossyProxy(("127.0.0.1", port), loss=0.15)
    d = GroundScript(f"udpout:127.0.0.1:{proxy.port}")
    try:
        d.wait_heartbeat(15)
        current, steps = 0, sc.steps
        for step, events in pause_points(sc, steps):   # as quadftc run drives it
            if step != current:
                assert d.param_set("SIM_PAUSE_AT", step * sc.dt_s) == pytest.approx(
                    step * sc.dt_s)
                assert d.command(M.MAV_CMD_DO_PAUSE_CONTINUE, (1,))[0] == A
                d.wait_paused(step)
                current = step
            for ev in events:
                assert d.inject(ev)[0] == A
        assert current == steps
        end = time.monotonic() + 3.0
        while time.monotonic() < end and not any(t.startswith("Fault:") for t in texts):
            time.sleep(0.05)
        faults = [t for t in texts if t.startswith("Fault:")]
        # (the first 50-character chunk of the STATUSTEXT: pymavlink does not join chunks)
        assert len(faults) == 1 and faults[0].startswith("Fault: motor 4 loss 20% at t=0.500s")
        assert proxy.dropped > 0
    finally:
        d.close()
        listening.clear()
        th.join(timeout=2)
        gsock.close()
        proxy.close()
        for p in (v, c):
            p.terminate()
        for p in (v, c):
            assert p.wait(timeout=10) == 0
    # its console: the start's pause said once, not again at each pause point the script
    # used to land the fault (nor each second of a pause: the ground stations hear those)
    log = v.stderr.read()
    assert log.count("SIM paused") == 1 and "SIM paused at t=0.000000s" in log, log
    assert log.count("Fault: motor 4 loss 20%") == 1, log
