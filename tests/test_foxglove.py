"""Foxglove: the well-known channels of a recording, and the live WebSocket server.

The messages are checked two ways: against the JSON Schemas the recording carries (jsonschema),
and by building each one as the official SDK's own message type (``foxglove.messages``, from
the ``foxglove-sdk`` package: unknown or mistyped fields raise there) with exactly the fields
that type has, then encoding it.  The poses are checked against a known attitude.
"""
from __future__ import annotations

import json
import math
import re
import shutil
import socket
import subprocess
import sys
import time
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader

from _sitl import ready_urls
from quadftc_sitl.recording.recorder import FlightRecorder

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))   # tools/wsclient.py
from quadftc_sitl.recording.wellknown import SCHEMAS, TOPICS, SceneView, loss_color

fg = pytest.importorskip("foxglove.messages")

# field name -> SDK type of a nested message (the same name means the same type in every
# foxglove message this project writes)
_NESTED = {"timestamp": "Timestamp", "lifetime": "Duration", "translation": "Vector3",
           "rotation": "Quaternion", "position": "Vector3", "orientation": "Quaternion",
           "pose": "Pose", "size": "Vector3", "color": "Color", "metadata": "KeyValuePair",
           "entities": "SceneEntity", "deletions": "SceneEntityDeletion",
           "cubes": "CubePrimitive", "cylinders": "CylinderPrimitive",
           "arrows": "ArrowPrimitive", "spheres": "SpherePrimitive", "lines": "LinePrimitive",
           "triangles": "TriangleListPrimitive", "texts": "TextPrimitive",
           "models": "ModelPrimitive"}


def _fields(cls) -> list[str]:
    sig = cls.__text_signature__
    return re.findall(r"(\w+)=", sig) if "=" in sig else re.findall(r"\((\w+)", sig)


def sdk_message(type_name: str, d):
    """Build ``d`` as the SDK's ``foxglove.messages.<type_name>``: every field of that type
    present, no other, each nested one built the same way."""
    cls = getattr(fg, type_name)
    if type_name in ("Timestamp", "Duration"):
        assert set(d) == {"sec", "nsec"}, d
        return cls(d["sec"], d["nsec"])
    want = set(_fields(cls))
    assert set(d) == want, (type_name, set(d) ^ want)
    kw = {}
    for k, v in d.items():
        if k in _NESTED:
            sub = _NESTED[k]
            kw[k] = [sdk_message(sub, x) for x in v] if isinstance(v, list) else \
                sdk_message(sub, v)
        elif type_name == "Log" and k == "level":
            kw[k] = {1: fg.LogLevel.Debug, 2: fg.LogLevel.Info, 3: fg.LogLevel.Warning,
                     4: fg.LogLevel.Error, 5: fg.LogLevel.Fatal}[v]
        else:
            kw[k] = v
    return cls(**kw)


def _check_message(schema_name: str, payload: bytes, schema_data: bytes | None = None):
    d = json.loads(payload)
    jsonschema.validate(d, json.loads(schema_data) if schema_data else SCHEMAS[schema_name])
    msg = sdk_message(schema_name.split(".", 1)[1], d)
    assert msg.encode()   # the SDK serialises it (protobuf)
    return d


def _rot(q, v):
    """Rotate vector v by unit quaternion q = (w, x, y, z)."""
    w, x, y, z = q
    vx, vy, vz = v
    # v' = v + 2 w (u x v) + 2 u x (u x v), u = (x, y, z)
    cx, cy, cz = y * vz - z * vy, z * vx - x * vz, x * vy - y * vx
    ccx, ccy, ccz = y * cz - z * cy, z * cx - x * cz, x * cy - y * cx
    return (vx + 2 * (w * cx + ccx), vy + 2 * (w * cy + ccy), vz + 2 * (w * cz + ccz))


MOTORS = [(0.225, -0.225), (0.225, 0.225), (-0.225, 0.225), (-0.225, -0.225)]


