"""The flight spool (recording/spool.py): raw records while flying, decoded channels afterwards.

* one flight recorded both ways at once (decoded in flight, as with --live, and spooled): the
  spool derived after the flight gives every channel of the in-flight file, message for message;
* a flight recorded the default way (spooled) holds the same deterministic channels as one
  decoded in flight, and no spool is left behind; its children wrote their spool files
  themselves (no frame reached the driver while flying), and the driver's own frames carry
  the vehicle's sim time as its shared tap state gives it (the fault command at its step);
* the spool derived while the flight flies (``Flight.trail``: a SCHED_IDLE thread) gives
  what it gives derived after the flight, message for message; the trailing merge fed the
  files piece by piece in any order gives the one-shot merge;
* a ``quadftc run`` killed with SIGKILL while flying loses at most the last second, and
  ``log recover`` rebuilds the decoded channels from the spool.
"""
import json
import re
import signal
import subprocess
import sys
import time
from collections import defaultdict

import pytest
from mcap.reader import make_reader

from _sitl import write_scenario
from quadftc_sitl.app.run import Flight
from quadftc_sitl.recording.logtools import LogError, check, recover
from quadftc_sitl.recording.recorder import FlightRecorder
from quadftc_sitl.recording.spool import derive, spool_dir
from quadftc_sitl.recording.wellknown import motors_of
from quadftc_sitl.scenario import load_scenario

LAW = "nn_anftsmc"


def channels(path) -> dict:
    """topic -> [(log_time, publish_time, data)] in file order, and each topic's schema."""
    out = defaultdict(list)
    schemas = {}
    with open(path, "rb") as f:
        for sch, ch, m in make_reader(f).iter_messages(log_time_order=False):
            out[ch.topic].append((m.log_time, m.publish_time, m.data))
            schemas[ch.topic] = (ch.message_encoding, dict(ch.metadata),
                                 (sch.name, sch.data) if sch is not None else None)
    return dict(out), schemas


FLIGHTS: dict = {}   # name -> the Flight that flew it


def fly(d, sc_path, inline: bool, keep_spool: bool, name: str, trail: bool = False):
    sc = load_scenario(sc_path)
    f = Flight(sc_path, sc, LAW, "tuned", d / name, gcs="udpout:127.0.0.1:9", quiet=True,
               progress=False)
    f.inline, f.keep_spool, f.trail = inline, keep_spool, trail
    FLIGHTS[name] = f
    return f.fly(), sc


@pytest.fixture(scope="module")
def both(tmp_path_factory):
    d = tmp_path_factory.mktemp("spool")
    path = write_scenario(d, duration=1.0)
    mcap, sc = fly(d, path, inline=True, keep_spool=True, name="both")
    derived = d / "derived.mcap"
    rec = FlightRecorder(derived, motors=motors_of(sc.vehicle))
    try:
        derive(spool_dir(mcap), rec)
    finally:
        rec.close()
    spooled, _ = fly(d, path, inline=False, keep_spool=False, name="spooled")
    return mcap, derived, spooled


def _derived(spool, out, sc):
    rec = FlightRecorder(out, motors=motors_of(sc.vehicle))
    try:
        derive(spool, rec)
    finally:
        rec.close()
    return out


def test_derived_while_flying_equals_derived_after(tmp_path):
    path = write_scenario(tmp_path, duration=1.0)
    mcap, sc = fly(tmp_path, path, inline=False, keep_spool=True, name="trail", trail=True)
    after = _derived(spool_dir(mcap), tmp_path / "after.mcap", sc)
    a, sa = channels(mcap)
    b, sb = channels(after)
    assert set(a) == set(b) and "/controller/internals" in a
    for topic in a:
        assert a[topic] == b[topic], topic
        assert sa[topic] == sb[topic], topic
    with open(mcap, "rb") as f:
        st = {m.name: m.metadata for m in make_reader(f).iter_metadata()}["quadftc.link.stats"]
    # how much was done while flying depends on the machine (none if no core was ever idle)
    assert int(st["derive_trailed"]) >= 0 and float(st["derive_s"]) >= 0


