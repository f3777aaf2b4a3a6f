"""PX4's simulator link over TCP on compiled frames (core/wire.py, core/sensors.py,
link/transport.py StreamReader, link/px4link.py FastFrames): HIL_SENSOR and HIL_GPS are
pymavlink's bytes both ways, the vehicle's compiled sensor frame is the frame its pymavlink
path sends, the TCP stream read at any split gives pymavlink's messages, and a flight on the
compiled frames is the flight on pymavlink's to the bit (real sockets and processes on
127.0.0.1)."""
import math
import random
import socket
import struct
import time

import numpy as np
import pytest
from pymavlink.dialects.v10 import common as M1
from pymavlink.dialects.v20 import common as M

from quadftc_sitl.core import wire
from quadftc_sitl.link.transport import Endpoint, Tap, new_mav


def _f32(x):
    return struct.unpack("<f", struct.pack("<f", x))[0]


def _buffers():
    return (np.zeros(wire.MAV_MAX_FRAME, np.uint8), np.zeros(256, np.uint8),
            np.zeros(wire.N_HDR, np.int64))


def _sensor_args(rng, zeros=False):
    v = [0.0 if zeros else _f32(rng.uniform(-2000, 2000)) for _ in range(wire.N_SENSOR_FLOATS)]
    if zeros:   # the trailing fields zero: MAVLink 2 cuts the payload short
        return (rng.randrange(2**63), *v, 0, 0)
    return (rng.randrange(2**64), *v, rng.randrange(2**32), rng.randrange(256))


def _gps_args(rng, zeros=False):
    def z(v):
        return 0 if zeros else v
    return (rng.randrange(2**64) if not zeros else rng.randrange(2**20), z(rng.randrange(256)),
            *(z(rng.randrange(-2**31, 2**31)) for _ in range(3)),
            *(z(rng.randrange(2**16)) for _ in range(3)),
            *(z(rng.randrange(-2**15, 2**15)) for _ in range(3)), z(rng.randrange(2**16)),
            z(rng.randrange(256)), z(rng.randrange(256)), z(rng.randrange(2**16)))


def _gps_fields(args):
    """pymavlink's HIL_GPS constructor arguments -> core.wire's GP_* order."""
    (_t, fix, lat, lon, alt, eph, epv, vel, vn, ve, vd, cog, sats, gid, yaw) = args
    g = np.zeros(wire.N_GPS_FIELDS, np.int64)
    for idx, v in ((wire.GP_FIX, fix), (wire.GP_LAT, lat), (wire.GP_LON, lon),
                   (wire.GP_ALT, alt), (wire.GP_EPH, eph), (wire.GP_EPV, epv),
                   (wire.GP_VEL, vel), (wire.GP_VN, vn), (wire.GP_VE, ve), (wire.GP_VD, vd),
                   (wire.GP_COG, cog), (wire.GP_SATS, sats), (wire.GP_ID, gid),
                   (wire.GP_YAW, yaw)):
        g[idx] = v
    return g


def _u64(v):
    return v - (1 << 64) if v >> 63 else v


def _fields(m):
    """A message's fields by name (pymavlink's or a StreamMessage)."""
    names = M.mavlink_map[m.get_msgId()].fieldnames
    return {n: getattr(m, n) for n in names}


@pytest.mark.parametrize("which", ["sensor", "gps"])
def test_pack_is_pymavlinks_bytes_and_both_parse_it(which):
    rng = random.Random(which)
    buf, pay, h = _buffers()
    for i in range(300):
        zeros = i < 5
        sysid, compid, seq = rng.randrange(256), rng.randrange(256), i & 255
        mav = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        mav.seq = seq
        if which == "sensor":
            args = _sensor_args(rng, zeros)
            ref = bytes(M.MAVLink_hil_sensor_message(*args).pack(mav))
            n = wire.pack_sensor_frame(buf, pay, seq, sysid, compid, _u64(args[0]),
                                       np.array(args[1:14]), args[14], args[15])
        else:
            args = _gps_args(rng, zeros)
            ref = bytes(M.MAVLink_hil_gps_message(*args).pack(mav))
            n = wire.pack_gps_frame(buf, pay, seq, sysid, compid, _u64(args[0]),
                                    _gps_fields(args))
        assert bytes(buf[:n]) == ref
        if zeros:
            assert ref[1] < (wire.HIL_SENSOR_LEN if which == "sensor" else wire.HIL_GPS_LEN)
        # pymavlink reads ours, and ours reads pymavlink's (truncated payloads zero-extended)
        (m,) = new_mav(1, 1).parse_buffer(bytes(buf[:n]))
        assert m.get_seq() == seq and m.get_srcSystem() == sysid
        rb = np.zeros(wire.MAV_MAX_FRAME, np.uint8)
        rb[:len(ref)] = np.frombuffer(ref, np.uint8)
        if which == "sensor":
            v, ints = np.zeros(wire.N_SENSOR_FLOATS), np.zeros(2, np.int64)
            assert wire.parse_sensor_frame(rb, len(ref), pay, h, v, ints)
            assert v.tolist() == list(args[1:14]) and ints.tolist() == list(args[14:])
        else:
            g = np.zeros(wire.N_GPS_FIELDS, np.int64)
            assert wire.parse_gps_frame(rb, len(ref), pay, h, g)
            assert (g == _gps_fields(args)).all()
        assert (int(h[wire.H_TIME_HI]) << 32 | int(h[wire.H_TIME_LO])) == args[0]
        # a frame cut short, a bad CRC, another message's id: not read
        if which == "sensor":
            assert not wire.parse_sensor_frame(rb, len(ref) - 1, pay, h, v, ints)
            rb[len(ref) - 1] ^= 0xFF
            assert not wire.parse_sensor_frame(rb, len(ref), pay, h, v, ints)
            assert not wire.parse_gps_frame(rb, len(ref), pay, h, np.zeros(14, np.int64))
        else:
            rb[len(ref) - 2] ^= 0x01
            assert not wire.parse_gps_frame(rb, len(ref), pay, h, g)


