"""Fuzz every port during a short lockstep flight (real processes, real UDP, 127.0.0.1 only).

A seeded generator sends a bounded number of bad datagrams (random bytes, empty and oversize
datagrams, truncated frames, bad CRCs, unknown message ids, MAVLink 1 frames, and valid frames
whose content must be refused: NaN / inf / out-of-range fault commands, parameter writes,
setpoints, motor commands, unknown parameter names and commands) to the vehicle's command port,
its ground-station link (from the ground station's own address, so they are parsed and
handled, and from elsewhere), its sim port and the controller's sim socket, while the flight
runs. Nothing in it is a valid command that would be accepted, so the flight must be IDENTICAL
to a clean one (tolerance 0). Also: no process dies or stalls, no handler raised, no refused
motor command (nothing non-finite reached a motor), every invalid datagram is counted by
reason, the refusals are answered (COMMAND_ACK DENIED/UNSUPPORTED, PARAM_VALUE with the old
value, STATUSTEXT), the counters are published (NAMED_VALUE_INT rx_*, SYS_STATUS errors_comm)
and the recording holds every frame counted."""
import math
import random
import socket
import struct
import threading
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from _sitl import assert_recording_complete, assert_same_flight, stats_of, wait_read, write_scenario
from quadftc_sitl.app.run import Flight, run_flights
from quadftc_sitl.scenario import load_scenario

pytestmark = pytest.mark.slow

LAW = "nn_anftsmc"
PER_TARGET = 1500          # datagrams per target (4 targets): 6000 in all
NAN, INF = float("nan"), float("inf")


def _v2(msg, sysid=42, compid=191):
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return msg.pack(mav)


def _v1(msg):
    mav = M.MAVLink(None, srcSystem=42, srcComponent=191)
    return msg.pack(mav, force_mavlink1=True)


def refused_messages(rng):
    """Valid frames (right CRC) whose content must be refused (never accepted)."""
    bad = rng.choice([NAN, INF, -INF, 1.5, -0.1, 7.0, 1e30])
    cmd = M.MAVLink_command_long_message
    choices = [
        cmd(1, 1, M.MAV_CMD_INJECT_FAILURE, 0, 101, 5, 4, rng.choice([NAN, INF, 1.5, -0.2]),
            0, 0, 0),
        cmd(1, 1, M.MAV_CMD_INJECT_FAILURE, 0, 101, 1, rng.choice([7, 5, -1, 2.5]), 0, 0, 0, 0),
        cmd(1, 1, M.MAV_CMD_INJECT_FAILURE, 0, rng.choice([55, NAN]), 1, 1, 0, 0, 0, 0),
        cmd(1, 1, M.MAV_CMD_INJECT_FAILURE, 0, 101, rng.choice([42, INF]), 1, 0, 0, 0, 0),
        cmd(1, 1, M.MAV_CMD_DO_PAUSE_CONTINUE, 0, rng.choice([NAN, 7.0, -1.0]), 0, 0, 0, 0, 0, 0),
        cmd(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 30, NAN, 0, 0, 0, 0, 0),
        cmd(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0, 0, 0, 0, 0, 0, 0),
        cmd(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, 9999, 0, 0, 0, 0, 0, 0),
        cmd(1, 1, rng.randrange(30000, 40000), 0, bad, bad, 0, 0, 0, 0, 0),
        M.MAVLink_command_int_message(1, 1, 0, M.MAV_CMD_INJECT_FAILURE, 0, 0, 101, 5, 2, NAN,
                                      0, 0, 0),
        M.MAVLink_param_set_message(1, 1, rng.choice([b"SIM_MOT1_LOSS", b"SIM_MOT3_LOSS"]),
                                    rng.choice([NAN, INF, 1.5, -0.5]), 9),
        M.MAVLink_param_set_message(1, 1, b"SIM_PAUSE_AT", rng.choice([NAN, -INF, 1e9]), 9),
        M.MAVLink_param_set_message(1, 1, b"SIM_SPEED", rng.choice([NAN, 0.0, 5000.0]), 9),
        M.MAVLink_param_set_message(1, 1, b"SIM_TIMEOUT_MS", rng.choice([NAN, 0.1, 1e6]), 9),
        M.MAVLink_param_set_message(1, 1, b"SIM_LOCKSTEP", rng.choice([0.5, NAN, 2.0]), 9),
        M.MAVLink_param_set_message(1, 1, rng.choice([b"SIM_TIME", b"SIM_DT"]), 1.0, 9),
        M.MAVLink_param_set_message(1, 1, rng.choice([b"NN_LAMBDA1", b"NN_MU1", b"NN_THETA"]),
                                    rng.choice([NAN, INF, -INF]), 9),
        M.MAVLink_param_set_message(1, 1, rng.choice([b"NO_SUCH_PARAM", b"X", b"SIM_MOT9_LOSS",
                                                      b"\xff\xfe\x00junk"]), 0.1, 9),
        M.MAVLink_set_attitude_target_message(0, 1, 1, 0, [NAN, 0, 0, 0], 0, 0, 0, 0.5),
        M.MAVLink_set_attitude_target_message(0, 1, 1, 0, [math.cos(0.7), math.sin(0.7), 0, 0],
                                              0, 0, 0, 0.5),          # roll 1.4 rad > 1 rad
        M.MAVLink_set_attitude_target_message(0, 1, 1, 0, [1, 0, 0, 0], INF, 0, 0, 0.5),
        M.MAVLink_set_attitude_target_message(0, 1, 1, 0, [0, 0, 0, 0], 0, 0, 0, 0.5),
        M.MAVLink_hil_actuator_controls_message(rng.randrange(0, 2**40),
                                                [NAN, INF, -1.0, 2.0] + [0.0] * 12, 129, 1),
        M.MAVLink_hil_state_quaternion_message(rng.randrange(0, 2**40), [NAN, 0, 0, 0], INF,
                                               0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0),
        M.MAVLink_param_request_read_message(1, 1, b"NO_SUCH", -1),
        M.MAVLink_param_request_read_message(1, 1, b"", 100000 % 32768),
    ]
    return rng.choice(choices)


