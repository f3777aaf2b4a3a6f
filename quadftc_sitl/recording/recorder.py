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
The file is chunked (zstd when available).  On each write, if more than
``flush_interval_s`` of wall time (``time.monotonic``) passed since the last
flush, the open chunk is closed and the file flushed to the OS (no fsync: we
protect against the process dying, e.g. SIGKILL, not against power loss), so
a killed process loses at most about ``flush_interval_s`` of data.  A file
without its summary can be repaired with :func:`.logtools.recover`.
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

from mcap.writer import CompressionType, IndexType, Writer
from pymavlink.dialects.v20 import common as mavlink_dialect

from .schemas import message_schema_bytes, message_to_json, schema_name

__all__ = ["FlightRecorder", "RAW_ENCODING", "raw_topic", "message_topic"]

log = logging.getLogger(__name__)

RAW_ENCODING = "mavlink"
RAW_FORMAT = "mavlink-frames"
SETUP_SIGNING_ID = 256
# SETUP_SIGNING wire payload: initial_timestamp u64, target_system u8,
# target_component u8, secret_key u8[32]  (pymavlink ordered_fieldnames).
_KEY_PAYLOAD_START = 10
_KEY_PAYLOAD_END = 42
_V2_HEADER_LEN = 10

_DUMPS = json.JSONEncoder(separators=(",", ":"), allow_nan=False).encode


def raw_topic(link: str, direction: str) -> str:
    return f"/{link}/{direction}/raw"


def message_topic(link: str, direction: str, msgname: str) -> str:
    return f"/{link}/{direction}/{msgname}"


def _compression() -> CompressionType:
    try:
        import zstandard  # noqa: F401
    except ImportError:
        return CompressionType.NONE
    return CompressionType.ZSTD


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


