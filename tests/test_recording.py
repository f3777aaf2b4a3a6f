"""Tests for quadftc_sitl.recording (real files in tmp_path, UDP on 127.0.0.1)."""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import jsonschema
import pytest

# Plain `pytest` (not `python -m pytest`) does not put the repo root on
# sys.path while the package is not installed; make this file self-sufficient.
REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from mcap.reader import make_reader
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from quadftc_sitl.recording.logtools import LogError, check, iter_frames, recover
from quadftc_sitl.recording.exports import export_csv, export_tlog, replay
from quadftc_sitl.recording.recorder import FlightRecorder
from quadftc_sitl.recording.schemas import message_schema, message_to_json

KEY = bytes(range(1, 33))
GARBAGE = [b"\x00\x01\x02hello not mavlink", b"\xfd\x30\x00\x00garbage that starts like MAVLink 2", b""]


def _mav(sysid: int = 1) -> mavlink.MAVLink:
    return mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)


def synthetic_frames(n: int = 300) -> list[tuple[str, str, bytes]]:
    """(link, direction, raw) of several message types, garbage and SETUP_SIGNING."""
    gcs, veh = _mav(255), _mav(1)
    out = []
    for i in range(n):
        k = i % 6
        if k == 0:
            out.append(("gcs", "tx", gcs.heartbeat_encode(6, 8, 0, 0, 4).pack(gcs)))
        elif k == 1:
            out.append(("sim", "rx", veh.attitude_encode(i, 0.01 * i, -0.02 * i, float("nan"), 0.1, 0.2, 0.3).pack(veh)))
        elif k == 2:
            out.append(
                ("sim", "rx", veh.hil_state_quaternion_encode(i, [1, 0, 0, 0], 0.1, 0.2, 0.3, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11).pack(veh))
            )
        elif k == 3:
            controls = [0.25 * (j % 4) for j in range(16)]
            controls[15] = float("inf")
            out.append(("sim", "tx", gcs.hil_actuator_controls_encode(i, controls, 1, 0).pack(gcs)))
        elif k == 4:
            out.append(("gcs", "rx", veh.command_long_encode(255, 0, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(veh)))
        else:
            # MAVLink 1 frame too: the recorder must handle both
            out.append(("gcs", "tx", gcs.heartbeat_encode(6, 8, 0, 0, 4).pack(gcs, force_mavlink1=True)))
    for j, g in enumerate(GARBAGE):
        out.insert(50 + 40 * j, ("gcs", "rx", g))
    out.insert(120, ("gcs", "tx", gcs.setup_signing_encode(1, 1, list(KEY), 123456).pack(gcs)))
    return out


def record(path: Path, frames, dt_ns: int = 1_000_000, wall_dt_ns: int | None = None, **kw) -> FlightRecorder:
    wall0 = time.time_ns()
    with FlightRecorder(path, **kw) as rec:
        rec.add_metadata("scenario", {"name": "unit-test", "seed": "42"})
        rec.add_attachment("vehicle.toml", b"mass = 1.2\n", "application/toml")
        for i, (link, direction, raw) in enumerate(frames):
            wall = None if wall_dt_ns is None else wall0 + i * wall_dt_ns
            rec.frame(link, direction, raw, i * dt_ns, wall)
        rec.json("/controller/state", {"s": [0.1, float("nan")], "mode": "nominal"}, 5 * dt_ns)
    return rec


def read_all(path: Path):
    with open(path, "rb") as f:
        r = make_reader(f)
        return list(r.iter_messages(log_time_order=False)), list(r.iter_metadata()), list(r.iter_attachments())


@pytest.fixture(scope="module")
def frames():
    return synthetic_frames()


@pytest.fixture(scope="module")
def recorded(tmp_path_factory, frames):
    path = tmp_path_factory.mktemp("rec") / "flight.mcap"
    rec = record(path, frames)
    return path, rec


# ------------------------------------------------------------------ recorder


def test_raw_frames_identical_and_in_order(recorded, frames):
    path, _ = recorded
    got = [(lk, d, raw) for _, _, lk, d, raw in iter_frames(path)]
    expected = [(lk, d, raw) for lk, d, raw in frames]
    signing_idx = 120
    assert len(got) == len(expected)
    for i, (g, e) in enumerate(zip(got, expected)):
        if i == signing_idx:
            continue  # blanked, checked below
        assert g == e, f"frame {i} differs"
    # topics and log times
    msgs, _, _ = read_all(path)
    raw_topics = {ch.topic for _, ch, _ in msgs if ch.message_encoding == "mavlink"}
    assert raw_topics == {"/gcs/tx/raw", "/gcs/rx/raw", "/sim/rx/raw", "/sim/tx/raw"}
    assert [t for t, *_ in iter_frames(path)] == [i * 1_000_000 for i in range(len(frames))]


def test_json_messages_validate_and_match(recorded, frames):
    path, rec = recorded
    msgs, metadata, attachments = read_all(path)
    seen = {}
    for schema, ch, m in msgs:
        if ch.message_encoding != "json" or ch.topic.startswith("/controller"):
            continue
        assert schema.encoding == "jsonschema"
        doc = json.loads(m.data)
        jsonschema.validate(doc, json.loads(schema.data))
        seen.setdefault(ch.topic, []).append(doc)
    assert set(seen) == {
        "/gcs/tx/HEARTBEAT",
        "/gcs/tx/SETUP_SIGNING",
        "/sim/rx/ATTITUDE",
        "/sim/rx/HIL_STATE_QUATERNION",
        "/sim/tx/HIL_ACTUATOR_CONTROLS",
        "/gcs/rx/COMMAND_LONG",
    }
    att = seen["/sim/rx/ATTITUDE"][3]
    assert att["time_boot_ms"] == 3 * 6 + 1 and "yaw" not in att  # NaN scalar: left out
    assert math.isclose(att["roll"], 0.19, rel_tol=1e-6)
    assert seen["/sim/tx/HIL_ACTUATOR_CONTROLS"][0]["controls"][15] is None
    assert len(seen["/gcs/tx/HEARTBEAT"]) == 100  # MAVLink 1 and 2 heartbeats
    assert seen["/gcs/rx/COMMAND_LONG"][0]["command"] == 400
    # counts, undecodable, metadata, attachment, free-form JSON channel
    assert rec.counts["/gcs/rx/raw"] == 50 + len(GARBAGE)
    assert rec.undecodable["/gcs/rx/raw"] == len(GARBAGE)
    assert any(md.name == "scenario" and md.metadata["seed"] == "42" for md in metadata)
    assert attachments[0].name == "vehicle.toml" and attachments[0].data == b"mass = 1.2\n"
    ctrl = [json.loads(m.data) for _, ch, m in msgs if ch.topic == "/controller/state"]
    assert ctrl == [{"s": [0.1, None], "mode": "nominal"}]


def test_signing_key_blanked(recorded, frames):
    path, _ = recorded
    original = frames[120][2]
    assert KEY in original
    raws = [raw for *_, raw in iter_frames(path, "gcs", "tx")]
    blanked = [r for r in raws if len(r) == len(original) and r[:10] == original[:10]]
    assert len(blanked) == 1
    assert KEY not in blanked[0] and bytes(32) in blanked[0]
    # nothing else changed in that frame
    assert blanked[0][:20] == original[:20] and blanked[0][52:] == original[52:]
    msgs, _, _ = read_all(path)
    (doc,) = [json.loads(m.data) for _, ch, m in msgs if ch.topic == "/gcs/tx/SETUP_SIGNING"]
    assert doc["secret_key"] == [0] * 32 and doc["initial_timestamp"] == 123456


def test_corrupt_signing_frame_blanked_too(tmp_path):
    gcs = _mav(255)
    raw = bytearray(gcs.setup_signing_encode(1, 1, list(KEY), 1).pack(gcs))
    raw[-1] ^= 0xFF  # bad CRC: does not decode, but must not leak the key
    with FlightRecorder(tmp_path / "s.mcap") as rec:
        rec.frame("gcs", "tx", bytes(raw), 0)
    ((*_, stored),) = list(iter_frames(tmp_path / "s.mcap"))
    assert rec.undecodable["/gcs/tx/raw"] == 1
    assert KEY not in stored and stored[:20] == raw[:20] and stored[52:] == raw[52:]


def _foxglove_parsable(schema: dict) -> None:
    """The rules of Foxglove's JSON-schema reader (mcap-support
    parseJsonSchema): object root; each field one string type; arrays need
    an items schema with one string type."""
    assert schema["type"] == "object"
    for name, field in schema["properties"].items():
        assert field["type"] in ("boolean", "string", "number", "integer", "object", "array"), name
        if field["type"] == "array":
            assert field["items"]["type"] in ("boolean", "string", "number", "integer", "object"), name


def test_schema_for_every_common_message():
    # every dialect message gets a valid, Foxglove-readable schema
    for cls in mavlink.mavlink_map.values():
        schema = message_schema(cls.msgname)
        jsonschema.Draft202012Validator.check_schema(schema)
        _foxglove_parsable(schema)
    m = mavlink.MAVLink_statustext_message(6, b"hello", 0, 0)
    doc = message_to_json(m)
    assert doc["text"] == "hello"
    jsonschema.validate(doc, message_schema("STATUSTEXT"))


def test_frame_never_raises_and_close_idempotent(tmp_path):
    rec = FlightRecorder(tmp_path / "x.mcap")
    rec.frame("gcs", "rx", b"\xfe\x09", 0)  # truncated MAVLink 1 header
    rec.frame("gcs", "rx", bytearray(b"\xfd" * 300), 1)
    rec.frame("gcs", "rx", _mav().heartbeat_encode(1, 2, 3, 4, 5).pack(_mav()), 2)
    rec.close()
    rec.close()
    rec.frame("gcs", "rx", b"after close", 3)  # ignored
    res = check(tmp_path / "x.mcap")
    assert res.channel_counts["/gcs/rx/raw"] == 3
    assert res.channel_counts["/gcs/rx/HEARTBEAT"] == 1  # the garbage did not swallow it


# ------------------------------------------------------------------ check / recover


def test_check_complete(recorded, frames):
    path, rec = recorded
    res = check(path)
    assert res.complete and res.summary and res.indexed and res.error is None
    assert res.channel_counts == rec.counts
    assert res.message_count == sum(rec.counts.values())
    assert res.start_ns == 0 and res.end_ns == (len(frames) - 1) * 1_000_000
    assert res.library == "quadftc-sitl"


def test_check_truncated_and_recover(tmp_path, frames):
    path = tmp_path / "big.mcap"
    # small chunks so that truncation leaves several complete chunks
    record(path, frames * 4, chunk_size=4096)
    data = path.read_bytes()
    total = check(path).channel_counts
    last = None
    for cut in (len(data) // 4, len(data) // 2, len(data) - 100, len(data) - 1):
        t = tmp_path / f"cut{cut}.mcap"
        t.write_bytes(data[:cut])
        with pytest.raises(LogError, match="unfinished.*recover") as ei:
            check(t)
        assert str(t) in str(ei.value)
        partial = check(t, require_complete=False)
        assert not partial.complete and partial.error and partial.message_count > 0
        out = tmp_path / f"rec{cut}.mcap"
        res = recover(t, out)
        assert res.complete and res.indexed
        assert res.message_count >= partial.message_count - 0  # everything readable survived
        assert all(res.channel_counts.get(k, 0) <= v for k, v in total.items())
        if last is not None:
            assert res.message_count >= last
        last = res.message_count
        # survivors are a byte-identical prefix of the raw frames
        got = [raw for *_, raw in iter_frames(out)]
        want = [raw for *_, raw in iter_frames(path)][: len(got)]
        assert got == want
        # iter_frames streams the unfinished file too
        assert [raw for *_, raw in iter_frames(t)] == got
        _, md, att = read_all(out)
        assert any(m.name == "scenario" for m in md) and any(m.name == "quadftc.recovery" for m in md)
        assert att and att[0].name == "vehicle.toml"


def test_check_bad_files(tmp_path, recorded):
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    notmcap = tmp_path / "notes.mcap"
    notmcap.write_text("hello, I am a text file\n" * 10)
    header_only = tmp_path / "header.mcap"
    header_only.write_bytes(recorded[0].read_bytes()[:60])
    for p, pattern in [
        (empty, "empty file"),
        (notmcap, "not an MCAP file"),
        (header_only, "holds no messages"),
        (tmp_path / "missing.mcap", "cannot open"),
    ]:
        with pytest.raises(LogError, match=pattern) as ei:
            check(p)
        assert str(p) in str(ei.value)
    with pytest.raises(LogError, match="nothing recoverable"):
        recover(header_only, tmp_path / "out.mcap")
    with pytest.raises(LogError, match="not an MCAP"):
        recover(notmcap, tmp_path / "out.mcap")
    # no messages but complete
    nomsg = tmp_path / "nomsg.mcap"
    FlightRecorder(nomsg).close()
    with pytest.raises(LogError, match="holds no messages"):
        check(nomsg)


CHILD = textwrap.dedent(
    """
    import sys, time
    from pymavlink.dialects.v20 import common as mavlink
    from quadftc_sitl.recording.recorder import FlightRecorder
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    rec = FlightRecorder(sys.argv[1], flush_interval_s=0.2)
    n = 0
    flushes = rec.flush_count
    while True:
        raw = mav.attitude_encode(n, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0).pack(mav)
        rec.frame("gcs", "tx", raw, n * 1000000)
        n += 1
        if rec.flush_count != flushes:
            flushes = rec.flush_count
            print(n, flush=True)
        if n % 50 == 0:
            time.sleep(0.005)
    """
)


def test_sigkill_then_recover(tmp_path):
    path = tmp_path / "killed.mcap"
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], stdout=subprocess.PIPE, text=True, env=env)
    lines: list[tuple[float, int]] = []

    def reader():
        for line in child.stdout:
            lines.append((time.monotonic(), int(line)))

    th = threading.Thread(target=reader, daemon=True)
    th.start()
    deadline = time.monotonic() + 30
    # the child prints its flush counter at each flush (every 0.2 s): killed after its fifth,
    # so some flushes are well before the kill (its own events, not a guess at its speed)
    while len(lines) < 5 and child.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert len(lines) >= 5, (lines, child.poll())
    kill_t = time.monotonic()
    child.send_signal(signal.SIGKILL)
    child.wait(5)
    th.join(5)
    assert len(lines) >= 3, lines
    with pytest.raises(LogError, match="unfinished"):
        check(path)
    res = recover(path, tmp_path / "recovered.mcap")
    assert res.complete
    n = res.channel_counts["/gcs/tx/raw"]
    flushed = [c for t, c in lines if t <= kill_t - 0.3]
    assert n >= lines[-1][1], "lost frames that were flushed before the kill"
    assert flushed and n >= max(flushed)
    assert check(tmp_path / "recovered.mcap").complete
    times = [t for t, *_ in iter_frames(tmp_path / "recovered.mcap")]
    assert times == [i * 1_000_000 for i in range(n)]  # a clean prefix, nothing missing