def test_scene_from_a_known_attitude():
    """Roll +30 deg in MAVLink (right side down, NED/FRD): in Foxglove's z-up world (the
    paper's frames, FLU body) the body's +y (left) axis must point up, rotor 1 (front right)
    must be lower than rotor 2 (front left); the loss colours and the ghost follow."""
    out = []
    view = SceneView(MOTORS, lambda t, p, ns: out.append((t, json.loads(p), ns)))
    r = math.radians(30)
    q_ned = (math.cos(r / 2), math.sin(r / 2), 0.0, 0.0)      # roll about the forward axis
    view.reference_q((1.0, 0.0, 0.0, 0.0))
    view.set_loss([0.0, 0.5, 0.0, 1.0], 0)
    view.state(0, q_ned, (1.0, 2.0, 10.0))
    by = {}
    for t, d, _ns in out:
        by.setdefault(t, []).append(d)
    tf = {d["child_frame_id"]: d for d in by["/tf"]}
    assert set(tf) == {"base_link", "reference"}
    body = tf["base_link"]
    assert body["parent_frame_id"] == "world"
    assert body["translation"] == {"x": 1.0, "y": 2.0, "z": 10.0}
    rq = body["rotation"]
    q = (rq["w"], rq["x"], rq["y"], rq["z"])
    left = _rot(q, (0.0, 1.0, 0.0))
    assert left[2] == pytest.approx(math.sin(r)) and left[1] == pytest.approx(math.cos(r))
    assert _rot(q, (0.0, 0.0, 1.0))[2] == pytest.approx(math.cos(r))
    ent = {e["id"]: e for e in by["/vehicle/scene"][-1]["entities"]}
    assert ent["vehicle"]["frame_id"] == "base_link" and ent["vehicle"]["frame_locked"]
    assert ent["reference"]["frame_id"] == "reference"
    rotors = ent["vehicle"]["cylinders"]
    pos = [(c["pose"]["position"]["x"], c["pose"]["position"]["y"]) for c in rotors]
    assert pos == MOTORS
    z = [_rot(q, (c["pose"]["position"]["x"], c["pose"]["position"]["y"],
                  c["pose"]["position"]["z"]))[2] for c in rotors]
    assert z[0] < z[1] and z[3] < z[2]   # right side down
    assert [c["color"] for c in rotors] == [loss_color(x, 0.85) for x in (0, 0.5, 0, 1)]
    assert rotors[3]["color"]["r"] == 1.0 and rotors[3]["color"]["g"] == 0.0
    assert rotors[0]["color"]["g"] == 1.0 and rotors[0]["color"]["r"] == 0.0
    assert tf["reference"]["rotation"] == {"x": 1.0 * 0, "y": -0.0, "z": -0.0, "w": 1.0}
    assert by["/vehicle/pose"][0]["pose"]["orientation"] == rq
    for t, d, _ in out:
        _check_message(TOPICS[t], json.dumps(d).encode())


def test_log_levels_chunks_and_duplicates():
    out = []
    view = SceneView(MOTORS, lambda t, p, ns: out.append(json.loads(p)))
    view.statustext(5, 4, "Fault: motor 1")          # MAV_SEVERITY_WARNING
    view.statustext(5, 4, "Fault: motor 1")          # the same, on the second GCS link
    view.statustext(6, 3, "a" * 50, chunk_id=7, chunk_seq=0)
    view.statustext(6, 3, "bc", chunk_id=7, chunk_seq=1)
    view.statustext(7, 0, "emergency")
    assert [(d["level"], d["message"]) for d in out] == [
        (3, "Fault: motor 1"), (4, "a" * 50 + "bc"), (5, "emergency")]
    for d in out:
        _check_message("foxglove.Log", json.dumps(d).encode())


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """A short lockstep flight (2.5 s, motor 4 loses 20 % at 1 s) through ``quadftc run``."""
    from _sitl import write_scenario
    out = tmp_path_factory.mktemp("fox")
    sc = write_scenario(out, duration=2.5, fault_t=1.0)
    subprocess.run([sys.executable, "-m", "quadftc_sitl.cli", "run", str(sc), "--law",
                    "smc", "--gcs", "none", "--no-report", "--quiet",
                    "--out", str(out)], check=True, timeout=120, stderr=subprocess.DEVNULL)
    (path,) = out.glob("*/smc.mcap")
    return path


