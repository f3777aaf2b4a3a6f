"""Flight recorder: MAVLink traffic (and other JSON data) into one MCAP file.

Conventions
-----------
Topics, per ``link`` (e.g. "gcs", "sim") and ``direction`` ("tx" = sent by
the process that owns the recorder, "rx" = received by it):

``/{link}/{direction}/raw``
    every frame exactly as it was on the wire (MAVLink 1, 2, signed or
    garbage), one MCAP message per ``frame()`` call.  The MCAP registry has no
    MAVLink encoding, so this is a schemaless channel (schema id 0) with the
    custom message encoding ``"mavlink"`` (:data:`RAW_ENCODING`); channel
    metadata ``{"link", "direction", "format": "mavlink-frames"}``.
    Undecodable data is still written here (never lose data) and counted.
``/{link}/{direction}/{MSGNAME}`` (e.g. ``/gcs/tx/ATTITUDE``)
    each decoded message as JSON: message encoding ``json``, schema encoding
    ``jsonschema`` with the schema from :mod:`.schemas` (Foxglove's
    conventions, so its Plot panel can plot ``/gcs/tx/ATTITUDE.roll``).
    JSON has no NaN: a NaN/inf float field is left out, a NaN/inf array
    element is null (see :mod:`.schemas` for why).
    Channel metadata ``{"link", "direction", "msgid"}``.
``json(topic, ...)``
    free-form JSON channels (controller state, events...), schema optional.

Speed
-----
Whole, unsigned frames of known message types with finite floats (nearly all of
the lockstep traffic) are decoded by :mod:`.fastdecode` (about 6 µs per frame in
all instead of 25-30 µs; ``python -m quadftc_sitl.recording.bench``); everything
else goes through pymavlink's parser as before.  Both write the same JSON values.

Times
-----
``log_time`` is *simulated* time in ns (given by the caller: the lockstep
clock); ``publish_time`` is *wall* time in ns since the Unix epoch
(``time.time_ns()`` unless the caller passes ``wall_time_ns``).  Replay uses
publish_time spacing; Foxglove's timeline uses log_time.

Secrets
-------
SETUP_SIGNING (id 256) carries the link's signing key.  Its ``secret_key`` is
overwritten with zeros in the JSON *and in the raw copy*; the raw copy of that
one message is therefore altered (its CRC and signature, which are not
recomputed, no longer match).  A frame that does not decode (bad CRC...) but
whose MAVLink 2 header says message id 256 gets the same key bytes zeroed.
Every other frame is stored byte-identical.

Crash safety
------------
The file is chunked (1 MiB chunks, zstd level 1 by default; written by
:class:`.mcapwriter.FastWriter`, the same layout as ``mcap.writer.Writer``).  On each write, if more than
``flush_interval_s`` of wall time (``time.monotonic``) passed since the last
flush, the open chunk is closed and the file flushed to the OS (no fsync: we
protect against the process dying, e.g. SIGKILL, not against power loss), so
a killed process loses at most about ``flush_interval_s`` of data.  A file
without its summary can be repaired with :func:`.logtools.recover`.  (``quadftc run`` writes
the flight's records raw to a spool while flying and feeds them to this recorder afterwards:
:mod:`.spool`; the crash safety of a flight is then the spool's.)
Signal handling is the owning process's job: it must call :meth:`close`.
"""

from __future__ import annotations

import json
import logging
import math
import os
import threading
import time
from typing import Any

from pymavlink.dialects.v20 import common as mavlink_dialect

from .fastdecode import fast_decoder
from ..logrow import JsonRow
from .mcapwriter import FastWriter
from .topics import FAULTS_TOPIC
from .schemas import message_schema_bytes, message_to_json, schema_name

__all__ = ["FlightRecorder", "JsonRow", "RAW_ENCODING", "raw_topic", "message_topic"]

log = logging.getLogger(__name__)