def test_trailing_merge_fed_piecewise_equals_one_shot(both, tmp_path):
    """The Deriver over files that grow in random pieces (records cut anywhere, the sources
    appended in random order, the driver's bound its next record's time as the run gives it)
    emits exactly the one-shot merge."""
    import random

    from quadftc_sitl.link.transport import REC_HEADER
    from quadftc_sitl.recording.spool import SOURCES, Deriver
    inflight, _, _ = both
    src = spool_dir(inflight)
    sc = load_scenario(inflight.parents[1] / "robust.toml")
    one = _derived(src, tmp_path / "one.mcap", sc)
    data = {s: (src / f"{s}.rec").read_bytes() for s in SOURCES}
    walls = {}
    for s, b in data.items():   # (offset, wall) of every record, for the driver's bound
        off, out = 0, []
        while off + REC_HEADER.size <= len(b):
            *_, wall, ln = REC_HEADER.unpack_from(b, off)
            out.append((off, wall))
            off += REC_HEADER.size + ln
        walls[s] = out
    assert all(walls.values())
    for seed in (1, 2):
        rng = random.Random(seed)
        d = tmp_path / f"grow{seed}"
        d.mkdir()
        files = {s: open(d / f"{s}.rec", "wb", buffering=0) for s in SOURCES}
        pos = dict.fromkeys(SOURCES, 0)
        rec = FlightRecorder(tmp_path / f"piecewise{seed}.mcap", motors=motors_of(sc.vehicle))
        der = Deriver(d, rec)
        emitted = 0
        while any(pos[s] < len(data[s]) for s in SOURCES):
            s = rng.choice([s for s in SOURCES if pos[s] < len(data[s])])
            n = rng.randint(1, 4000)
            files[s].write(data[s][pos[s]:pos[s] + n])
            pos[s] = min(len(data[s]), pos[s] + n)
            nxt = [w for o, w in walls["driver"] if o >= pos["driver"]]
            bounds = {"driver": nxt[0]} if nxt and rng.random() < 0.8 else {}
            der.read(closed=set(), bounds=bounds)
            emitted += der.emit()
        for f in files.values():
            f.close()
        der.read()
        emitted += der.emit()
        rec.close()
        assert emitted > 1000
        a, sa = channels(one)
        b, sb = channels(tmp_path / f"piecewise{seed}.mcap")
        assert set(a) == set(b)
        for topic in a:
            assert a[topic] == b[topic], (seed, topic)


def test_derived_after_the_flight_equals_decoded_in_flight(both):
    inflight, derived, _ = both
    a, sa = channels(inflight)
    b, sb = channels(derived)
    assert set(a) == set(b)
    assert len(a) > 20 and "/controller/internals" in a and "/sim/tx/HIL_STATE_QUATERNION" in a
    assert any(t.startswith("/vehicle/") or t.startswith("/tf") or "scene" in t for t in a)
    for topic in a:
        assert a[topic] == b[topic], topic   # every message: times and bytes
        assert sa[topic] == sb[topic], topic


def test_spooled_flight_same_deterministic_channels_no_spool_left(both):
    inflight, _, spooled = both
    assert not spool_dir(spooled).exists()
    res = check(spooled)
    assert res.complete
    a, _ = channels(inflight)
    b, _ = channels(spooled)
    # the controller's "flying" STATUSTEXT goes out at its first 0.2 s wall-clock tick after it
    # has stepped: in a 1 s lockstep flight it is there or not by the machine's speed
    wall_timed = {"/sim/rx/STATUSTEXT"}
    assert set(b) >= {t for t in a if not t.startswith("/gcs/") and t not in wall_timed}
    # lockstep is deterministic: the sim link's per-step messages and the controller's rows,
    # to the byte (not the raw channels: they carry the wall-clock heartbeats too)
    for topic in ("/sim/tx/HIL_STATE_QUATERNION",
                  "/sim/rx/HIL_ACTUATOR_CONTROLS", "/controller/internals"):
        assert [(t, x) for t, _, x in a[topic]] == [(t, x) for t, _, x in b[topic]], topic
        assert len(b[topic]) >= 1000