def invalid_datagram(rng):
    """(bytes, kind) of a datagram that is not a valid MAVLink frame."""
    k = rng.randrange(7)
    good = _v2(refused_messages(rng))
    if k == 0:
        return rng.randbytes(rng.randrange(1, 300)), "random"
    if k == 1:
        return b"", "empty"
    if k == 2:
        return rng.randbytes(rng.randrange(1500, 4000)), "oversize"
    if k == 3:
        return good[:rng.randrange(1, len(good) - 1)], "truncated"
    if k == 4:
        b = bytearray(good)
        i = rng.randrange(10, len(b))
        b[i] ^= 1 << rng.randrange(8)
        return bytes(b), "badcrc"
    if k == 5:   # a message id the dialect does not have (valid framing, any CRC)
        payload = rng.randbytes(rng.randrange(1, 40))
        hdr = struct.pack("<BBBBBBB", 0xFD, len(payload), 0, 0, 0, 42, 191)
        mid = rng.randrange(60000, 2**24)
        return hdr + mid.to_bytes(3, "little") + payload + b"\x00\x00", "unknown"
    b = bytearray(_v1(refused_messages(rng)))   # MAVLink 1 with a broken CRC
    b[-1] ^= 0xFF
    return bytes(b), "v1badcrc"


class HeldFlight(Flight):
    """The flight waits at its fault step (t = 1.5 s, paused) until the fuzzer is done and the
    processes have read everything, so what is counted does not depend on the machine's speed
    (the fuzz runs from t = 50 ms while flying, and on while paused there)."""

    fuzzer = None

    def _drive(self, d):
        inject = d.inject

        def held_inject(ev):
            end = time.monotonic() + 60
            while not self.fuzzer.done.is_set() and time.monotonic() < end:
                d.pump(0.05)
            # the processes have read every datagram (the kernel's queues are empty), then one
            # command answered: the vehicle has handled what it read before it
            self.fuzzer.kernel_drops = wait_read(self.fuzzer.ports.values(), pump=lambda: d.pump(0.02))
            # the counters go out at 1 Hz of wall time (NAMED_VALUE_INT): held past one more
            # publication after the last datagram was read, however fast the flight flies (a
            # whole flight can now take less than a second)
            end = time.monotonic() + 1.2
            while time.monotonic() < end:
                d.pump(0.05)
            return inject(ev)
        d.inject = held_inject
        return super()._drive(d)