RAW_ENCODING = "mavlink"
RAW_FORMAT = "mavlink-frames"
SETUP_SIGNING_ID = 256
# SETUP_SIGNING wire payload: initial_timestamp u64, target_system u8,
# target_component u8, secret_key u8[32]  (pymavlink ordered_fieldnames).
_KEY_PAYLOAD_START = 10
_KEY_PAYLOAD_END = 42
_V2_HEADER_LEN = 10

DEFAULT_CHUNK_SIZE = 1024 * 1024
DEFAULT_COMPRESSION = "zstd"

_DUMPS = json.JSONEncoder(separators=(",", ":"), allow_nan=False).encode


def raw_topic(link: str, direction: str) -> str:
    return f"/{link}/{direction}/raw"


def message_topic(link: str, direction: str, msgname: str) -> str:
    return f"/{link}/{direction}/{msgname}"


def _json_safe(obj: Any) -> Any:
    """Slow path for json(): NaN/inf -> None, numpy scalars/arrays -> Python."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {str(k): _json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_json_safe(v) for v in obj]
    if isinstance(obj, (bytes, bytearray)):
        return bytes(obj).decode("utf-8", errors="replace")
    if obj is None or isinstance(obj, (str, int)):
        return obj
    tolist = getattr(obj, "tolist", None)  # numpy arrays and scalars
    if tolist is not None:
        return _json_safe(tolist())
    return str(obj)  # anything else: readable rather than an exception


class _Decoder:
    """One pymavlink parser per (link, direction), fed one frame at a time."""

    __slots__ = ("mav",)

    def __init__(self) -> None:
        self.mav = mavlink_dialect.MAVLink(None)
        self.mav.robust_parsing = True

    def decode(self, data: bytes) -> list:
        mav = self.mav
        try:
            msgs = mav.parse_buffer(data) or []
        except Exception:  # robust_parsing should prevent this; never raise
            msgs = []
        if mav.buf_len():
            # An incomplete message is left over (e.g. a garbage datagram that
            # starts with 0xFD).  Frames are datagrams, so the rest will never
            # come: drop it, or it would swallow the next good frame.
            mav.buf = bytearray()
            mav.buf_index = 0
            mav.expected_length = mavlink_dialect.HEADER_LEN_V1 + 2
            mav.have_prefix_error = False
        return msgs


class _Link:
    """One (link, direction): its raw channel, pymavlink decoder and decoded channels."""

    __slots__ = ("cid", "topic", "decoder", "msg", "watch")

    def __init__(self, cid: int, topic: str, watch: dict | None = None) -> None:
        self.cid = cid
        self.topic = topic
        self.decoder = _Decoder()
        self.msg: dict[int, tuple[int, str]] = {}  # msgid -> (channel id, topic)
        # msgid -> callback(json bytes, log_time_ns): the well-known channels' inputs
        self.watch: dict = watch if watch is not None else {}


class FlightRecorder:
    """Records MAVLink frames and JSON data into a chunked, indexed MCAP file.

    Thread-safe (one lock around each call), so an rx thread and a tx path
    may share one recorder.

    ``compression`` of the chunks: ``"zstd"`` (default, level 1), ``"lz4"`` or ``""``
    (none); ``chunk_size`` in bytes before compression.

    ``motors`` ([(x_m, y_m)] of rotors 1..4, from the vehicle file): also write Foxglove's
    well-known channels (:mod:`.wellknown`: transforms, pose, scene, log) from the frames seen.
    ``live``: a :class:`.live.LiveServer` (or anything with ``offer(topic, payload, ns)``)
    that gets every JSON message written, to thin and serve.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        flush_interval_s: float = 1.0,
        profile: str = "",
        library: str = "quadftc-sitl",
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        compression: str = DEFAULT_COMPRESSION,
        motors=None,
        live=None,
    ) -> None:
        self.path = os.fspath(path)
        self._lock = threading.Lock()
        self.flush_interval_s = float(flush_interval_s)
        self._file = open(self.path, "wb")
        self._writer = FastWriter(self._file, chunk_size=chunk_size, compression=compression)
        self._writer.start(profile=profile, library=library)
        self._flush_stream()  # header on disk at once: even a tiny file is recognisable
        self._last_flush = time.monotonic()
        self._closed = False
        self._ok = True  # not closed and no write error: the hot path tests this only
        self.write_error: BaseException | None = None
        self.internal_errors = 0  # bugs caught in frame(); the raw frame is still written
        self.flush_count = 0  # number of periodic/explicit flushes done (tests, monitoring)
        self._fast = fast_decoder()
        self._short_floats = True

        self._counts: dict[str, int] = {}
        # Caches so the hot path does no string building or registration work.
        self._links: dict[tuple[str, str], _Link] = {}
        self._json_channels: dict[str, int] = {}
        self._schema_ids: dict[str, int] = {}  # schema name -> id
        self.undecodable: dict[str, int] = {}  # raw topic -> frames with no decodable message
        self.unknown: dict[str, int] = {}  # raw topic -> messages with ids not in the dialect
        self.schemas: dict[str, tuple[str, bytes]] = {}  # JSON topic -> (schema name, data)
        self.live = live
        self.view = None
        self._wall_ns = 0   # wall time of the record being written (the well-known channels')
        self._watch: dict = {}
        if motors is not None:
            self._attach_view(motors)

    def _attach_view(self, motors) -> None:
        from .wellknown import FrameWatch, SceneView, TOPICS, schema_bytes
        for topic, name in TOPICS.items():
            self.schemas[topic] = (name, schema_bytes(name))
        self.view = FrameWatch(SceneView(motors, self._emit_wellknown))
        self._watch = self.view.watch
        for key, ln in self._links.items():
            ln.watch = self._watch.get(key, {})

    def _emit_wellknown(self, topic: str, payload: bytes, log_time_ns: int) -> None:
        cid = self._json_channels.get(topic)
        if cid is None:
            name, data = self.schemas[topic]
            sid = self._schema_id(name, data)
            cid = self._writer.register_channel(topic=topic, message_encoding="json",
                                                schema_id=sid, metadata={})
            self._json_channels[topic] = cid
            self._counts[topic] = 0
        # the wall time of the frame that made it (a flight decoded after it flew, too)
        self._writer.add_message(cid, log_time_ns, payload, self._wall_ns or time.time_ns())
        self._counts[topic] += 1
        if self.live is not None:
            self.live.offer(topic, payload, log_time_ns)

    def _watched(self, cb, payload: bytes, log_time_ns: int) -> None:
        try:
            cb(payload, log_time_ns)
        except Exception as exc:   # a view bug must never cost the flight's data
            self._watch_error(exc)

    def _watch_error(self, exc: BaseException) -> None:
        if isinstance(exc, OSError):
            self._failed(exc)
        else:
            self._internal_error(exc)

    # ------------------------------------------------------------ channels
    def _schema_id(self, name: str, data: bytes) -> int:
        sid = self._schema_ids.get(name)
        if sid is None:
            sid = self._writer.register_schema(name=name, encoding="jsonschema", data=data)
            self._schema_ids[name] = sid
        return sid

    def _raw_link(self, link: str, direction: str) -> _Link:
        """The raw channel and decoder of a link/direction, created on first use."""
        key = (link, direction)
        entry = self._links.get(key)
        if entry is None:
            topic = raw_topic(link, direction)
            cid = self._writer.register_channel(
                topic=topic,
                message_encoding=RAW_ENCODING,
                schema_id=0,
                metadata={"link": link, "direction": direction, "format": RAW_FORMAT},
            )
            entry = self._links[key] = _Link(cid, topic, self._watch.get(key))
            self._counts[topic] = 0
            self.undecodable[topic] = 0
        return entry

    def _msg_channel(self, link: str, direction: str, ln: _Link, cls: Any) -> tuple[int, str]:
        """(channel id, topic) of a message type on a link, created on first use."""
        entry = ln.msg.get(cls.id)
        if entry is None:
            topic = message_topic(link, direction, cls.msgname)
            sid = self._schema_id(schema_name(cls), message_schema_bytes(cls))
            cid = self._writer.register_channel(
                topic=topic,
                message_encoding="json",
                schema_id=sid,
                metadata={"link": link, "direction": direction, "msgid": str(cls.id)},
            )
            entry = ln.msg[cls.id] = (cid, topic)
            self._counts[topic] = 0
            self.schemas[topic] = (schema_name(cls), message_schema_bytes(cls))
        return entry

    # ------------------------------------------------------------ writing
    def _usable(self) -> bool:
        return self._ok

    def _failed(self, exc: BaseException) -> None:
        # Disk full, file gone...: the simulation must go on, so stop
        # recording (once, loudly) instead of raising into the lockstep loop.
        self.write_error = exc
        self._ok = False
        log.error("flight recorder %s: write failed, recording stopped: %r", self.path, exc)

    def _frame_unlocked(
        self,
        link: str,
        direction: str,
        data: bytes,
        log_time_ns: int,
        wall_time_ns: int | None = None,
        decoded=None,
    ) -> None:
        """Record one raw frame (and its decoded message(s)).  Never raises.

        The general path: first frame of a link or message type, and every frame the
        fast decoder (:mod:`.fastdecode`) declines, which pymavlink's parser then decodes.
        :meth:`frame` has the short path for the rest."""
        if not self._ok:
            return
        if wall_time_ns is None:
            wall_time_ns = time.time_ns()
        raw = data if type(data) is bytes else bytes(data)
        # Decode first (the raw copy of SETUP_SIGNING must be blanked before
        # it is written), but a decoder/JSON problem must never cost the raw
        # frame: anything failing here leaves ``jsons`` empty.
        jsons: list = []
        try:
            ln = self._raw_link(link, direction)
        except OSError as exc:
            self._failed(exc)
            return
        except Exception as exc:
            self._internal_error(exc)
            return
        rtopic = ln.topic
        try:
            r = decoded if decoded is not None else (
                self._fast(raw) if self._fast is not None else None)
            if r is not None:
                jsons.append((r[0].cls, r[2]))
            else:
                good = 0
                for m in ln.decoder.decode(raw):
                    # MAVLink_bad_data / MAVLink_unknown carry negative header ids
                    mid = m.get_msgId()
                    if mid < 0:
                        if mid == mavlink_dialect.MAVLINK_MSG_ID_UNKNOWN:
                            self.unknown[rtopic] = self.unknown.get(rtopic, 0) + 1
                        continue
                    good += 1
                    d = message_to_json(m, self._short_floats)
                    if mid == SETUP_SIGNING_ID:
                        d["secret_key"] = [0] * 32
                        raw = _blank_signing_key(raw, m)
                    jsons.append((type(m), _DUMPS(d).encode()))
                if not good:
                    self.undecodable[rtopic] += 1
                    raw = _blank_undecoded_signing(raw)
        except Exception as exc:  # a bug here must not take the simulation down
            self._internal_error(exc)
            jsons = []
            raw = _blank_undecoded_signing(raw)
        try:
            w = self._writer
            w.add_message(ln.cid, log_time_ns, raw, wall_time_ns)
            self._counts[rtopic] += 1
            for cls, payload in jsons:
                cid, topic = self._msg_channel(link, direction, ln, cls)
                w.add_message(cid, log_time_ns, payload, wall_time_ns)
                self._counts[topic] += 1
                if self.live is not None:
                    self.live.offer(topic, payload, log_time_ns)
                cb = ln.watch.get(cls.id)
                if cb is not None:
                    self._wall_ns = wall_time_ns
                    self._watched(cb, payload, log_time_ns)
            self._maybe_flush()
        except OSError as exc:
            self._failed(exc)
        except Exception as exc:
            self._internal_error(exc)

    def _internal_error(self, exc: BaseException) -> None:
        # Log the first few with traceback, then only count them: at 5000
        # frames/s a repeating error would otherwise flood the log.
        self.internal_errors += 1
        if self.internal_errors <= 3:
            log.error("flight recorder %s: internal error (#%d)", self.path, self.internal_errors, exc_info=exc)

    def _json_unlocked(
        self,
        topic: str,
        obj: dict,
        log_time_ns: int,
        wall_time_ns: int | None = None,
        schema: dict | None = None,
    ) -> None:
        """Record a JSON object on ``topic``.  ``schema`` (a JSON Schema dict)
        is used the first time a topic is seen; without it the channel is
        schemaless JSON.  NaN/inf become null."""
        if not self._usable():
            return
        try:
            payload = _DUMPS(obj).encode()
        except (ValueError, TypeError):
            payload = _DUMPS(_json_safe(obj)).encode()
        self._json_payload_unlocked(topic, payload, log_time_ns, wall_time_ns, schema)

    def _json_payload_unlocked(self, topic: str, payload: bytes, log_time_ns: int,
                               wall_time_ns: int | None, schema: dict | None) -> None:
        if wall_time_ns is None:
            wall_time_ns = time.time_ns()
        try:
            cid = self._json_channels.get(topic)
            if cid is None:
                sid = 0
                if schema is not None:
                    name = str(schema.get("title") or topic)
                    data = json.dumps(schema, separators=(",", ":")).encode()
                    sid = self._schema_id(name, data)
                    self.schemas[topic] = (name, data)
                cid = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid, metadata={})
                self._json_channels[topic] = cid
                self._counts[topic] = 0
            self._writer.add_message(cid, log_time_ns, payload, wall_time_ns)
            self._counts[topic] += 1
            if self.live is not None:
                self.live.offer(topic, payload, log_time_ns)
            self._maybe_flush()
        except OSError as exc:
            self._failed(exc)

    def _add_metadata_unlocked(self, name: str, values: dict[str, str]) -> None:
        """MCAP Metadata record (e.g. scenario name, git revision, seeds)."""
        if not self._usable():
            raise ValueError(f"flight recorder {self.path} is closed")
        self._writer.add_metadata(name, {str(k): str(v) for k, v in values.items()})
        self._flush_unlocked()

    def _add_attachment_unlocked(self, name: str, data: bytes, media_type: str, log_time_ns: int = 0) -> None:
        """MCAP Attachment record (e.g. the scenario/vehicle TOML files)."""
        if not self._usable():
            raise ValueError(f"flight recorder {self.path} is closed")
        self._writer.add_attachment(
            create_time=time.time_ns(), log_time=log_time_ns, name=name, media_type=media_type, data=bytes(data)
        )
        self._flush_unlocked()

    # ------------------------------------------------------------ flushing
    def _maybe_flush(self) -> None:
        now = time.monotonic()
        if now - self._last_flush >= self.flush_interval_s:
            self._flush_now(now)

    def _flush_now(self, now: float) -> None:
        _close_chunk_and_flush(self._writer)
        self._flush_stream()
        self._last_flush = now
        self.flush_count += 1

    def _flush_stream(self) -> None:
        self._file.flush()

    def _flush_unlocked(self) -> None:
        """Close the open chunk and hand everything to the OS now."""
        if not self._usable():
            return
        try:
            self._flush_now(time.monotonic())
        except OSError as exc:
            self._failed(exc)

    # ------------------------------------------------------------ closing
    @property
    def counts(self) -> dict[str, int]:
        """Messages written per channel topic (raw and decoded)."""
        return dict(self._counts)

    @property
    def closed(self) -> bool:
        return self._closed

    def _close_unlocked(self) -> None:
        """Write the summary/index and close the file.  Idempotent."""
        if self._closed:
            return
        self._closed = True
        self._ok = False
        try:
            if self.write_error is None:
                stats = {f"messages:{t}": str(n) for t, n in self._counts.items()}
                stats.update({f"undecodable:{t}": str(n) for t, n in self.undecodable.items()})
                stats.update({f"unknown_msgid:{t}": str(n) for t, n in self.unknown.items()})
                self._writer.add_metadata("quadftc.recorder.stats", stats)
                self._writer.finish()
        finally:
            self._file.close()

    def __enter__(self) -> "FlightRecorder":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __del__(self) -> None:  # best effort only; owners should call close()
        try:
            if not self._closed:
                self._file.flush()
        except Exception:
            pass


    # Public entry points: the lock makes the recorder shareable between threads.
    def frame(self, link: str, direction: str, data: bytes, log_time_ns: int,
              wall_time_ns: int | None = None, decoded=None) -> None:
        """Record one raw frame (and its decoded message(s)).  Never raises.  See
        the module docstring for topics, times and SETUP_SIGNING blanking.  ``decoded``: what
        the fast decoder gives for ``data``, made elsewhere (``recording.spool``'s precoder),
        or None."""
        with self._lock:
            # Short path (see .fastdecode): a known link, one whole unsigned frame of a
            # message type already seen on it, finite floats.  Anything else, and any
            # error, goes to _frame_unlocked, which handles every case.
            ln = self._links.get((link, direction))
            if ln is not None and self._ok and type(data) is bytes and self._fast is not None:
                r = decoded if decoded is not None else self._fast(data)
                if r is not None:
                    ch = ln.msg.get(r[0].msgid)
                    if ch is not None:
                        if wall_time_ns is None:
                            wall_time_ns = time.time_ns()
                        counts = self._counts
                        try:
                            self._writer.add_pair(ln.cid, data, ch[0], r[2], log_time_ns,
                                                  wall_time_ns)
                            counts[ln.topic] += 1
                            counts[ch[1]] += 1
                        except OSError as exc:
                            self._failed(exc)
                            return
                        except Exception as exc:
                            self._internal_error(exc)
                            return
                        if self.live is not None:
                            self.live.offer(ch[1], r[2], log_time_ns)
                        cb = ln.watch.get(r[0].msgid)
                        if cb is not None:
                            self._wall_ns = wall_time_ns
                            try:
                                cb(r[2], log_time_ns)
                            except Exception as exc:   # never costs the flight's data
                                self._watch_error(exc)
                        now = time.monotonic()
                        if now - self._last_flush >= self.flush_interval_s:
                            try:
                                self._flush_now(now)
                            except OSError as exc:
                                self._failed(exc)
                        return
            self._frame_unlocked(link, direction, data, log_time_ns, wall_time_ns, decoded)

    def json(self, topic: str, obj: dict, log_time_ns: int, wall_time_ns: int | None = None, schema: dict | None = None) -> None:
        """Record a JSON object on ``topic``.  ``schema`` (a JSON Schema dict)
        is used the first time a topic is seen; without it the channel is
        schemaless JSON.  NaN/inf become null."""
        with self._lock:
            self._json_unlocked(topic, obj, log_time_ns, wall_time_ns, schema)
            if self.view is not None and topic == FAULTS_TOPIC and self._ok:
                self._wall_ns = wall_time_ns or 0
                try:
                    self.view.faults(obj, log_time_ns)
                except Exception as exc:
                    self._internal_error(exc)

    def declare_json(self, topic: str, schema: dict) -> None:
        """Give the JSON channel ``topic`` its JSON Schema before its first message (for writers
        that hand over pre-encoded rows: ``json_row``, ``json_bytes``). No effect once the
        channel exists."""
        with self._lock:
            if not self._usable() or topic in self._json_channels:
                return
            try:
                name = str(schema.get("title") or topic)
                data = json.dumps(schema, separators=(",", ":")).encode()
                sid = self._schema_id(name, data)
                self.schemas[topic] = (name, data)
                cid = self._writer.register_channel(topic=topic, message_encoding="json",
                                                    schema_id=sid, metadata={})
                self._json_channels[topic] = cid
                self._counts[topic] = 0
            except OSError as exc:
                self._failed(exc)

    def json_row(self, topic: str, template: "JsonRow", values: tuple, log_time_ns: int,
                 wall_time_ns: int | None = None, payload: bytes | None = None) -> None:
        """``json(topic, template.as_dict(values), ...)``, the same bytes, formatted with the
        template (no dict, no encoder walk); rows with a NaN/inf take the ``json`` path.
        ``payload``: ``template.encode(values)`` made elsewhere, or None."""
        if payload is None:
            payload = template.encode(values)
        with self._lock:
            if payload is None:
                self._json_unlocked(topic, template.as_dict(values), log_time_ns, wall_time_ns)
            elif self._ok:
                self._json_payload_unlocked(topic, payload, log_time_ns, wall_time_ns, None)
            if self.view is not None and self._ok:   # the FDI's decision into the 3D scene
                self._wall_ns = wall_time_ns or 0
                try:
                    self.view.row(template, values, log_time_ns)
                except Exception as exc:
                    self._internal_error(exc)

    def json_bytes(self, topic: str, payload: bytes, log_time_ns: int,
                   wall_time_ns: int | None = None) -> None:
        """Record JSON already encoded by the caller (e.g. ``JsonRow.encode`` in the controller
        process): valid JSON, no NaN/inf (``json()``'s rules), written as given."""
        with self._lock:
            if self._ok:
                self._json_payload_unlocked(topic, payload, log_time_ns, wall_time_ns, None)

    def add_metadata(self, name: str, values: dict[str, str]) -> None:
        """MCAP Metadata record (e.g. scenario name, git revision, seeds)."""
        with self._lock:
            self._add_metadata_unlocked(name, values)

    def add_attachment(self, name: str, data: bytes, media_type: str, log_time_ns: int = 0) -> None:
        """MCAP Attachment record (e.g. the scenario/vehicle TOML files)."""
        with self._lock:
            self._add_attachment_unlocked(name, data, media_type, log_time_ns)

    def flush(self) -> None:
        """Close the open chunk and hand everything to the OS now."""
        with self._lock:
            self._flush_unlocked()

    def close(self) -> None:
        """Write the summary/index and close the file.  Idempotent."""
        with self._lock:
            self._close_unlocked()