def test_children_write_their_spools_and_the_driver_stamps_with_the_vehicles_time(both):
    inflight, _, spooled = both
    f = FLIGHTS["spooled"]
    # while flying, only the children's hello and stats came over their sockets
    assert {c.process: c.frames for c in f.collectors} == {"vehicle": 0, "controller": 0}
    assert FLIGHTS["both"].collectors[0].frames > 1000   # decoded in flight: every frame came
    b, _ = channels(spooled)
    assert len(b["/sim/tx/HIL_STATE_QUATERNION"]) >= 1000
    # the fault (t = 0.5 s) is commanded while the vehicle is paused at its step: the
    # command's frame has that step's time, as the vehicle's own frames of that moment
    cmds = [(t, json.loads(x)) for t, _, x in b["/driver/tx/COMMAND_LONG"]]
    inject = [t for t, m in cmds if m["command"] == 420]
    assert inject == [500_000_000], cmds
    times = [t for t, _, _ in b["/driver/rx/raw"]]
    assert times == sorted(times) and times[-1] == 1_000_000_000


def _run_until_flying(tmp_path, past_s: float = 2.0):
    """A 60 s ``quadftc run`` as a process, returned once its progress line has passed
    ``past_s`` of flight: (process, its --out directory)."""
    path = write_scenario(tmp_path, duration=60.0, fault_t=0.5)
    out = tmp_path / "out"
    p = subprocess.Popen([sys.executable, "-m", "quadftc_sitl.cli", "run", str(path), "--law",
                          LAW, "--gcs", "none", "--no-report", "--out", str(out)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    sim, lines = 0.0, []
    end = time.monotonic() + 120
    while time.monotonic() < end and sim < past_s:
        line = p.stderr.readline()
        if not line:
            break
        lines.append(line)
        m = re.search(r"sim\s+([0-9.]+) /", line)
        if m:
            sim = float(m.group(1))
    assert sim >= past_s, "".join(lines[-20:])
    return p, out


@pytest.mark.slow   # a real run killed mid-flight; the spool's equality tests above stay everyday
def test_sigkill_loses_at_most_a_second_and_recover_decodes(tmp_path):
    p, out = _run_until_flying(tmp_path)
    mcap = out / "robust" / f"{LAW}.mcap"
    p.send_signal(signal.SIGKILL)
    p.wait()
    rest = p.stderr.read()   # EOF once both children (SIGTERM by PR_SET_PDEATHSIG) are gone
    m = re.search(r"vehicle: stopped at t=([0-9.]+)s", rest)
    assert m, rest
    flown = float(m.group(1))
    assert spool_dir(mcap).is_dir()
    with pytest.raises(LogError, match="recover"):
        check(mcap)
    res = recover(mcap, tmp_path / "fixed.mcap")
    assert res.complete
    a, _ = channels(tmp_path / "fixed.mcap")
    rows = a["/controller/internals"]
    assert rows[-1][0] * 1e-9 >= flown - 1.0, (rows[-1][0], flown)
    # the vehicle's frames and the controller's rows come in two streams, each flushed on its
    # own (64 KiB or 20 ms), so at the kill either may be some steps ahead
    assert abs(len(a["/sim/tx/HIL_STATE_QUATERNION"]) - len(rows)) <= 500
    assert "/vehicle/faults" in a
    with open(tmp_path / "fixed.mcap", "rb") as f:
        names = {m.name for m in make_reader(f).iter_metadata()}
    assert {"quadftc.run", "quadftc.recovery"} <= names


@pytest.mark.slow   # a real run whose controller is killed mid-flight
def test_a_child_killed_mid_flight_is_named_and_the_file_keeps_its_records(tmp_path):
    """The children write their own spool files: a controller SIGKILLed while flying loses at
    most its last block (64 KiB or 20 ms), the run says which process died and when, and the
    file is finished (indexed, decoded channels) with the flight up to there."""
    import os
    p, out = _run_until_flying(tmp_path)
    kids = open(f"/proc/{p.pid}/task/{p.pid}/children").read().split()
    ctl = [k for k in kids if b"controller" in open(f"/proc/{k}/cmdline", "rb").read()]
    assert len(ctl) == 1, kids
    os.kill(int(ctl[0]), signal.SIGKILL)
    rest = p.stderr.read()
    assert p.wait(timeout=120) == 1, rest
    m = re.search(r"quadftc run: error: the controller process was killed \(SIGKILL\) at "
                  r"t = ([0-9.]+) s; (\S+) holds the flight up to there", rest)
    assert m, rest
    t_kill, mcap = float(m.group(1)), out / "robust" / f"{LAW}.mcap"
    assert m.group(2) == str(mcap) and not spool_dir(mcap).exists()
    assert check(mcap).complete
    a, _ = channels(mcap)
    rows = a["/controller/internals"]
    states = a["/sim/tx/HIL_STATE_QUATERNION"]
    assert t_kill - 1.0 <= rows[-1][0] * 1e-9 <= t_kill + 1e-9, (rows[-1][0], t_kill)
    assert abs(states[-1][0] * 1e-9 - t_kill) <= 1.0
    assert len(rows) >= 1000 * (t_kill - 1.0)


def _derive_to(spool, out, sc, **kw):
    rec = FlightRecorder(out, motors=motors_of(sc.vehicle))
    try:
        res = derive(spool, rec, **kw)
    finally:
        rec.close()
    return res


def test_derive_with_the_precoder_equals_derive_alone(both, tmp_path):
    """The precoder (a second process making the records' JSON) changes nothing in the file:
    run as derive() starts it, from a finished stream (every entry used), from a stream cut
    short (the precoder died) and from one whose entries name other records (a bug): every
    channel, message for message, as derived alone."""
    import io

    from quadftc_sitl.recording.spool import PRE, precode
    inflight, _, _ = both
    src = spool_dir(inflight)
    sc = load_scenario(inflight.parents[1] / "robust.toml")
    alone = _derive_to(src, tmp_path / "alone.mcap", sc, parallel=False)
    assert alone["precoded"] == 0 and alone["records"] > 2000
    stream = io.BytesIO()
    n = precode(src, stream)
    assert n > alone["records"]   # every record, hello and stats too
    whole = stream.getvalue()
    (tmp_path / "whole.bin").write_bytes(whole)
    (tmp_path / "cut.bin").write_bytes(whole[:len(whole) // 3])
    bad = bytearray(whole)   # the entry at the middle says another wall time
    off = 0
    while off < len(whole) // 2:
        off += PRE.size + max(PRE.unpack_from(bad, off)[3], 0)
    src_i, msgid, wall, jl = PRE.unpack_from(bad, off)
    PRE.pack_into(bad, off, src_i, msgid, wall + 1, jl)
    (tmp_path / "bad.bin").write_bytes(bytes(bad))
    a, _ = channels(tmp_path / "alone.mcap")
    runs = {"started": None, "whole": "whole.bin", "cut": "cut.bin", "bad": "bad.bin"}
    for name, f in runs.items():
        argv = None if f is None else ["cat", str(tmp_path / f)]
        res = _derive_to(src, tmp_path / f"{name}.mcap", sc, parallel=True, argv=argv)
        assert res["records"] == alone["records"], name
        b, _ = channels(tmp_path / f"{name}.mcap")
        assert set(a) == set(b), name
        for topic in a:
            assert a[topic] == b[topic], (name, topic)
        if name == "whole":
            assert res["precoded"] > 0
        if name in ("cut", "bad"):
            assert res["precoded"] < alone["records"] // 2 + 10, (name, res["precoded"])
