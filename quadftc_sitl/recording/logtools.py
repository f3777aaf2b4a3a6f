"""Tools for flight logs written by :class:`.recorder.FlightRecorder`.

* :func:`check`   - is the file a complete, indexed MCAP? what is in it?
* :func:`recover` - rewrite whatever survived of an unfinished file (crash,
  SIGKILL, full disk) as a complete, indexed MCAP.
* :func:`iter_frames` - raw MAVLink frames, in file order.
* :func:`export_tlog` - MAVLink telemetry log (Mission Planner / mavlogdump).
* :func:`export_csv`  - one CSV per JSON channel.
* :func:`replay`  - re-send recorded frames with their original timing.

Errors about the file itself (missing, empty, not MCAP, truncated, no
messages) are raised as :class:`LogError` with a message naming the file.

Conventions are those of :mod:`.recorder`: raw channels are the channels
with message encoding ``"mavlink"`` and ``link``/``direction`` metadata
(topic ``/{link}/{direction}/raw``); log_time = simulated time,
publish_time = wall time, both ns.
"""

from __future__ import annotations

import csv
import json
import os
import re
import struct
import time
import zlib
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, IndexType, Writer

from .recorder import RAW_ENCODING

__all__ = [
    "CheckResult",
    "LogError",
    "check",
    "export_csv",
    "export_tlog",
    "iter_frames",
    "recover",
    "replay",
]

MCAP_MAGIC = b"\x89MCAP0\r\n"
_FOOTER_RECORD_LEN = 1 + 8 + 8 + 8 + 4  # opcode, length, summary_start, summary_offset_start, crc


class LogError(Exception):
    """A flight log cannot be used as asked (message names the file).

    ``result`` holds the partial :class:`CheckResult` when one was computed
    (e.g. for a truncated file: what is still readable).
    """

    def __init__(self, message: str, result: "CheckResult | None" = None) -> None:
        super().__init__(message)
        self.result = result


@dataclass
class CheckResult:
    path: str
    complete: bool  # footer, trailing magic and summary present and consistent
    summary: bool  # summary section (statistics, indexes) present
    indexed: bool  # chunk indexes present in the summary
    message_count: int
    channel_counts: dict[str, int] = field(default_factory=dict)  # topic -> messages
    start_ns: int | None = None  # log_time range
    end_ns: int | None = None
    schema_count: int = 0
    channel_count: int = 0
    metadata_count: int = 0
    attachment_count: int = 0
    profile: str = ""
    library: str = ""
    readable_bytes: int | None = None  # unfinished files: bytes up to the first broken record
    error: str | None = None  # why the file is not complete, if it is not

    @property
    def duration_s(self) -> float:
        if self.start_ns is None or self.end_ns is None:
            return 0.0
        return (self.end_ns - self.start_ns) / 1e9


# ---------------------------------------------------------------- helpers


def _open_checked(path: str | os.PathLike) -> tuple[str, Any]:
    """Open a file that at least starts like an MCAP, or raise LogError."""
    p = os.fspath(path)
    try:
        size = os.path.getsize(p)
        f = open(p, "rb")
    except OSError as exc:
        raise LogError(f"{p}: cannot open flight log: {exc.strerror or exc}") from None
    if size == 0:
        f.close()
        raise LogError(f"{p}: empty file, not a flight log (recorder died before writing anything?)")
    head = f.read(len(MCAP_MAGIC))
    if head != MCAP_MAGIC:
        f.close()
        if MCAP_MAGIC.startswith(head):
            raise LogError(f"{p}: truncated inside the MCAP magic ({size} bytes), nothing recoverable")
        raise LogError(f"{p}: not an MCAP file (bad magic {head[:8]!r})")
    f.seek(0)
    return p, f