@pytest.mark.slow
def test_recording_has_valid_well_known_channels(flight):
    with open(flight, "rb") as fh:
        reader = make_reader(fh)
        seen: dict[str, list] = {}
        for schema, ch, m in reader.iter_messages(topics=list(TOPICS)):
            assert schema.name == TOPICS[ch.topic] and schema.encoding == "jsonschema"
            assert ch.message_encoding == "json"
            d = _check_message(schema.name, m.data, schema.data)
            seen.setdefault(ch.topic, []).append((m.log_time, d))
    assert set(seen) == set(TOPICS)
    # 50 Hz of simulated time over 2.5 s
    assert 120 <= len(seen["/vehicle/pose"]) <= 130
    frames = {d["child_frame_id"] for _, d in seen["/tf"]}
    assert frames == {"base_link", "reference"}
    scene_frames = {e["frame_id"] for _, d in seen["/vehicle/scene"] for e in d["entities"]}
    assert scene_frames <= frames | {"world"}
    # the fault reaches the rotors' colours and the Log panel
    with open(flight, "rb") as fh:
        faults = [json.loads(m.data) for *_, m in make_reader(fh).iter_messages(
            topics=["/vehicle/faults"])]
    hit = [f for f in faults if any(f["loss"])]
    assert hit, faults
    last = seen["/vehicle/scene"][-1][1]["entities"][0]
    assert [c["color"] for c in last["cylinders"]] == [loss_color(x, 0.85)
                                                       for x in hit[-1]["loss"]]
    assert any("Fault" in d["message"] and d["level"] == 3 for _, d in seen["/log"])
    # message times are the log times
    t, d = seen["/vehicle/pose"][3]
    assert d["timestamp"]["sec"] * 10**9 + d["timestamp"]["nsec"] == t


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
@pytest.mark.realtime
@pytest.mark.external_client
def test_live_run_with_a_real_client(tmp_path):
    """``quadftc run --realtime --live``: a WebSocket client does the handshake, sees the
    channels advertised with the recording's schema names, subscribes and gets the 3D and data
    channels at their viewing rates; the MCAP of the same flight has the same names."""
    from wsclient import collect_sync
    from _sitl import write_scenario
    sc = write_scenario(tmp_path, duration=3.0, fault_t=1.0)
    port = _free_tcp_port()
    p = subprocess.Popen([sys.executable, "-m", "quadftc_sitl.cli", "run", str(sc), "--law",
                          "smc", "--gcs", "none", "--no-report", "--quiet", "--realtime",
                          "--live", f"127.0.0.1:{port}", "--out", str(tmp_path)],
                         stderr=subprocess.PIPE, stdin=subprocess.DEVNULL)
    try:
        got = collect_sync(f"ws://127.0.0.1:{port}", seconds=15.0)
    finally:
        err = p.communicate(timeout=60)[1].decode()
    assert p.returncode == 0, err
    assert "Foxglove WebSocket server on ws://127.0.0.1" in err
    assert got["subprotocol"] == "foxglove.sdk.v1" and got["server"]["name"] == "quadftc-sitl"
    chans = got["channels"]
    for topic, name in TOPICS.items():
        assert chans[topic]["schemaName"] == name and chans[topic]["schemaEncoding"] == \
            "jsonschema" and chans[topic]["encoding"] == "json"
    (mcap,) = tmp_path.glob("*/smc.mcap")
    with open(mcap, "rb") as fh:
        summ = make_reader(fh).get_summary()
    rec = {c.topic: summ.schemas[c.schema_id] for c in summ.channels.values() if c.schema_id}
    for topic, ch in chans.items():
        assert rec[topic].name == ch["schemaName"], topic
        assert json.loads(rec[topic].data) == json.loads(ch["schema"]), topic
    n = got["counts"]
    # ~3 s of flight at 20 Hz of simulated time; the client may connect a little late
    assert 40 <= n.get("/vehicle/pose", 0) <= 61, n
    assert 40 <= n.get("/controller/internals", 0) <= 61, n   # thinned from 1 kHz
    assert n.get("/tf", 0) >= 2 * 40                          # body and reference each time
    assert n.get("/vehicle/scene", 0) >= 2     # 1 Hz and on the fault
    for topic in ("/tf", "/vehicle/pose", "/vehicle/scene", "/log"):
        _check_message(TOPICS[topic], got["first"][topic], chans[topic]["schema"].encode())
    t = got["times"]["/controller/internals"]
    assert all(b - a >= 50_000_000 - 1_000_000 for a, b in zip(t, t[1:]))   # sim-time thinning
    tf = got["times"]["/tf"]
    assert len(tf) == 2 * len(set(tf))   # both frames at every time stamp that was served


