"""Exports and replay of flight logs written by :class:`.recorder.FlightRecorder`.

* :func:`export_tlog` - MAVLink telemetry log (Mission Planner / mavlogdump).
* :func:`export_csv`  - one CSV per JSON channel.
* :func:`replay`      - re-send recorded frames with their recorded wall-clock spacing.
* :func:`replay_sim`  - pace by simulated time and regenerate the ground-station stream from
  the recorded 1 kHz state (the default for lockstep recordings), optionally served live.

Reading (``check``, ``iter_frames``) is :mod:`.logtools`'.
"""

from __future__ import annotations

import csv
import json
import os
import re
import struct
import time
from typing import Any, Callable

from .logtools import LogError, _iter_channel_messages, check, iter_frames

__all__ = ["export_csv", "export_tlog", "replay", "replay_sim", "recording_mode"]


# ---------------------------------------------------------------- exports


def export_tlog(path: str | os.PathLike, out_tlog: str | os.PathLike, link: str = "gcs", direction: str = "tx") -> int:
    """Write a MAVLink telemetry log (``.tlog``) of one link/direction.

    Each message is a big-endian uint64 timestamp in microseconds since the
    Unix epoch followed by the MAVLink frame.  The timestamp is the
    *publish (wall) time*: tlog readers (mavlogdump, Mission Planner) treat
    it as a Unix date, which simulated time (from 0) is not.

    Frames are re-parsed and only valid MAVLink messages are written, one
    per record (a datagram with several messages gives several records;
    garbage - including the blanked SETUP_SIGNING, whose CRC no longer
    matches - is left out), because a tlog reader loses sync on garbage.
    Returns the number of messages written.
    """
    from pymavlink.dialects.v20 import common as mavlink_dialect

    parsers: dict[tuple[str, str], Any] = {}
    n = 0
    tmp = os.fspath(out_tlog) + ".part"
    with open(tmp, "wb") as out:
        for _, pub, lk, dr, raw in iter_frames(path, link, direction):
            mav = parsers.get((lk, dr))
            if mav is None:
                mav = parsers[(lk, dr)] = mavlink_dialect.MAVLink(None)
                mav.robust_parsing = True
            try:
                msgs = mav.parse_buffer(raw) or []
            except Exception:
                msgs = []
            # drop leftovers, as the recorder does (frames are datagrams)
            mav.buf, mav.buf_index = bytearray(), 0
            mav.expected_length = mavlink_dialect.HEADER_LEN_V1 + 2
            ts = struct.pack(">Q", pub // 1000)
            for m in msgs:
                if m.get_msgId() < 0:
                    continue
                out.write(ts)
                out.write(bytes(m.get_msgbuf()))
                n += 1
    os.replace(tmp, out_tlog)
    return n


_SAFE = re.compile(r"[^A-Za-z0-9_.-]+")


def _csv_name(topic: str) -> str:
    name = _SAFE.sub("_", topic.strip("/").replace("/", "__")) or "root"
    return name + ".csv"


def _flatten(obj: Any, prefix: str, out: dict[str, Any]) -> None:
    if isinstance(obj, dict):
        for k, v in obj.items():
            _flatten(v, f"{prefix}.{k}" if prefix else str(k), out)
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            _flatten(v, f"{prefix}_{i}", out)
    else:
        out[prefix] = obj


def _schema_columns(schema: Any) -> list[str]:
    """Columns of a JSON-schema'd channel, in schema order (arrays flattened
    with their maxItems, nested objects as a.b), so that every CSV of a
    message type has the same header even if fields are missing (NaN)."""
    if schema is None or schema.encoding != "jsonschema":
        return []
    try:
        root = json.loads(schema.data)
    except ValueError:
        return []
    cols: list[str] = []

    def walk(node: Any, prefix: str) -> None:
        for name, sub in (node.get("properties") or {}).items():
            key = f"{prefix}.{name}" if prefix else name
            t = sub.get("type")
            if t == "object":
                walk(sub, key)
            elif t == "array" and isinstance(sub.get("maxItems"), int) and sub.get("maxItems") == sub.get("minItems"):
                cols.extend(f"{key}_{i}" for i in range(sub["maxItems"]))
            elif t == "array":
                continue  # variable length: columns come from the data
            else:
                cols.append(key)

    if isinstance(root, dict):
        walk(root, "")
    return cols


def export_csv(path: str | os.PathLike, out_dir: str | os.PathLike) -> dict[str, str]:
    """One CSV per JSON channel in ``out_dir``; returns {topic: csv path}.

    File name: the topic with "/" -> "__" (``/gcs/tx/ATTITUDE`` ->
    ``gcs__tx__ATTITUDE.csv``).  Columns: ``log_time_s`` (simulated time,
    s), ``wall_time`` (publish time, Unix s), then the fields; nested objects
    become ``a.b``, arrays ``name_0, name_1, ...``; null or missing (NaN
    floats are left out of the JSON) is an empty cell.  Columns follow the
    channel's JSON schema when it has one, plus any other keys seen; two
    passes over the file, the first finds every channel's columns.
    """
    os.makedirs(out_dir, exist_ok=True)
    is_json = lambda c: c.message_encoding == "json"  # noqa: E731
    columns: dict[int, dict[str, None]] = {}
    topics: dict[int, str] = {}
    for schema, ch, msg in _iter_channel_messages(path, is_json):
        row: dict[str, Any] = {}
        try:
            _flatten(json.loads(msg.data), "", row)
        except ValueError:
            continue
        cols = columns.get(ch.id)
        if cols is None:
            cols = columns[ch.id] = dict.fromkeys(_schema_columns(schema))
            topics[ch.id] = ch.topic
        for k in row:
            cols.setdefault(k, None)

    files: dict[int, Any] = {}
    writers: dict[int, Any] = {}
    result: dict[str, str] = {}
    used: set[str] = set()
    try:
        for cid, topic in topics.items():
            name = _csv_name(topic)
            while name in used:  # two topics sanitising to the same name
                name = name[:-4] + "_.csv"
            used.add(name)
            fpath = os.path.join(out_dir, name)
            fh = open(fpath, "w", newline="")
            files[cid] = fh
            w = csv.writer(fh)
            w.writerow(["log_time_s", "wall_time", *columns[cid]])
            writers[cid] = w
            result[topic] = fpath
        for _, ch, msg in _iter_channel_messages(path, is_json):
            w = writers.get(ch.id)
            if w is None:
                continue
            row = {}
            try:
                _flatten(json.loads(msg.data), "", row)
            except ValueError:
                continue
            w.writerow(
                [f"{msg.log_time / 1e9:.9f}", f"{msg.publish_time / 1e9:.6f}"]
                + ["" if row.get(k) is None else row[k] for k in columns[ch.id]]
            )
    finally:
        for fh in files.values():
            fh.close()
    return result


# ---------------------------------------------------------------- replay


class _UdpOut:
    """``udpout:HOST:PORT``, the usual replay target (a ground station's port), as a plain UDP
    socket: pymavlink's mavutil imports numpy, a quarter of a second or more before the first
    frame on 2 cores. Unconnected ``sendto``, as mavutil's udpout: nobody listening yet is not
    an error (the ground station may start later)."""

    def __init__(self, host: str, port: int):
        import socket
        family, kind, proto, _, self.addr = socket.getaddrinfo(host, port,
                                                               type=socket.SOCK_DGRAM)[0]
        self.sock = socket.socket(family, kind, proto)

    def write(self, buf: bytes) -> None:
        self.sock.sendto(buf, self.addr)

    def close(self) -> None:
        self.sock.close()


def _connect(connection_string: str, source_system: int, source_component: int = 1):
    """The replay's output: udpout (read as the nodes read their links,
    ``link.transport.parse_url``) as :class:`_UdpOut`, every other form pymavlink knows (udpin,
    tcp, tcpin, serial ...) through mavutil."""
    from ..link.transport import EndpointError, parse_url
    try:
        kind, host, port = parse_url(connection_string)
    except EndpointError:
        kind = None   # not one of ours (a serial port, ...): mavutil's to read
    if kind == "udpout":
        if port == 0:   # mavutil would "send" there without a word
            raise ValueError("udpout needs a port in 1..65535")
        return _UdpOut(host, port)
    from pymavlink import mavutil
    return mavutil.mavlink_connection(connection_string, source_system=source_system,
                                      source_component=source_component)


class _Pacer:
    """Wall-clock deadlines for recorded times (ns) at ``speed``, shared by both replays.

    Absolute (``mono0 + (t - first) / speed``), so sleep errors and short stalls do not
    accumulate: frames already due go out at once. But never a burst to catch up with a long
    stall: a replay more than ``slack_s`` behind (the first chunks read and decoded, a loaded
    machine) moves its clock on by the lag instead, as the real-time vehicle restarts its clock
    rather than racing (link/vehicle_node.realtime_step)."""

    def __init__(self, speed: float, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep, min_sleep_s: float = 0.0,
                 slack_s: float = 0.25):
        self.speed, self.clock, self.sleep = speed, clock, sleep
        self.min_sleep_s, self.slack_s = min_sleep_s, slack_s
        self.first: int | None = None
        self.mono0 = 0.0

    def wait(self, t_ns: int) -> None:
        """Return when the frame recorded at ``t_ns`` is due."""
        if self.first is None:
            self.first, self.mono0 = t_ns, self.clock()
            return
        delay = self.mono0 + (t_ns - self.first) / 1e9 / self.speed - self.clock()
        if delay > self.min_sleep_s:
            self.sleep(delay)
        elif delay < -self.slack_s:
            self.mono0 -= delay


def replay(
    path: str | os.PathLike,
    connection_string: str,
    speed: float = 1.0,
    start_s: float | None = None,
    end_s: float | None = None,
    link: str = "gcs",
    direction: str = "tx",
    progress: Callable[[int, float], None] | None = None,
    *,
    source_system: int = 255,
    clock: Callable[[], float] = time.monotonic,
    sleep: Callable[[float], None] = time.sleep,
) -> int:
    """Re-send the raw frames of one link/direction over a pymavlink connection.

    Frames are spaced as recorded in *wall* time (publish_time), divided by
    ``speed``; deadlines are absolute on ``time.monotonic`` so errors do not
    accumulate.  ``start_s``/``end_s`` select by *simulated* time in seconds
    since the first message of the file (``start_s <= t < end_s``).  Frames
    are sent unchanged (``conn.write(raw)``; ``source_system`` is only the
    connection's own id).  ``progress(frames_sent, log_time_s)`` is called
    after each frame.  Returns the number of frames sent.  ``clock`` and ``sleep`` are the
    wall clock it paces by (a test passes a simulated one to check the schedule exactly).
    """
    if speed <= 0:
        raise ValueError("speed must be > 0")
    info = check(path, require_complete=False)
    t0 = info.start_ns or 0
    start_ns = None if start_s is None else t0 + int(start_s * 1e9)
    end_ns = None if end_s is None else t0 + int(end_s * 1e9)
    conn = _connect(connection_string, source_system)
    sent = 0
    pacer = _Pacer(speed, clock, sleep)
    try:
        for log_t, pub, _, _, raw in iter_frames(path, link, direction, start_ns, end_ns):
            pacer.wait(pub)
            conn.write(raw)
            sent += 1
            if progress is not None:
                progress(sent, (log_t - t0) / 1e9)
    finally:
        conn.close()
    return sent


# ------------------------------------------------------------- replay in simulated time

# The ground-station stream a lockstep vehicle would send if it ran in real time: the vehicle's
# own default telemetry intervals (link/telemetry.DEFAULT_INTERVALS, the one table), in
# simulated seconds here, of the messages that the recorded state gives.
_SIM_STREAM = ("HEARTBEAT", "SYS_STATUS", "ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED",
               "SERVO_OUTPUT_RAW")


def sim_stream_intervals() -> dict[str, float]:
    """Message name -> interval (s) of the regenerated stream (link/rates.py, the vehicle's own
    table; numba-free)."""
    from pymavlink.dialects.v20 import common as M
    from ..link.rates import DEFAULT_INTERVALS
    return {name: DEFAULT_INTERVALS[getattr(M, f"MAVLINK_MSG_ID_{name}")] for name in _SIM_STREAM}


_STATE = "/sim/tx/HIL_STATE_QUATERNION"
_CONTROLS = "/sim/rx/HIL_ACTUATOR_CONTROLS"
_FAULTS = "/vehicle/faults"
_WELL_KNOWN = ("/tf", "/vehicle/pose", "/vehicle/scene", "/log")   # wellknown.TOPICS, rebuilt


def recording_mode(path: str | os.PathLike) -> str:
    """``quadftc.run`` metadata ``mode`` of a flight file ("lockstep", "realtime") or ""."""
    try:
        from mcap.reader import make_reader
        with open(path, "rb") as fh:
            for m in make_reader(fh).iter_metadata():
                if m.name == "quadftc.run":
                    return m.metadata.get("mode", "")
    except Exception:
        pass
    return ""


class _SimStream:
    """Builds the ground-station messages from the recorded truth state (pure)."""

    def __init__(self, mav):
        from pymavlink.dialects.v20 import common as M
        from ..core.frames import (HOME_ALT_M, HOME_LAT_DEG, HOME_LON_DEG, _DEG_PER_M_EAST,
                                   _DEG_PER_M_NORTH, quaternion_to_euler_)
        self.M, self.mav = M, mav
        self.home = (HOME_LAT_DEG, HOME_LON_DEG, HOME_ALT_M, _DEG_PER_M_NORTH, _DEG_PER_M_EAST)
        self.q2e = quaternion_to_euler_   # (ok, roll, pitch, yaw), plain Python (no numba)
        self.state: dict | None = None
        self.controls: list | None = None
        self.loss = [0.0] * 4
        self.intervals = sim_stream_intervals()
        self.next = {k: 0 for k in self.intervals}

    def due(self, ns: int) -> list:
        """The messages due at simulated ``ns`` (each at its interval of simulated time)."""
        out = []
        if self.state is None:
            return out
        for name, iv in self.intervals.items():
            if ns >= self.next[name] or ns + iv * 1e9 < self.next[name]:
                step = int(iv * 1e9)
                self.next[name] = ns - ns % step + step
                m = self.make(name, ns)
                if m is not None:
                    out.append(m)
        return out

    def make(self, name: str, ns: int):
        M, s = self.M, self.state
        ms = (ns // 1_000_000) & 0xFFFFFFFF
        q = s["attitude_quaternion"]
        if name == "HEARTBEAT":
            return M.MAVLink_heartbeat_message(
                M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_GENERIC,
                M.MAV_MODE_FLAG_SAFETY_ARMED | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0,
                M.MAV_STATE_ACTIVE, 3)
        if name == "ATTITUDE":
            ok, r, p, y = self.q2e(*(float(v) for v in q))
            if not ok:   # a quaternion with no usable norm: no attitude to show
                return None
            return M.MAVLink_attitude_message(ms, r, p, y, s["rollspeed"], s["pitchspeed"],
                                              s["yawspeed"])
        if name == "ATTITUDE_QUATERNION":
            return M.MAVLink_attitude_quaternion_message(ms, *q, s["rollspeed"],
                                                         s["pitchspeed"], s["yawspeed"],
                                                         [0.0] * 4)
        if name == "LOCAL_POSITION_NED":
            lat0, lon0, alt0, dn, de = self.home
            n = (s["lat"] * 1e-7 - lat0) / dn
            e = (s["lon"] * 1e-7 - lon0) / de
            d = -(s["alt"] / 1000.0 - alt0)
            return M.MAVLink_local_position_ned_message(ms, n, e, d, s["vx"] / 100.0,
                                                        s["vy"] / 100.0, s["vz"] / 100.0)
        if name == "SERVO_OUTPUT_RAW":
            if self.controls is None:
                return None
            pwm = [int(round(1000 + 1000 * min(max(c, 0.0), 1.0))) for c in self.controls[:4]]
            return M.MAVLink_servo_output_raw_message((ns // 1000) & 0xFFFFFFFF, 0, *pwm,
                                                      0, 0, 0, 0)
        if name == "SYS_STATUS":
            sensors = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
                       | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                       | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
            health = sensors & ~M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS if any(self.loss) \
                else sensors
            return M.MAVLink_sys_status_message(sensors, sensors, health, 0, 65535, -1, -1, 0,
                                                0, 0, 0, 0, 0)
        return None


def replay_sim(
    path: str | os.PathLike,
    connection_string: str | None = "udpout:127.0.0.1:14550",
    speed: float = 1.0,
    start_s: float | None = None,
    end_s: float | None = None,
    progress: Callable[[int, float], None] | None = None,
    live=None,
    *,
    source_system: int = 1,
    source_component: int = 1,
) -> int:
    """Replay a flight paced by *simulated* time (log_time / ``speed``), regenerating the
    ground-station stream (:func:`sim_stream_intervals`: HEARTBEAT, SYS_STATUS, ATTITUDE,
    ATTITUDE_QUATERNION, LOCAL_POSITION_NED, SERVO_OUTPUT_RAW) from the recorded 1 kHz state
    (``/sim/tx/HIL_STATE_QUATERNION``, ``/sim/rx/HIL_ACTUATOR_CONTROLS``) and sending each
    recorded STATUSTEXT at its simulated time, as the vehicle (system 1, component 1).

    ``connection_string`` None: no MAVLink out (e.g. only ``live``).  ``live`` (a
    :class:`.live.LiveServer`) is served the recording's JSON channels and the well-known ones
    as they pass.  ``start_s``/``end_s`` as in :func:`replay`.  Returns the number of MAVLink
    messages sent."""
    if speed <= 0:
        raise ValueError("speed must be > 0")
    info = check(path, require_complete=False)
    t0 = info.start_ns or 0
    start_ns = t0 + int(start_s * 1e9) if start_s is not None else None
    end_ns = t0 + int(end_s * 1e9) if end_s is not None else None
    topics = set(info.channel_counts)
    text_topic = next((t for t in ("/gcs/tx/STATUSTEXT", "/cmd/tx/STATUSTEXT") if t in topics),
                      None)
    if _STATE not in topics:
        raise LogError(f"{os.fspath(path)}: no {_STATE} channel: cannot regenerate the "
                       "ground-station stream (replay it with --wall-time)")
    conn = None
    if connection_string:
        conn = _connect(connection_string, source_system, source_component)
    from pymavlink.dialects.v20 import common as M
    mav = M.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
    stream = _SimStream(mav)
    view = None
    if live is not None:
        view = _live_view(path, live)
    sent = 0
    loads = json.loads

    def send(msg) -> None:
        nonlocal sent
        if conn is not None:
            conn.write(msg.pack(mav))
            sent += 1

    # the channels the regenerated stream is made of; --live serves every JSON channel
    needed = {_STATE, _CONTROLS, _FAULTS, text_topic}

    def want(ch) -> bool:
        return ch.message_encoding == "json" and (live is not None or ch.topic in needed)

    pacer = _Pacer(speed, min_sleep_s=0.0005)
    try:
        for schema, ch, msg in _iter_channel_messages(path, want, start_ns, end_ns):
            t = msg.log_time
            if start_ns is not None and t < start_ns:
                continue
            if end_ns is not None and t >= end_ns:
                continue
            topic = ch.topic
            pacer.wait(t)
            if live is not None and topic not in _WELL_KNOWN:
                if schema is not None and topic not in live.schemas:
                    live.schemas[topic] = (schema.name, schema.data)
                live.offer(topic, msg.data, t)
            if topic == _STATE:
                stream.state = d = loads(msg.data)
                if view is not None:
                    view.state_from_hil(t, d)
                for m in stream.due(t):
                    send(m)
            elif topic == _CONTROLS:
                stream.controls = loads(msg.data)["controls"]
            elif topic == _FAULTS:
                d = loads(msg.data)
                stream.loss = list(d.get("loss", stream.loss))
                if view is not None:
                    view.set_loss(stream.loss, t)
            elif topic == text_topic:
                d = loads(msg.data)
                txt = d.get("text", "")
                send(M.MAVLink_statustext_message(d.get("severity", 6), txt.encode()[:50],
                                                  d.get("id", 0), d.get("chunk_seq", 0)))
                if view is not None:
                    view.statustext(t, d.get("severity", 6), txt, d.get("id", 0),
                                    d.get("chunk_seq", 0))
            elif topic == "/sim/rx/ATTITUDE_TARGET" and view is not None:
                view.reference_q(loads(msg.data)["q"])
            if progress is not None and topic == _STATE:
                progress(sent, (t - t0) / 1e9)
    finally:
        if conn is not None:
            conn.close()
    return sent


def _live_view(path, live):
    """A SceneView serving the well-known channels to ``live`` (rotors from the attached
    vehicle file)."""
    from mcap.reader import make_reader
    from .topics import VEHICLE_ATTACHMENT
    from .wellknown import SceneView, TOPICS, motors_from_vehicle_toml, schema_bytes
    motors = None
    try:
        with open(path, "rb") as fh:
            for a in make_reader(fh).iter_attachments():
                if a.name == VEHICLE_ATTACHMENT:
                    motors = motors_from_vehicle_toml(a.data.decode())
    except Exception:
        pass
    if motors is None:   # an old file without its vehicle: the default vehicle's rotors
        from ..vehicle_file import DEFAULT_VEHICLE, load_vehicle
        from .wellknown import motors_of
        motors = motors_of(load_vehicle(DEFAULT_VEHICLE))
    for topic, name in TOPICS.items():
        live.schemas[topic] = (name, schema_bytes(name))
    # a recording made with the well-known channels has them already: serve the ones rebuilt
    # here only (same layout), not both
    return SceneView(motors, live.offer)