class Fuzzer(threading.Thread):
    def __init__(self, flight, gcs_sock, seed=20260):
        super().__init__(daemon=True)
        self.flight, self.gcs_sock = flight, gcs_sock
        self.rng = random.Random(seed)
        self.sent: dict[str, dict[str, int]] = {}
        self.replies: list = []
        self.sim_ns_at = []
        self.ports: dict[str, int] = {}      # target -> the port of the socket it reaches
        self.kernel_drops: dict[int, int] = {}   # port -> datagrams the kernel dropped
        self.error = None
        self.done = threading.Event()

    def _send(self, sock, addr, target, data, kind):
        try:
            sock.sendto(data, addr)
        except OSError:   # e.g. EMSGSIZE never happens under 64 KiB; keep going anyway
            return
        t = self.sent.setdefault(target, {})
        t[kind] = t.get(kind, 0) + 1

    def run(self):
        try:
            self._run()
        except Exception as e:   # pragma: no cover - reported by the test
            self.error = e
        finally:
            self.done.set()

    def _run(self):
        f = self.flight
        while not hasattr(f, "sink") or "controller" not in f.sink.hello \
                or f.sink.sim_ns < 50_000_000:   # the flight is stepping (t >= 50 ms)
            time.sleep(0.005)
        urls = f.sink.hello["vehicle"]["urls"]
        ctl_addr = f.sink.hello["controller"]["bound"].rsplit(":", 1)
        cmd = ("127.0.0.1", int(urls["cmd"].rsplit(":", 1)[1]))
        sim = ("127.0.0.1", int(urls["sim"].rsplit(":", 1)[1]))
        ctl = (ctl_addr[0], int(ctl_addr[1]))
        self.ports = {"cmd": cmd[1], "sim": sim[1], "ctl": ctl[1]}
        # the vehicle's GCS-link socket: where its telemetry comes from
        self.gcs_sock.settimeout(5)
        _, gcs_vehicle = self.gcs_sock.recvfrom(65536)
        self.ports["gcs"] = gcs_vehicle[1]
        me = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        me.bind(("127.0.0.1", 0))
        me.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.me = me
        rx = threading.Thread(target=self._collect, args=(me,), daemon=True)
        rx.start()
        rng = self.rng
        targets = [("cmd", me, cmd), ("gcs", self.gcs_sock, gcs_vehicle), ("sim", me, sim),
                   ("ctl", me, ctl)]
        self.sim_ns_at.append(f.sink.sim_ns)
        for i in range(PER_TARGET):
            for name, sock, addr in targets:
                if rng.random() < 0.5:
                    self._send(sock, addr, name, _v2(refused_messages(rng)), "refused")
                elif rng.random() < 0.1:
                    self._send(sock, addr, name, _v1(refused_messages(rng)), "v1refused")
                else:
                    data, kind = invalid_datagram(rng)
                    self._send(sock, addr, name, data, kind)
            # foreign valid frames at the vehicle's GCS-link socket (not from its GCS)
            if i % 10 == 0:
                self._send(me, gcs_vehicle, "gcs_foreign", _v2(refused_messages(rng)), "refused")
            if i % 4 == 3:
                time.sleep(0.001)   # paced: the vehicle reads 64 datagrams per link per 5 ms
        self.sim_ns_at.append(f.sink.sim_ns)

    def _collect(self, sock):
        rx = M.MAVLink(None)
        rx.robust_parsing = True
        sock.settimeout(0.5)
        while True:
            try:
                data, _ = sock.recvfrom(65536)
            except socket.timeout:
                continue
            except OSError:
                return
            for m in rx.parse_buffer(data) or []:
                if m.get_msgId() >= 0:
                    self.replies.append(m)


@pytest.fixture(scope="module")
def fuzzed(tmp_path_factory):
    d = tmp_path_factory.mktemp("robust_fuzz")
    path = write_scenario(d, duration=3.0, fault_t=1.5)
    clean = run_flights(str(path), [LAW], out=str(d / "clean"), gcs="none", quiet=True,
                        progress=False, report=False)
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    gcs.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
    sc = load_scenario(path)
    f = HeldFlight(path, sc, LAW, "tuned", d / "fuzz" / sc.name, gcs=f"udpout:127.0.0.1:"
               f"{gcs.getsockname()[1]}", quiet=True, progress=False)
    fz = Fuzzer(f, gcs)
    f.fuzzer = fz
    fz.start()
    t0 = time.monotonic()
    mcap = f.fly()
    wall = time.monotonic() - t0
    fz.join(timeout=30)
    # what the ground station got (telemetry with the counters) until the end
    gcs_msgs = []
    rx = M.MAVLink(None)
    rx.robust_parsing = True
    gcs.settimeout(0.05)
    try:
        while True:
            data, _ = gcs.recvfrom(65536)
            gcs_msgs.extend(m for m in rx.parse_buffer(data) or [] if m.get_msgId() >= 0)
    except (socket.timeout, OSError):
        pass
    gcs.close()
    from quadftc_sitl.recording.flightlog import load_flight
    return {"clean": clean["logs"][LAW], "log": load_flight(mcap)[0], "mcap": mcap,
            "fuzzer": fz, "gcs": gcs_msgs, "wall": wall, "flight": f}