# ------------------------------------------------------------------ exports


def test_tlog_roundtrip(recorded, frames, tmp_path):
    path, _ = recorded
    out = tmp_path / "gcs_tx.tlog"
    n = export_tlog(path, out, link="gcs", direction="tx")
    conn = mavutil.mavlink_connection(str(out))
    got = []
    while True:
        m = conn.recv_match()
        if m is None:
            break
        if m.get_type() != "BAD_DATA":
            got.append((m.get_type(), m.to_dict()))
    conn.close()
    parser = mavlink.MAVLink(None)
    expected = []
    for lk, d, raw in frames:
        if (lk, d) != ("gcs", "tx") or raw[:1] == b"\xfd" and raw[7:10] == b"\x00\x01\x00":
            continue  # other links; SETUP_SIGNING (blanked, left out of the tlog)
        m = parser.parse_char(raw)
        expected.append((m.get_type(), m.to_dict()))
    assert n == len(expected)
    assert got == expected
    assert conn.timestamp > 1e9  # Unix wall time, not simulated time


def test_csv_export(recorded, tmp_path):
    path, rec = recorded
    files = export_csv(path, tmp_path / "csv")
    att = Path(files["/sim/rx/ATTITUDE"])
    assert att.name == "sim__rx__ATTITUDE.csv"
    lines = att.read_text().splitlines()
    assert lines[0] == "log_time_s,wall_time,time_boot_ms,roll,pitch,yaw,rollspeed,pitchspeed,yawspeed"
    assert len(lines) == 1 + rec.counts["/sim/rx/ATTITUDE"]
    assert lines[1].split(",")[5] == ""  # NaN yaw -> left out of the JSON -> empty
    hac = Path(files["/sim/tx/HIL_ACTUATOR_CONTROLS"]).read_text().splitlines()[0].split(",")
    assert hac[3:19] == [f"controls_{i}" for i in range(16)]
    assert "/controller/state" in files