class _Stream:
    """Records of the data section, in file order, stopping cleanly at the
    first broken record (truncated or corrupt) and at DataEnd.

    ``error`` says why it stopped early (None: clean end); ``good_bytes``
    is the offset just after the last good record.
    """

    def __init__(self, f: Any) -> None:
        self._f = f
        self.error: str | None = None
        self.good_bytes = 0
        self.clean_end = False

    def __iter__(self) -> Iterator[Any]:
        self._f.seek(0)
        # emit_chunks: we break chunks up ourselves so a broken chunk is
        # dropped whole, and validate chunk CRCs so corruption is noticed.
        records = StreamReader(self._f, emit_chunks=True, validate_crcs=True, record_size_limit=1 << 31).records
        while True:
            try:
                rec = next(records)
                inner = breakup_chunk(rec, validate_crc=True) if isinstance(rec, Chunk) else None
            except StopIteration:
                self.clean_end = True
                return
            except Exception as exc:
                # Anything can come out of a torn record: EndOfFile, struct
                # errors, zstd errors, CRC errors, UnicodeDecodeError...
                self.error = _describe(exc)
                return
            self.good_bytes = self._f.tell()
            if isinstance(rec, DataEnd) or isinstance(rec, Footer):
                self.clean_end = True
                return
            if inner is not None:
                yield from inner
            else:
                yield rec


def _describe(exc: BaseException) -> str:
    name = type(exc).__name__
    if name == "EndOfFile" or isinstance(exc, struct.error):
        return "file ends in the middle of a record (truncated: recorder killed or not closed?)"
    return f"broken record ({name}: {exc})"


def _check_footer(f: Any, size: int) -> tuple[bool, str | None]:
    """Trailing magic + footer + summary CRC.  Returns (ok, why-not)."""
    if size < 2 * len(MCAP_MAGIC) + _FOOTER_RECORD_LEN:
        return False, "too short to hold a footer (truncated)"
    f.seek(size - len(MCAP_MAGIC))
    if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
        return False, "no trailing magic: file was not closed (truncated or recorder killed)"
    footer_pos = size - len(MCAP_MAGIC) - _FOOTER_RECORD_LEN
    f.seek(footer_pos)
    raw = f.read(_FOOTER_RECORD_LEN)
    opcode, length, summary_start, summary_offset_start, crc = struct.unpack("<BQQQI", raw)
    if opcode != 0x02 or length != 20:
        return False, "no footer record before the trailing magic"
    if crc != 0:
        start = summary_start if summary_start else footer_pos
        if not (0 < start <= footer_pos):
            return False, "footer points outside the file"
        f.seek(start)
        data = f.read(footer_pos - start) + raw[: 1 + 8 + 8 + 8]
        if zlib.crc32(data) != crc:
            return False, "summary CRC mismatch (file damaged)"
    return True, None


def _result_from_summary(p: str, f: Any) -> CheckResult:
    f.seek(0)
    reader = make_reader(f)
    header = reader.get_header()
    summary = reader.get_summary()
    if summary is None or summary.statistics is None:
        # Complete but unindexed (not written by us): count by reading.
        res = _result_from_stream(p, f)
        res.complete, res.error = True, None
        return res
    st = summary.statistics
    counts = {}
    for cid, n in st.channel_message_counts.items():
        ch = summary.channels.get(cid)
        topic = ch.topic if ch else f"<channel {cid}>"
        counts[topic] = counts.get(topic, 0) + n
    return CheckResult(
        path=p,
        complete=True,
        summary=True,
        indexed=bool(summary.chunk_indexes),
        message_count=st.message_count,
        channel_counts=counts,
        start_ns=st.message_start_time if st.message_count else None,
        end_ns=st.message_end_time if st.message_count else None,
        schema_count=st.schema_count,
        channel_count=st.channel_count,
        metadata_count=st.metadata_count,
        attachment_count=st.attachment_count,
        profile=header.profile,
        library=header.library,
    )


def _result_from_stream(p: str, f: Any) -> CheckResult:
    stream = _Stream(f)
    channels: dict[int, Channel] = {}
    counts: dict[str, int] = {}
    res = CheckResult(path=p, complete=False, summary=False, indexed=False, message_count=0)
    schemas = set()
    for rec in stream:
        if isinstance(rec, Message):
            res.message_count += 1
            ch = channels.get(rec.channel_id)
            topic = ch.topic if ch else f"<channel {rec.channel_id}>"
            counts[topic] = counts.get(topic, 0) + 1
            t = rec.log_time
            res.start_ns = t if res.start_ns is None else min(res.start_ns, t)
            res.end_ns = t if res.end_ns is None else max(res.end_ns, t)
        elif isinstance(rec, Channel):
            channels[rec.id] = rec
        elif isinstance(rec, Schema):
            schemas.add(rec.id)
        elif isinstance(rec, Metadata):
            res.metadata_count += 1
        elif isinstance(rec, Attachment):
            res.attachment_count += 1
        elif isinstance(rec, Header):
            res.profile, res.library = rec.profile, rec.library
    res.channel_counts = counts
    res.channel_count = len(channels)
    res.schema_count = len(schemas)
    res.readable_bytes = stream.good_bytes
    res.error = stream.error or ("no summary/footer" if not stream.clean_end else None)
    return res