def test_fuzz_ran_during_the_flight(fuzzed):
    fz = fuzzed["fuzzer"]
    assert fz.error is None, fz.error
    total = sum(sum(t.values()) for t in fz.sent.values())
    assert total >= 4 * PER_TARGET
    start, end = fz.sim_ns_at
    assert 0 < start < 1_000_000_000 and end <= 1_500_000_000   # while flying (and held)
    print(f"fuzz: {total} datagrams in a {fuzzed['wall']:.1f} s flight, "
          f"sim {start * 1e-9:.2f}..{end * 1e-9:.2f} s; {fz.sent}")


def test_flight_unchanged_and_nothing_bad_reached_a_motor(fuzzed):
    log = fuzzed["log"]
    assert_same_flight(fuzzed["clean"], log)          # tolerance 0
    st = stats_of(fuzzed["mcap"])
    assert st["exit_codes"] == {"vehicle": 0, "controller": 0}
    v, c = st["vehicle"], st["controller"]
    assert v["steps"] == c["steps"] == 3000
    assert v["handler_errors"] == 0 and c["handler_errors"] == 0
    assert v["refused"] == 0                        # no unusable motor command arrived
    assert np.isfinite(log.motors).all()
    assert st["errors"] == []


def test_every_invalid_datagram_counted(fuzzed):
    fz = fuzzed["fuzzer"]
    st = stats_of(fuzzed["mcap"])
    vd, cd = st["vehicle"]["drops"], st["controller"]["drops"]
    # the controller and the vehicle's sim port only talk to each other: all foreign
    for drops, target in ((cd["sim_ctl"], "ctl"), (vd["sim"], "sim")):
        n, lost = sum(fz.sent[target].values()), fz.kernel_drops[fz.ports[target]]
        if drops.get("peer_takeovers"):
            # the controller was silent past --ctl-timeout-ms (a starved process on a loaded
            # machine) and the fuzzer's address took the sim port over, as designed: its
            # datagrams were then parsed, so counted by reason, and never more than were sent
            counted = sum(v for k, v in drops.items() if k != "peer_takeovers")
            assert counted <= n, (drops, n)
            continue
        assert set(drops) == {"foreign"} and n - lost <= drops["foreign"] <= n, (drops, lost)
    # the command port: every datagram that is not a valid frame, once, by reason; a
    # datagram the kernel dropped (receive buffer full on a loaded machine: it says how many)
    # never reached the vehicle, so those are the only slack
    for link, target in (("cmd", "cmd"), ("gcs", "gcs")):
        sent = fz.sent[target]
        invalid = sum(n for k, n in sent.items() if k not in ("refused", "v1refused"))
        lost = fz.kernel_drops[fz.ports[target]]
        counted = sum(vd[link].values()) - vd[link].get("foreign", 0)
        assert invalid - lost <= counted <= invalid, (link, vd, sent, lost)
        assert vd[link].get("unknown", 0) == sent.get("unknown", 0)
        assert vd[link].get("crc", 0) >= sent.get("badcrc", 0) // 2
    n, lost = sum(fz.sent["gcs_foreign"].values()), fz.kernel_drops[fz.ports["gcs"]]
    assert n - lost <= vd["gcs"].get("foreign", 0) <= n
    # published: NAMED_VALUE_INT per reason and SYS_STATUS errors_comm on the GCS link
    nv = {}
    for m in fuzzed["gcs"]:
        if m.get_type() == "NAMED_VALUE_INT":
            nv[m.name] = m.value
    assert nv.get("rx_junk", 0) > 0 and nv.get("rx_unknown", 0) > 0
    assert nv.get("rx_foreign", 0) > 0 and nv.get("denied", 0) > 0
    assert nv.get("c_foreign", 0) > 0                 # the controller's, relayed
    errs = [m.errors_comm for m in fuzzed["gcs"] if m.get_type() == "SYS_STATUS"]
    assert errs and max(errs) > 0
    assert_recording_complete(fuzzed["mcap"])


def test_refusals_answered(fuzzed):
    replies = fuzzed["fuzzer"].replies
    acks = [m for m in replies if m.get_type() == "COMMAND_ACK"]
    assert len(acks) > 100
    assert all(a.result in (M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED,
                            M.MAV_RESULT_FAILED) for a in acks)
    assert {M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED} <= {a.result for a in acks}
    texts = [m.text for m in replies if m.get_type() == "STATUSTEXT"]
    assert any("denied" in t for t in texts) and any("not set" in t for t in texts)
    assert any("unknown parameter" in t for t in texts)
    pv = [m for m in replies if m.get_type() == "PARAM_VALUE"]
    assert pv
    for p in pv:   # old values came back: finite, in range
        assert math.isfinite(p.param_value), p
        if p.param_id.startswith("SIM_MOT"):
            assert p.param_value in (0.0, np.float32(0.2))
        if p.param_id == "SIM_LOCKSTEP":
            assert p.param_value == 1.0