def _replay_file(tmp_path, n, spacing_ns):
    """n ATTITUDE frames on gcs/tx recorded ``spacing_ns`` apart in wall time (10 ms apart in
    simulated time), interleaved with frames of another link that replay must leave out."""
    mav = _mav()
    path = tmp_path / "replay.mcap"
    frames = [mav.attitude_encode(i, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0).pack(mav) for i in range(n)]
    wall0 = time.time_ns()
    with FlightRecorder(path) as rec:
        for i, raw in enumerate(frames):
            rec.frame("gcs", "tx", raw, i * 10_000_000, wall0 + i * spacing_ns)
            rec.frame("sim", "rx", b"other link", i * 10_000_000, wall0 + i * spacing_ns)
    return path, frames


def test_replay_timing(tmp_path):
    """Over real UDP: every frame, in order, unchanged, and never early. Frame i is written at
    or after its deadline t_start + i spacing / speed, so the last one cannot arrive before
    (n - 1) spacing / speed after replay was called, however loaded the machine (a late
    replay is a figure of the machine, not of replay; the schedule itself is checked exactly
    on a simulated clock below)."""
    n, spacing_ns, speed = 40, 40_000_000, 4.0
    path, sent_frames = _replay_file(tmp_path, n, spacing_ns)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(3)
    port = sock.getsockname()[1]
    received: list[tuple[float, bytes]] = []

    def listen():
        try:
            while len(received) < n:
                data = sock.recv(4096)
                received.append((time.monotonic(), data))
        except socket.timeout:
            pass

    th = threading.Thread(target=listen)
    th.start()
    progress = []
    t_call = time.monotonic()
    count = replay(path, f"udpout:127.0.0.1:{port}", speed=speed, progress=lambda k, t: progress.append(k))
    th.join(5)
    sock.close()
    assert count == n and progress[-1] == n
    assert [d for _, d in received] == sent_frames
    expected = (n - 1) * spacing_ns / 1e9 / speed
    assert received[-1][0] - t_call >= expected, (received[-1][0] - t_call, expected)