# -- the stream: one TCP connection, read split at every offset ------------------------------
def _stream():
    """A stream as a simulator link may carry it: the four simulator messages (one with its
    payload cut short), a HEARTBEAT and a STATUSTEXT, garbage, a MAVLink 1 frame, a frame with a
    bad CRC, a signed frame (the link has no key: pymavlink's parser says what it says)."""
    rng = random.Random(16)
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)

    def pack(m):
        b = bytes(m.pack(mav))
        mav.seq = (mav.seq + 1) & 255
        return b
    q = [_f32(x) for x in (0.9, 0.1, -0.2, 0.3)]
    bad = bytearray(pack(M.MAVLink_hil_sensor_message(*_sensor_args(rng))))
    bad[-1] ^= 0x55
    v1 = M1.MAVLink(None, srcSystem=1, srcComponent=1)
    signer = M.MAVLink(None, srcSystem=1, srcComponent=1)
    signer.signing.secret_key = bytes(range(32))
    signer.signing.sign_outgoing = True
    signer.signing.link_id = 1
    signer.signing.timestamp = 1
    parts = [
        pack(M.MAVLink_hil_gps_message(*_gps_args(rng))),
        pack(M.MAVLink_hil_state_quaternion_message(123, q, 0.1, -0.2, 0.3, 1, 2, 3, 4, 5, 6,
                                                    0, 0, 0, 0, 7)),
        pack(M.MAVLink_hil_sensor_message(*_sensor_args(rng))),
        pack(M.MAVLink_hil_sensor_message(*_sensor_args(rng, zeros=True))),
        b"\x00garbage\x01",
        pack(M.MAVLink_hil_actuator_controls_message(
            2**40, [_f32(rng.random()) for _ in range(16)], 129, 1)),
        pack(M.MAVLink_heartbeat_message(2, 12, 129, 0, 4, 3)),
        bytes(bad),
        bytes(M1.MAVLink_heartbeat_message(2, 12, 129, 0, 4, 3).pack(v1)),
        bytes(M.MAVLink_heartbeat_message(2, 12, 129, 0, 4, 3).pack(signer)),
        pack(M.MAVLink_statustext_message(4, b"hello", 0, 0)),
        pack(M.MAVLink_hil_actuator_controls_message(
            7, [0.5] * 4 + [0.0] * 12, 129, 1)),
    ]
    return b"".join(parts)


def _expected(stream):
    out = [m for m in new_mav(1, 1).parse_buffer(stream) if m.get_msgId() >= 0]
    assert len(out) >= 9   # (the test's stream is what it says)
    return [(m.get_type(), _fields(m)) for m in out]


@pytest.fixture()
def tcp_pair():
    tap = Tap(None)
    ep = Endpoint("tcpin:127.0.0.1:0", "sim", tap)
    client = socket.create_connection(("127.0.0.1", ep.port), timeout=5)
    client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    deadline = time.monotonic() + 5
    while ep.sock is None and time.monotonic() < deadline:   # accepted on the first recv
        ep.recv(0)
    assert ep.sock is not None and ep.stream_reader() is not None
    yield ep, client, tap
    client.close()
    ep.close()


def _read(ep, want, timeout=2.0):
    got = []
    end = time.monotonic() + timeout
    while len(got) < want and time.monotonic() < end:
        if ep.wait(min(0.01, timeout)):
            got.extend(ep.recv(0))
    return got


def test_stream_split_at_every_offset_reads_as_pymavlink(tcp_pair):
    ep, client, tap = tcp_pair
    stream = _stream()
    want = _expected(stream)
    n_frames = 0
    for cut in range(len(stream) + 1):
        client.sendall(stream[:cut])
        got = _read(ep, 1, timeout=0.005) if cut else []
        client.sendall(stream[cut:])
        got += _read(ep, len(want) - len(got))
        assert [(m.get_type(), _fields(m)) for m in got] == want, cut
        assert ep.stream_reader().start == ep.stream_reader().end   # nothing left over
        n_frames += len(want)
    # every frame read is counted on the link (the compiled ones by take_frames)
    assert tap.counts_by_name()["sim/rx"] == n_frames