def _close_chunk_and_flush(writer: Any) -> None:
    """Force out the chunk in progress and flush the writer's buffers.

    mcap >= 1.3 has a public ``Writer.flush()`` doing exactly that.  Older
    versions only have the name-mangled private ``__finalize_chunk``; this is
    the one place that would need changing if mcap's internals move.
    """
    flush = getattr(writer, "flush", None)
    if flush is not None:
        flush()
        return
    writer._Writer__finalize_chunk()  # type: ignore[attr-defined]  # pragma: no cover
    writer._Writer__flush()  # type: ignore[attr-defined]  # pragma: no cover


def _blank_undecoded_signing(raw: bytes) -> bytes:
    """A frame that did not decode (bad CRC...) but whose MAVLink 2 header
    says SETUP_SIGNING still gets its key bytes zeroed: never store a key."""
    if len(raw) > 20 and raw[0] == 0xFD and raw[7:10] == b"\x00\x01\x00":
        end = min(_V2_HEADER_LEN + _KEY_PAYLOAD_END, _V2_HEADER_LEN + raw[1], len(raw))
        out = bytearray(raw)
        start = _V2_HEADER_LEN + _KEY_PAYLOAD_START
        if end > start:
            out[start:end] = bytes(end - start)
        return bytes(out)
    return raw


def _blank_signing_key(raw: bytes, msg: Any) -> bytes:
    """Zero the secret_key bytes of a SETUP_SIGNING frame inside ``raw``.

    Only the key bytes present on the wire are zeroed (MAVLink 2 strips
    trailing zero bytes of the payload); CRC/signature are left as they were.
    """
    buf = bytes(msg.get_msgbuf())
    off = raw.find(buf)
    if off < 0 or len(buf) < _V2_HEADER_LEN or buf[0] != 0xFD:
        # Cannot locate it: blank the whole datagram rather than leak the key.
        return bytes(len(raw))
    payload_len = buf[1]
    start = off + _V2_HEADER_LEN + _KEY_PAYLOAD_START
    end = off + _V2_HEADER_LEN + min(_KEY_PAYLOAD_END, payload_len)
    if end <= start:
        return raw
    out = bytearray(raw)
    out[start:end] = bytes(end - start)
    return bytes(out)