class _SimClock:
    """A wall clock that only moves when slept on (or when a test stalls it)."""

    def __init__(self):
        self.t = 100.0
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.t

    def sleep(self, s: float) -> None:
        assert s > 0
        self.sleeps.append(s)
        self.t += s


def _replay_with_a_stall(tmp_path, n: int, stall_s: float):
    """Replay ``n`` frames recorded 40 ms apart at speed 4 (one every 10 ms) on a simulated
    clock, held up ``stall_s`` after frame 5 is sent: (ms after the first frame at which each
    frame went out, the clock)."""
    path, _ = _replay_file(tmp_path, n, 40_000_000)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    clk = _SimClock()
    t0 = clk.t
    sent_at = []

    def progress(k, log_t):
        sent_at.append(round((clk.t - t0) * 1000, 6))   # ms after the first frame
        if k == 6:
            clk.t += stall_s

    count = replay(path, f"udpout:127.0.0.1:{sock.getsockname()[1]}", speed=4.0,
                   progress=progress, clock=clk, sleep=clk.sleep)
    sock.close()
    assert count == n
    return sent_at, clk


def test_replay_schedule_on_a_simulated_clock(tmp_path):
    """The schedule exactly: recorded wall spacing 40 ms at speed 4 puts frame i at
    t0 + i * 10 ms. A 35 ms stall after frame 5 (the sender held up) does not shift the
    frames after it: deadlines are absolute, so frames 6-8, already due, go out at once and
    frame 9 is back on time at t0 + 90 ms (errors do not accumulate)."""
    n = 20
    sent_at, clk = _replay_with_a_stall(tmp_path, n, 0.035)
    stalled = 5 * 10 + 35                        # frame 5 sent at 50 ms, then a 35 ms stall
    want = [i * 10.0 for i in range(6)] + [float(stalled)] * 3 + [i * 10.0 for i in range(9, n)]
    assert sent_at == want
    assert len(clk.sleeps) == n - 1 - 3          # no sleep for frame 0 nor for the three late