@pytest.mark.slow
@pytest.mark.external_client
def test_live_stalled_client_does_not_stall_lockstep(tmp_path):
    """A client that subscribes to everything and then never reads: the lockstep flight still
    runs to its end and its file is complete."""
    import threading
    from wsclient import collect_sync
    from _sitl import write_scenario
    sc = write_scenario(tmp_path, duration=4.0, fault_t=1.0)
    port = _free_tcp_port()
    p = subprocess.Popen([sys.executable, "-m", "quadftc_sitl.cli", "run", str(sc), "--law",
                          "smc", "--gcs", "none", "--no-report", "--quiet",
                          "--live", f"127.0.0.1:{port}", "--out", str(tmp_path)],
                         stderr=subprocess.PIPE, stdin=subprocess.DEVNULL)
    th = threading.Thread(target=collect_sync, args=(f"ws://127.0.0.1:{port}", 20.0),
                          kwargs={"read": False}, daemon=True)
    th.start()
    err = p.communicate(timeout=90)[1].decode()
    assert p.returncode == 0, err
    from quadftc_sitl.recording.logtools import check
    (mcap,) = tmp_path.glob("*/smc.mcap")
    res = check(mcap)
    assert res.complete and res.channel_counts["/controller/internals"] == 4000


@pytest.mark.slow
@pytest.mark.external_client
def test_replay_in_simulated_time_to_mavproxy(flight, tmp_path):
    """``quadftc replay`` of a lockstep recording (simulated time is its default) to MAVProxy
    1.8 as the ground station: MAVProxy's own telemetry log has >= 20 ATTITUDE per simulated
    second over the flight, spaced by simulated time / speed, and the fault's STATUSTEXT."""
    from pymavlink import mavutil
    from _sitl import free_udp_port, udp_sockets, wait_read

    def logged():   # what MAVProxy's telemetry log holds so far
        m = mavutil.mavlink_connection(str(tlog))
        att, texts = [], []
        while True:
            x = m.recv_match(type=["ATTITUDE", "STATUSTEXT"])
            if x is None:
                return att, texts
            (att if x.get_type() == "ATTITUDE" else texts).append((x._timestamp, x))

    mavproxy = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")
    if not Path(mavproxy).exists():
        pytest.skip("MAVProxy not installed")
    port = free_udp_port()
    tlog = tmp_path / "gcs.tlog"
    mp = subprocess.Popen([sys.executable, mavproxy, f"--master=udpin:127.0.0.1:{port}",
                           "--daemon", "--non-interactive", f"--logfile={tlog}",
                           f"--state-basedir={tmp_path}"], cwd=tmp_path,
                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                          stdin=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 30   # MAVProxy listening: its socket bound, its log open
        while not (tlog.exists() and udp_sockets([port])) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert udp_sockets([port]), "MAVProxy did not bind its port"
        t0 = time.monotonic()
        r = subprocess.run([sys.executable, "-m", "quadftc_sitl.cli", "replay", str(flight),
                            "--to", f"udpout:127.0.0.1:{port}", "--speed", "2"],
                           capture_output=True, text=True, timeout=60)
        r_elapsed = time.monotonic() - t0
        assert r.returncode == 0, r.stderr
        assert "simulated time" in r.stdout
        wait_read([port], timeout=30)   # MAVProxy has read every datagram sent to it ...
        deadline = time.monotonic() + 30    # ... and its log writer has written the last
        while time.monotonic() < deadline and not (lambda a: a and a[-1][1].time_boot_ms
                                                   >= 2000)(logged()[0]):
            time.sleep(0.1)
    finally:
        mp.terminate()
        try:
            mp.wait(timeout=10)
        except subprocess.TimeoutExpired:
            mp.kill()
    att, texts = logged()
    sim = [x.time_boot_ms for _, x in att]
    window = [t for t in sim if 500 <= t < 2000]
    assert len(window) / 1.5 >= 20, len(window)
    # paced by simulated time: 2.4 s of flight at x2 takes at least 1.2 s (a loaded machine may
    # take longer, and MAVProxy may read a backlog at once, so its receipt times are no measure)
    assert r_elapsed >= 1.1, r_elapsed
    assert any("Fault" in x.text for _, x in texts), [x.text for _, x in texts]


@pytest.mark.slow
@pytest.mark.external_client
def test_replay_live_serves_the_scene(flight):
    from wsclient import collect_sync
    port = _free_tcp_port()
    p = subprocess.Popen([sys.executable, "-m", "quadftc_sitl.cli", "replay", str(flight),
                          "--to", "udpout:127.0.0.1:9", "--speed", "1", "--live",
                          f"127.0.0.1:{port}"], stdout=subprocess.DEVNULL,
                         stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
    try:
        got = collect_sync(f"ws://127.0.0.1:{port}", seconds=8.0)
    finally:
        p.wait(timeout=30)
    assert {t: c["schemaName"] for t, c in got["channels"].items() if t in TOPICS} == TOPICS
    assert got["counts"].get("/vehicle/pose", 0) >= 35, got["counts"]   # 2.5 s at 20 Hz
    assert got["counts"].get("/controller/internals", 0) >= 35


@pytest.mark.slow
@pytest.mark.realtime
@pytest.mark.external_client
def test_vehicle_live(tmp_path):
    """``quadftc vehicle --live`` with a controller process: the vehicle's state reaches a
    Foxglove client as transforms and the scene."""
    from wsclient import collect_sync
    port = _free_tcp_port()
    v = subprocess.Popen([sys.executable, "-m", "quadftc_sitl.cli", "vehicle", "--sim",
                          "udpin:127.0.0.1:0", "--gcs", "none", "--cmd", "none", "--realtime",
                          "--quiet", "--live", f"127.0.0.1:{port}"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         stdin=subprocess.DEVNULL)
    c = None
    try:
        urls = ready_urls(v, "vehicle")
        c = subprocess.Popen([sys.executable, "-m", "quadftc_sitl.cli", "controller", "--law",
                              "smc", "--sim", urls["sim"].replace("udpin:", "udpout:"),
                              "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                             stdin=subprocess.DEVNULL)
        got = collect_sync(f"ws://127.0.0.1:{port}", seconds=60.0,   # a time-out
                           until=lambda o: o["counts"].get("/tf", 0) >= 20
                           and o["counts"].get("/vehicle/scene", 0) >= 1)
    finally:
        for p in (c, v):
            if p is not None:
                p.terminate()
        err = v.communicate(timeout=20)[1]
        if c is not None:
            c.wait(timeout=20)
    assert "Traceback" not in err, err
    assert got["channels"]["/tf"]["schemaName"] == "foxglove.FrameTransform", got["channels"]
    assert got["counts"].get("/vehicle/scene", 0) >= 1 and got["counts"].get("/tf", 0) >= 20
    _check_message("foxglove.FrameTransform", got["first"]["/tf"])


@pytest.mark.slow
def layout_panels() -> list[dict]:
    """The panels of docs/foxglove-layout.json (checked to be what ``recording.layout``
    builds)."""
    from quadftc_sitl.recording.layout import layout_json
    text = (Path(__file__).parents[1] / "docs" / "foxglove-layout.json").read_text()
    assert text == layout_json(), "regenerate: python -m quadftc_sitl.recording.layout"
    layout = json.loads(text)
    panels = []

    def walk(node):
        if node["type"] == "panel":
            panels.append(node)
        else:
            for item in node["items"]:
                walk(item["content"])
    walk(layout["content"])
    return panels


def first_messages(path) -> dict:
    """topic -> its first message (JSON decoded; None for a raw channel)."""
    first = {}
    with open(path, "rb") as fh:
        for _, ch, m in make_reader(fh).iter_messages():
            first.setdefault(ch.topic, json.loads(m.data) if ch.message_encoding == "json"
                             else None)
    return first


def check_plot_paths(panels, first, fdi: bool) -> int:
    """Every Plot series of the layout (the FDI's with ``fdi``, the others without) names a
    number of a recorded message; returns how many were checked."""
    from quadftc_sitl.logrow import FDI_KEYS
    n = 0
    for p in panels:
        for series in p["config"].get("paths", []):
            topic, _, path = series["value"].partition(".")
            field, idx = re.fullmatch(r"(\w+)(?:\[(\d+)\])?", path).groups()
            if (field in FDI_KEYS) != fdi:
                continue
            assert topic in first, series
            v = first[topic][field]
            assert isinstance(v if idx is None else v[int(idx)], float | int), series
            n += 1
    return n


def test_layout_refers_to_what_a_recording_has(flight):
    """docs/foxglove-layout.json: what ``recording.layout`` builds with the SDK's own layout
    classes (``foxglove.layouts``), and every topic, field path and frame it names is in a
    recording (the FDI's plot: in test_fdi_run.py, against a flight with the FDI)."""
    panels = layout_panels()
    kinds = sorted(p["panelType"] for p in panels)
    assert kinds == ["Log", "Plot", "Plot", "Plot", "Plot", "Plot", "ThreeDee"], kinds
    first = first_messages(flight)
    frames = {"world"} | {d for d in ("base_link", "reference")}
    with open(flight, "rb") as fh:
        tf_children = {json.loads(m.data)["child_frame_id"]
                       for *_, m in make_reader(fh).iter_messages(topics=["/tf"])}
    assert tf_children | {"world"} == frames
    assert check_plot_paths(panels, first, fdi=False) == 17   # 6 + 3 + 4 + 4
    for p in panels:
        c = p["config"]
        for topic in c.get("topics", {}):
            assert topic in first, topic
        for key in c.get("transforms", {}):
            assert key.removeprefix("frame:") in frames, key
        if p["panelType"] == "ThreeDee":
            assert c["followTf"] in frames and c["fixedFrame"] == "world"
        if p["panelType"] == "Log":
            assert c["topicToRender"] in first


def test_view_templates_are_json_dumps():
    """The /tf and /vehicle/pose bytes (formatted from templates) are json.dumps' bytes."""
    out = []
    view = SceneView(MOTORS, lambda t, p, ns: out.append((t, p)))
    view.reference_q((0.9, 0.1, -0.2, 0.3))
    view.state(1_234_567_891, (0.8, 0.1, 0.2, -0.3), (1.5, -2.25, 10.0 / 3))
    for t, p in out:
        if t == "/tf":
            d = json.loads(p)
            assert p == json.dumps(view._tf(d["child_frame_id"], view.attitude if
                                            d["child_frame_id"] == "base_link" else
                                            view.reference, 1_234_567_891),
                                   separators=(",", ":")).encode()
        elif t == "/vehicle/pose":
            assert p == json.dumps(view._pose(1_234_567_891), separators=(",", ":")).encode()
    assert {t for t, _ in out} == {"/tf", "/vehicle/pose", "/vehicle/scene"}


def test_bad_input_never_costs_data(tmp_path):
    """NaN states and targets, a broken fault record: the well-known channels skip them, the
    recorder counts no internal error and keeps every frame."""
    from pymavlink.dialects.v20 import common as m
    from quadftc_sitl.recording.logtools import check
    mav = m.MAVLink(None, srcSystem=1, srcComponent=1)
    nan = float("nan")
    path = tmp_path / "bad.mcap"
    with FlightRecorder(path, motors=MOTORS) as rec:
        for k in range(200):
            q = [nan, 0, 0, 0] if k % 3 == 0 else [1, 0, 0, 0]
            rec.frame("sim", "tx", bytes(m.MAVLink_hil_state_quaternion_message(
                k * 1000, q, 0, 0, 0, 473977420, 85455940, 498000, 0, 0, 0, 0, 0, 0, 0, 0
            ).pack(mav)), k * 1_000_000)
            rec.frame("sim", "rx", bytes(m.MAVLink_attitude_target_message(
                k, 0, [nan, nan, 0, 0], 0, 0, 0, 0.5).pack(mav)), k * 1_000_000)
        rec.json("/vehicle/faults", {"t_s": 0.0, "loss": ["x", None]}, 0)
        rec.json("/vehicle/faults", {"t_s": 0.0, "loss": [nan, 0, 0, 0]}, 0)
        rec.json("/vehicle/faults", {"t_s": 0.0}, 0)
        assert rec.internal_errors == 0
    res = check(path)
    assert res.channel_counts["/sim/tx/raw"] == 200 and res.channel_counts["/sim/rx/raw"] == 200
    assert 0 < res.channel_counts["/vehicle/pose"] <= 200 // 20 + 1
    with open(path, "rb") as fh:
        for schema, _ch, msg in make_reader(fh).iter_messages(topics=list(TOPICS)):
            _check_message(schema.name, msg.data, schema.data)


def _node_with_ws_protocol():
    node = shutil.which("node")
    if node is None:
        return None
    ok = subprocess.run([node, "-e", "require('@foxglove/ws-protocol'); require('ws')"],
                        capture_output=True, cwd=Path(__file__).parent / "node")
    return node if ok.returncode == 0 else None


@pytest.mark.slow
@pytest.mark.realtime
@pytest.mark.external_client
def test_live_with_foxglove_ws_protocol(tmp_path):
    """Where Node.js and Foxglove's own client library are installed (``npm install
    @foxglove/ws-protocol ws``, found through NODE_PATH or tests/node/node_modules; CI does
    not need them): the same live flight seen through that library."""
    node = _node_with_ws_protocol()
    if node is None:
        pytest.skip("Node.js with @foxglove/ws-protocol and ws not installed")
    from _sitl import write_scenario
    sc = write_scenario(tmp_path, duration=3.0, fault_t=1.0)
    port = _free_tcp_port()
    p = subprocess.Popen([sys.executable, "-m", "quadftc_sitl.cli", "run", str(sc), "--law",
                          "smc", "--gcs", "none", "--no-report", "--quiet", "--realtime",
                          "--live", f"127.0.0.1:{port}", "--out", str(tmp_path)],
                         stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL)
    try:
        r = subprocess.run([node, "fgclient.js", f"ws://127.0.0.1:{port}", "15"],
                           capture_output=True, text=True, timeout=60,
                           cwd=Path(__file__).parent / "node")
    finally:
        p.wait(timeout=60)
    got = json.loads(r.stdout.strip().splitlines()[-1])
    assert got["server"] == "quadftc-sitl", got
    for topic, name in TOPICS.items():
        assert got["channels"][topic] == {"schemaName": name, "encoding": "json"}
    assert got["counts"].get("/vehicle/pose", 0) >= 40, got["counts"]
    assert got["counts"].get("/controller/internals", 0) >= 40, got["counts"]


@pytest.mark.slow
def test_replay_sim_window_and_rates(flight):
    """``replay_sim`` with --start/--end: only that window of simulated time, ATTITUDE at 25 Hz
    and LOCAL_POSITION_NED at 10 Hz of it, from system 1 component 1, as fast as --speed says
    (a fast-forward factor here, so the test stays short)."""
    from pymavlink import mavutil
    from quadftc_sitl.recording.exports import recording_mode, replay_sim
    from _sitl import free_udp_port
    assert recording_mode(flight) == "lockstep"
    port = free_udp_port()
    rx = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}")
    t0 = time.monotonic()
    n = replay_sim(flight, f"udpout:127.0.0.1:{port}", speed=20.0, start_s=1.0, end_s=2.0)
    wall = time.monotonic() - t0
    got = []
    while True:
        m = rx.recv_match(blocking=True, timeout=0.5)
        if m is None:
            break
        got.append(m)
    rx.close()
    assert len(got) == n
    att = [m for m in got if m.get_type() == "ATTITUDE"]
    assert all(1000 <= m.time_boot_ms < 2000 for m in att)
    assert 24 <= len(att) <= 26 and 9 <= sum(m.get_type() == "LOCAL_POSITION_NED"
                                            for m in got) <= 11
    assert {(m.get_srcSystem(), m.get_srcComponent()) for m in got} == {(1, 1)}
    assert wall >= 0.045, wall    # 1 s of flight at x20: at least 50 ms (paced, not dumped)


def test_replay_loads_no_numba_nor_numpy(flight):
    """``quadftc replay`` of a lockstep flight to a udpout port reads the log and regenerates the
    ground-station stream without the flight core (numba, and scipy under it) or numpy
    (pymavlink's mavutil): what stood between the command and its first frame."""
    from _sitl import free_udp_port
    port = free_udp_port()
    code = ("import sys\nfrom quadftc_sitl import cli\n"
            f"rc = cli.main(['replay', {str(flight)!r}, '--to', 'udpout:127.0.0.1:{port}', "
            "'--start', '1.0', '--end', '1.2', '--speed', '50'])\n"
            "print('MODULES', sorted({m.split('.')[0] for m in sys.modules} & "
            "{'numba', 'numpy', 'scipy', 'llvmlite'}), rc)\n")
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind(("127.0.0.1", port))
        rx.settimeout(5)
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                           timeout=120)
        assert r.returncode == 0, r.stderr[-2000:]
        assert "MODULES [] 0" in r.stdout, r.stdout
        assert rx.recv(4096)[0] == 0xFD   # MAVLink 2 frames arrived


@pytest.mark.parametrize("cmd", [["run", "--law", "smc", "--steps", "10", "--no-report"],
                                 ["vehicle", "--gcs", "none", "--cmd", "none"]])
@pytest.mark.slow
def test_live_address_in_use_is_a_clear_error(cmd):
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        r = subprocess.run([sys.executable, "-m", "quadftc_sitl.cli", *cmd, "--live",
                            f"127.0.0.1:{port}"], capture_output=True, text=True, timeout=60,
                           stdin=subprocess.DEVNULL)
    assert r.returncode == 2 and "--live" in r.stderr and "Traceback" not in r.stderr, r.stderr
    r = subprocess.run([sys.executable, "-m", "quadftc_sitl.cli", *cmd, "--live", "host:port"],
                       capture_output=True, text=True, timeout=60, stdin=subprocess.DEVNULL)
    assert r.returncode == 2 and "not HOST:PORT" in r.stderr, r.stderr