# ---------------------------------------------------------------- check


def check(path: str | os.PathLike, *, require_complete: bool = True) -> CheckResult:
    """Check a flight log.

    A complete file (footer, trailing magic, summary CRC all right) is
    described from its summary.  An unfinished file (truncated, recorder
    killed) is read up to its first broken record: with
    ``require_complete=True`` (default) that raises :class:`LogError` (whose
    ``result`` tells what is readable, and the message suggests
    :func:`recover`); with ``require_complete=False`` the result is returned
    with ``complete=False`` and ``error`` set.  Missing, empty, non-MCAP
    files and files holding no messages always raise :class:`LogError`.
    """
    p, f = _open_checked(path)
    with f:
        size = os.fstat(f.fileno()).st_size
        ok, why = _check_footer(f, size)
        try:
            if ok:
                res = _result_from_summary(p, f)
            else:
                res = _result_from_stream(p, f)
                # the stream's reason is the more precise one when there is one
                res.error = why if res.error in (None, "no summary/footer") else res.error
        except (McapError, struct.error, ValueError, UnicodeDecodeError) as exc:
            raise LogError(f"{p}: unreadable MCAP ({type(exc).__name__}: {exc})") from None
    if res.message_count == 0:
        state = "complete" if res.complete else f"unfinished: {res.error}"
        raise LogError(f"{p}: holds no messages ({state})", res)
    if not res.complete and require_complete:
        raise LogError(
            f"{p}: unfinished flight log: {res.error}; {res.message_count} messages readable "
            f"in the first {res.readable_bytes} of {size} bytes; run recover() to repair it",
            res,
        )
    return res


# ---------------------------------------------------------------- recover


def recover(path: str | os.PathLike, out: str | os.PathLike) -> CheckResult:
    """Copy everything readable of ``path`` into a complete, indexed MCAP ``out``.

    Schemas, channels, messages, metadata and attachments that survived are
    kept (in file order, same times and sequence numbers); reading stops at
    the first broken record.  A ``quadftc.recovery`` metadata record notes
    the source and where it broke.  Returns :func:`check` of ``out``.
    """
    p, f = _open_checked(path)
    o = os.fspath(out)
    if os.path.abspath(o) == os.path.abspath(p):
        f.close()
        raise LogError(f"{p}: recover() needs a different output file")
    schema_map: dict[int, int] = {}
    pending_channels: dict[int, Channel] = {}
    channel_map: dict[int, int] = {}
    n_msgs = 0
    with f, open(o, "wb") as of:
        stream = _Stream(f)
        writer = Writer(of, compression=_compression(), index_types=IndexType.ALL)
        started = False
        for rec in stream:
            if isinstance(rec, Header):
                writer.start(profile=rec.profile, library=rec.library)
                started = True
                continue
            if not started:  # no header: should not happen after the magic check
                writer.start(profile="", library="quadftc-sitl recover")
                started = True
            if isinstance(rec, Schema):
                # Schemas/channels are repeated in every chunk by some writers:
                # register each id once, and ids are re-numbered by Writer.
                if rec.id not in schema_map:
                    schema_map[rec.id] = writer.register_schema(rec.name, rec.encoding, rec.data)
            elif isinstance(rec, Channel):
                if rec.id not in channel_map and rec.id not in pending_channels:
                    pending_channels[rec.id] = rec
            elif isinstance(rec, Message):
                cid = channel_map.get(rec.channel_id)
                if cid is None:
                    ch = pending_channels.pop(rec.channel_id, None)
                    if ch is None:
                        continue  # message without its channel: cannot be interpreted
                    sid = schema_map.get(ch.schema_id, 0) if ch.schema_id else 0
                    cid = writer.register_channel(ch.topic, ch.message_encoding, sid, dict(ch.metadata))
                    channel_map[rec.channel_id] = cid
                writer.add_message(cid, rec.log_time, rec.data, rec.publish_time, rec.sequence)
                n_msgs += 1
            elif isinstance(rec, Metadata):
                writer.add_metadata(rec.name, dict(rec.metadata))
            elif isinstance(rec, Attachment):
                writer.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data)
        if not started:
            writer.start(profile="", library="quadftc-sitl recover")
        writer.add_metadata(
            "quadftc.recovery",
            {
                "source": p,
                "source_bytes": str(os.path.getsize(p)),
                "readable_bytes": str(stream.good_bytes),
                "stopped_because": stream.error or "clean end",
                "messages": str(n_msgs),
            },
        )
        writer.finish()
    if n_msgs == 0:
        os.unlink(o)
        raise LogError(f"{p}: nothing recoverable, no message survived ({stream.error or 'clean end'})")
    return check(o)