def test_replay_long_stall_moves_the_clock_on_instead_of_bursting(tmp_path):
    """A stall longer than the pacer's slack (0.25 s; a slow first read, a loaded machine): the
    frames after it keep their spacing from where the replay is, instead of all going out at
    once to catch up with the recorded schedule."""
    n = 20
    sent_at, _ = _replay_with_a_stall(tmp_path, n, 0.5)   # frame 5 at 50 ms, then 500 ms held up
    # frame 6 was due at 60 ms and goes out at 550 ms, late by 490 ms: the clock moves on by
    # that, and every later frame keeps its 10 ms spacing after it
    assert sent_at == [i * 10.0 for i in range(6)] + [550.0 + (i - 6) * 10.0 for i in range(6, n)]


@pytest.mark.parametrize("to", ["udpout:no.such.host.invalid:14550", "udpout:127.0.0.1:0",
                                "nowhere-at-all"])
def test_replay_to_a_target_it_cannot_use_is_a_one_line_error(recorded, to):
    """A ground-station target that cannot be resolved or opened: one line naming it, exit 3
    (unusable), no traceback, and the flight file untouched."""
    path, _ = recorded
    before = path.read_bytes()
    r = subprocess.run([sys.executable, "-m", "quadftc_sitl.cli", "replay", str(path), "--to",
                        to, "--speed", "1000"], capture_output=True, text=True, timeout=60)
    assert r.returncode != 0, r.stdout
    assert "Traceback" not in r.stderr, r.stderr
    lines = [x for x in r.stderr.splitlines() if x.startswith("quadftc replay:")]
    assert len(lines) == 1 and to in lines[0], r.stderr
    assert path.read_bytes() == before


def test_replay_window(tmp_path, recorded):
    path, _ = recorded
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    # log times are i ms: the window [0.100 s, 0.200 s) holds frames 100..199
    want = [raw for t, _, lk, d, raw in iter_frames(path, "gcs", "tx") if 100_000_000 <= t < 200_000_000]
    count = replay(path, f"udpout:127.0.0.1:{port}", speed=1000, start_s=0.1, end_s=0.2)
    sock.settimeout(1)
    got = [sock.recv(4096) for _ in range(count)]
    sock.close()
    assert count == len(want) > 0 and got == want