def test_stream_many_frames_in_one_read_and_byte_by_byte(tcp_pair):
    ep, client, _ = tcp_pair
    stream = _stream()
    want = _expected(stream)
    client.sendall(stream * 40)   # more than one call's rows (N_ROWS) in one go
    got = _read(ep, 40 * len(want))
    assert [(m.get_type(), _fields(m)) for m in got] == want * 40
    got = []
    for b in stream:
        client.sendall(bytes([b]))
        got += _read(ep, 1, timeout=0.001)
    got += _read(ep, len(want) - len(got))
    assert [(m.get_type(), _fields(m)) for m in got] == want


# -- the vehicle's compiled sensor frame against its pymavlink path --------------------------
def _px4_link(tmp_path, seed):
    from quadftc_sitl.link.px4link import Px4SimLink
    from quadftc_sitl.scenario import load_scenario
    from quadftc_sitl.sim import build_plant
    from test_px4_link import _scenario
    sc = load_scenario(_scenario(tmp_path, seed=seed, name=f"s{seed}"))
    plant = build_plant(sc)
    link = Px4SimLink("tcpin:127.0.0.1:0", Tap(None), 1, 1, None, plant, sc.dt_s)
    client = socket.create_connection(("127.0.0.1", link.ep.port), timeout=5)
    deadline = time.monotonic() + 5
    while link.ep.sock is None and time.monotonic() < deadline:
        link.ep.recv(0)
    return link, plant, client


def _recv_all(sock, n_frames):
    data = b""
    mav = new_mav(1, 1)
    msgs = []
    while len(msgs) < n_frames:
        chunk = sock.recv(65536)
        assert chunk
        data += chunk
        msgs += [m for m in mav.parse_buffer(chunk) or [] if m.get_msgId() >= 0]
    return data


def test_compiled_sensor_frame_is_the_pymavlink_frame(tmp_path):
    """Two links of one seed on two plants in one state: the compiled frame (FastFrames)
    and the pymavlink path (the link without it) send the same bytes, frame after frame, GPS
    and ground truth when due, for a vehicle flying and for one out of control."""
    fast, p1, c1 = _px4_link(tmp_path, 5)
    slow, p2, c2 = _px4_link(tmp_path, 5)
    assert fast.fast is not None
    slow.fast = None   # its general path: pymavlink's messages
    try:
        rng = np.random.default_rng(3)
        for k in range(60):
            if k == 40:   # out of control: fields saturate, never an exception
                for p in (p1, p2):
                    p.arrays.x[:] = [1e6, -1e6, -5e4, 1.0, -2.0, 3.0, 400.0, -400.0, -500.0,
                                     1e39, -9.0, 9.0]
            u = rng.uniform(0.2, 0.6, 4).tolist()
            for p in (p1, p2):
                p.step(u)
            if k % 7 == 0:   # the ground truth off and on again, as SET_MESSAGE_INTERVAL does
                for link in (fast, slow):
                    link.gt_interval_us = -1 if k % 14 == 0 else 0
            fast.send_state(p1)
            slow.send_state(p2)
            n = 1 + (fast.next_gps_us == p1.time_usec + fast.gps_every_us) + \
                (fast.gt_interval_us >= 0)
            a, b = _recv_all(c1, n), _recv_all(c2, n)
            assert a == b, k
        assert fast.ep.tap.counts_by_name() == slow.ep.tap.counts_by_name()
        # a state that is not finite: the compiled frame declines, the pymavlink path says so
        p1.arrays.x[0] = math.nan
        fast.gt_interval_us = 0
        with pytest.raises(ValueError):
            fast.send_state(p1)
    finally:
        for x in (c1, c2):
            x.close()
        fast.close()
        slow.close()


# -- a flight on the compiled frames is the flight on pymavlink's ------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("state", ["truth", "estimate"])
def test_flight_on_compiled_frames_equals_pymavlinks(tmp_path, monkeypatch, state):
    from quadftc_sitl.app.run import run_flights
    from test_px4_link import _scenario
    path = _scenario(tmp_path, seed=11)
    logs = {}
    for codec in ("fast", "pymavlink"):
        monkeypatch.setenv("QUADFTC_SIM_CODEC", codec)
        out = run_flights(str(path), ["nn_anftsmc"], out=str(tmp_path / codec), gcs="none",
                          quiet=True, progress=False, report=False, px4=state, steps=600)
        logs[codec] = out["logs"]["nn_anftsmc"]
    a, b = logs["fast"], logs["pymavlink"]
    assert len(a.t) == len(b.t) > 500
    for name in ("t", "attitude", "error", "motors", "losses"):
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    for k in a.internals:
        assert np.array_equal(a.internals[k], b.internals[k]), k