def _compression() -> CompressionType:
    try:
        import zstandard  # noqa: F401
    except ImportError:
        return CompressionType.NONE
    return CompressionType.ZSTD


# ---------------------------------------------------------------- reading


def _is_raw(ch: Channel) -> bool:
    return ch.message_encoding == RAW_ENCODING and "link" in ch.metadata and "direction" in ch.metadata


def _wanted(ch: Channel, link: str | None, direction: str | None) -> bool:
    return (
        _is_raw(ch)
        and (link is None or ch.metadata["link"] == link)
        and (direction is None or ch.metadata["direction"] == direction)
    )


def _iter_channel_messages(path: str | os.PathLike, want: Callable[[Channel], bool]) -> Iterator[tuple[Any, Channel, Message]]:
    """(schema, channel, message) for channels ``want`` accepts, in file order.

    Uses the index of complete files; falls back to streaming (up to the
    first broken record) for unfinished ones.
    """
    p, f = _open_checked(path)
    with f:
        size = os.fstat(f.fileno()).st_size
        ok, _ = _check_footer(f, size)
        summary = None
        if ok:
            f.seek(0)
            reader = make_reader(f)
            summary = reader.get_summary()
        if summary is not None and summary.chunk_indexes:
            topics = [c.topic for c in summary.channels.values() if want(c)]
            if not topics:
                return
            for schema, ch, msg in reader.iter_messages(topics=topics, log_time_order=False):
                if want(ch):
                    yield schema, ch, msg
            return
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        for rec in _Stream(f):
            if isinstance(rec, Message):
                ch = channels.get(rec.channel_id)
                if ch is not None and want(ch):
                    yield schemas.get(ch.schema_id), ch, rec
            elif isinstance(rec, Channel):
                channels[rec.id] = rec
            elif isinstance(rec, Schema):
                schemas[rec.id] = rec


def iter_frames(
    path: str | os.PathLike,
    link: str | None = None,
    direction: str | None = None,
    start_ns: int | None = None,
    end_ns: int | None = None,
) -> Iterator[tuple[int, int, str, str, bytes]]:
    """Yield ``(log_time_ns, publish_time_ns, link, direction, raw_bytes)``
    of the raw channels, in file order (= recording order), optionally
    filtered by link, direction and log_time (``start_ns <= t < end_ns``).
    Works on complete and (streaming up to the first broken record)
    unfinished files."""
    for _, ch, msg in _iter_channel_messages(path, lambda c: _wanted(c, link, direction)):
        t = msg.log_time
        if start_ns is not None and t < start_ns:
            continue
        if end_ns is not None and t >= end_ns:
            continue
        yield t, msg.publish_time, ch.metadata["link"], ch.metadata["direction"], msg.data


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
    from pymavlink import mavutil

    if speed <= 0:
        raise ValueError("speed must be > 0")
    info = check(path, require_complete=False)
    t0 = info.start_ns or 0
    start_ns = None if start_s is None else t0 + int(start_s * 1e9)
    end_ns = None if end_s is None else t0 + int(end_s * 1e9)
    conn = mavutil.mavlink_connection(connection_string, source_system=source_system)
    sent = 0
    try:
        first_pub = None
        mono0 = 0.0
        for log_t, pub, _, _, raw in iter_frames(path, link, direction, start_ns, end_ns):
            if first_pub is None:
                first_pub, mono0 = pub, clock()
            deadline = mono0 + (pub - first_pub) / 1e9 / speed
            delay = deadline - clock()
            if delay > 0:
                sleep(delay)
            conn.write(raw)
            sent += 1
            if progress is not None:
                progress(sent, (log_t - t0) / 1e9)
    finally:
        conn.close()
    return sent