class FlightRecorder:
    """Records MAVLink frames and JSON data into a chunked, indexed MCAP file.

    Thread-safe (one lock around each call), so an rx thread and a tx path
    may share one recorder.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        flush_interval_s: float = 1.0,
        profile: str = "",
        library: str = "quadftc-sitl",
        chunk_size: int = 512 * 1024,
    ) -> None:
        self.path = os.fspath(path)
        self._lock = threading.Lock()
        self.flush_interval_s = float(flush_interval_s)
        self._file = open(self.path, "wb")
        self._writer = Writer(
            self._file,
            chunk_size=chunk_size,
            compression=_compression(),
            index_types=IndexType.ALL,
            enable_crcs=True,
        )
        self._writer.start(profile=profile, library=library)
        self._flush_stream()  # header on disk at once: even a tiny file is recognisable
        self._last_flush = time.monotonic()
        self._closed = False
        self.write_error: BaseException | None = None
        self.internal_errors = 0  # bugs caught in frame(); the raw frame is still written
        self.flush_count = 0  # number of periodic/explicit flushes done (tests, monitoring)

        self._counts: dict[str, int] = {}
        # Caches so the hot path does no string building or registration work.
        self._raw_links: dict[tuple[str, str], tuple[int, str, _Decoder]] = {}
        self._msg_channels: dict[tuple[str, str, str], tuple[int, str]] = {}
        self._json_channels: dict[str, int] = {}
        self._schema_ids: dict[str, int] = {}  # schema name -> id
        self.undecodable: dict[str, int] = {}  # raw topic -> frames with no decodable message
        self.unknown: dict[str, int] = {}  # raw topic -> messages with ids not in the dialect

    # ------------------------------------------------------------ channels
    def _schema_id(self, name: str, data: bytes) -> int:
        sid = self._schema_ids.get(name)
        if sid is None:
            sid = self._writer.register_schema(name=name, encoding="jsonschema", data=data)
            self._schema_ids[name] = sid
        return sid

    def _raw_link(self, link: str, direction: str) -> tuple[int, str, _Decoder]:
        """(channel id, topic, decoder) of a link/direction, created on first use."""
        key = (link, direction)
        entry = self._raw_links.get(key)
        if entry is None:
            topic = raw_topic(link, direction)
            cid = self._writer.register_channel(
                topic=topic,
                message_encoding=RAW_ENCODING,
                schema_id=0,
                metadata={"link": link, "direction": direction, "format": RAW_FORMAT},
            )
            entry = self._raw_links[key] = (cid, topic, _Decoder())
            self._counts[topic] = 0
            self.undecodable[topic] = 0
        return entry

    def _msg_channel(self, link: str, direction: str, msg: Any) -> tuple[int, str]:
        key = (link, direction, msg.msgname)
        entry = self._msg_channels.get(key)
        if entry is None:
            topic = message_topic(link, direction, msg.msgname)
            sid = self._schema_id(schema_name(msg), message_schema_bytes(msg))
            cid = self._writer.register_channel(
                topic=topic,
                message_encoding="json",
                schema_id=sid,
                metadata={"link": link, "direction": direction, "msgid": str(msg.id)},
            )
            entry = self._msg_channels[key] = (cid, topic)
            self._counts[topic] = 0
        return entry

    # ------------------------------------------------------------ writing
    def _usable(self) -> bool:
        return not self._closed and self.write_error is None

    def _failed(self, exc: BaseException) -> None:
        # Disk full, file gone...: the simulation must go on, so stop
        # recording (once, loudly) instead of raising into the lockstep loop.
        self.write_error = exc
        log.error("flight recorder %s: write failed, recording stopped: %r", self.path, exc)

    def _frame_unlocked(
        self,
        link: str,
        direction: str,
        data: bytes,
        log_time_ns: int,
        wall_time_ns: int | None = None,
    ) -> None:
        """Record one raw frame (and its decoded message(s)).  Never raises."""
        if not self._usable():
            return
        if wall_time_ns is None:
            wall_time_ns = time.time_ns()
        raw = data if type(data) is bytes else bytes(data)
        # Decode first (the raw copy of SETUP_SIGNING must be blanked before
        # it is written), but a decoder/JSON problem must never cost the raw
        # frame: anything failing here leaves ``jsons`` empty.
        jsons: list = []
        try:
            raw_cid, rtopic, decoder = self._raw_link(link, direction)
        except OSError as exc:
            self._failed(exc)
            return
        except Exception as exc:
            self._internal_error(exc)
            return
        try:
            good = 0
            for m in decoder.decode(raw):
                # MAVLink_bad_data / MAVLink_unknown carry negative header ids
                mid = m.get_msgId()
                if mid < 0:
                    if mid == mavlink_dialect.MAVLINK_MSG_ID_UNKNOWN:
                        self.unknown[rtopic] = self.unknown.get(rtopic, 0) + 1
                    continue
                good += 1
                d = message_to_json(m)
                if mid == SETUP_SIGNING_ID:
                    d["secret_key"] = [0] * 32
                    raw = _blank_signing_key(raw, m)
                jsons.append((m, _DUMPS(d).encode()))
            if not good:
                self.undecodable[rtopic] += 1
                raw = _blank_undecoded_signing(raw)
        except Exception as exc:  # a bug here must not take the simulation down
            self._internal_error(exc)
            jsons = []
            raw = _blank_undecoded_signing(raw)
        try:
            w = self._writer
            w.add_message(raw_cid, log_time_ns, raw, wall_time_ns)
            self._counts[rtopic] += 1
            for m, payload in jsons:
                cid, topic = self._msg_channel(link, direction, m)
                w.add_message(cid, log_time_ns, payload, wall_time_ns)
                self._counts[topic] += 1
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
        if wall_time_ns is None:
            wall_time_ns = time.time_ns()
        try:
            payload = _DUMPS(obj).encode()
        except (ValueError, TypeError):
            payload = _DUMPS(_json_safe(obj)).encode()
        try:
            cid = self._json_channels.get(topic)
            if cid is None:
                sid = 0
                if schema is not None:
                    name = str(schema.get("title") or topic)
                    sid = self._schema_id(name, json.dumps(schema, separators=(",", ":")).encode())
                cid = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=sid, metadata={})
                self._json_channels[topic] = cid
                self._counts[topic] = 0
            self._writer.add_message(cid, log_time_ns, payload, wall_time_ns)
            self._counts[topic] += 1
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
    def frame(self, link: str, direction: str, data: bytes, log_time_ns: int, wall_time_ns: int | None = None) -> None:
        """Record one raw frame (and its decoded message(s)).  Never raises.  See
        the module docstring for topics, times and SETUP_SIGNING blanking."""
        with self._lock:
            self._frame_unlocked(link, direction, data, log_time_ns, wall_time_ns)

    def json(self, topic: str, obj: dict, log_time_ns: int, wall_time_ns: int | None = None, schema: dict | None = None) -> None:
        """Record a JSON object on ``topic``.  ``schema`` (a JSON Schema dict)
        is used the first time a topic is seen; without it the channel is
        schemaless JSON.  NaN/inf become null."""
        with self._lock:
            self._json_unlocked(topic, obj, log_time_ns, wall_time_ns, schema)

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


def _close_chunk_and_flush(writer: Writer) -> None:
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
