"""A flight rebuilt from its MCAP file alone: :func:`load_flight`, and :func:`write_flight`.

``load_flight(path) -> (FlightLog, Scenario | None, meta)`` reads the topics, metadata and
attachments named in :mod:`.topics`:

* one :class:`~quadftc_sitl.logrow.FlightLog` row per controller step
  (``/controller/internals``): step ``k = round(t_s / dt)``, ``t = k * dt`` (what
  ``sim.simulate`` stores), attitude, reference, error, motors and the law's internals
  (``torque`` and ``thrust`` go to ``extra``).  A step logged twice keeps its first row;
* ``losses``: the ``/vehicle/faults`` changes forward-filled: a change applies to the steps
  from its ``step`` on (or, without ``step``, to the steps with ``t >= t_s``, 1e-9 s
  tolerance, the comparison ``simulate`` makes); healthy before the first change;
* the scenario, parsed from the attached scenario TOML with its ``vehicle`` path pointed at
  the attached ``vehicle.toml`` (in a temporary folder; :func:`scenario.load_scenario` does
  the validation); ``None`` if the file has no such attachments or they do not parse (the
  reason is in ``meta["scenario_error"]``);
* ``fault_times``: ``scenario.faults.onsets()`` when the scenario parsed, else the times at
  which the recorded losses changed;
* ``meta``: ``path``, ``law``, ``preset``, ``scenario`` (name), ``dt_s``, ``run`` (the
  ``quadftc.run`` metadata), ``metadata`` (every metadata record, name -> dict),
  ``attachments`` (name -> media type), ``scenario_error``.

The file is read once, one MCAP chunk at a time, the rows going straight into numpy columns
(preallocated from the summary's message count): memory is about the arrays themselves.

Errors about the file (missing, not MCAP, truncated: run ``quadftc log recover``, no
messages, no flight in it) raise :class:`.logtools.LogError` with a message naming the file.

``write_flight(path, log, scenario, ...)`` writes a FlightLog in the same layout (tests, and
in-process flights one wants to keep).
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import struct
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Chunk
from mcap.stream_reader import get_chunk_data_stream

from ..logrow import FDI_KEYS, SCALARS, FlightLog
from .logtools import LogError, check
from .topics import (
    FAULTS_TOPIC,
    INTERNALS_FIXED,
    INTERNALS_TOPIC,
    RUN_METADATA,
    TOML_MEDIA_TYPE,
    VEHICLE_ATTACHMENT,
)

__all__ = ["load_flight", "scenario_from_attachments", "write_flight"]

_TOL_S = 1e-9


# ------------------------------------------------------------------ scenario


_VEHICLE_KEY = re.compile(r"""^(\s*vehicle\s*=\s*)("(?:[^"\\]|\\.)*"|'[^']*')(.*)$""")
_TABLE = re.compile(r"^\s*\[")


def _point_vehicle_at(text: str, vehicle_file: str) -> str:
    """The scenario text with its top-level ``vehicle = "..."`` replaced by ``vehicle_file``
    (added if the scenario relies on the default)."""
    lines = text.splitlines(keepends=True)
    for i, line in enumerate(lines):
        if _TABLE.match(line):
            break  # top-level keys come before the first table
        m = _VEHICLE_KEY.match(line.rstrip("\r\n"))
        if m:
            lines[i] = f"{m.group(1)}{json.dumps(vehicle_file)}{m.group(3)}\n"
            return "".join(lines)
    return f"vehicle = {json.dumps(vehicle_file)}\n" + text


def scenario_from_attachments(attachments: dict[str, bytes], scenario_name: str | None = None,
                              original_path: str | None = None):
    """Parse the attached scenario (+ ``vehicle.toml``) into a Scenario.

    ``attachments``: name -> data.  The scenario attachment is the TOML whose name is the
    basename of ``original_path`` if given, else the only TOML other than the vehicle.
    Raises ValueError (ConfigError included) saying why it cannot.
    """
    from ..scenario import load_scenario

    if VEHICLE_ATTACHMENT not in attachments:
        raise ValueError(f"no {VEHICLE_ATTACHMENT} attachment")
    names = [n for n in attachments if n != VEHICLE_ATTACHMENT and n.endswith(".toml")]
    if original_path and os.path.basename(original_path) in attachments:
        name = os.path.basename(original_path)
    elif len(names) == 1:
        name = names[0]
    elif scenario_name and f"{scenario_name}.toml" in attachments:
        name = f"{scenario_name}.toml"
    else:
        raise ValueError(f"no scenario attachment (TOML attachments: {sorted(names) or 'none'})")
    try:
        text = attachments[name].decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"scenario attachment {name} is not UTF-8: {exc}") from None
    with tempfile.TemporaryDirectory(prefix="quadftc-scenario-") as d:
        (Path(d) / VEHICLE_ATTACHMENT).write_bytes(attachments[VEHICLE_ATTACHMENT])
        sc_path = Path(d) / (name if name != VEHICLE_ATTACHMENT else "scenario.toml")
        sc_path.write_text(_point_vehicle_at(text, VEHICLE_ATTACHMENT), encoding="utf-8")
        sc = load_scenario(sc_path)
    # as if read from where it was flown from: its own path and text
    return dataclasses.replace(sc, path=original_path or name, source=text)


# ------------------------------------------------------------------ reading
#
# One pass over the file, one MCAP chunk in memory at a time: each controller row is parsed
# (json.loads) and goes into a block of at most _BLOCK rows, which becomes numpy columns
# (np.array over the block: the dtype, shape and values np.array over all rows would give) in
# arrays preallocated from the summary's message count (grown by doubling without one).  Only
# after the last row are the steps known (dt may come from the rows): the steps are then sorted
# and deduplicated (first row wins) by indexing the columns, a no-op for the usual in-order file.

_BLOCK = 4096
_MAX_PREALLOC = 1 << 24  # rows: a damaged count does not allocate beyond this (it grows instead)
_RECORD = struct.Struct("<BQ")  # opcode, length
_CHANNEL_ID = struct.Struct("<H")
_MESSAGE = int(Opcode.MESSAGE)
_MESSAGE_HEAD = 22  # channel id, sequence, log time, publish time


class _Rows:
    """The controller rows as numpy columns, filled a block at a time.

    ``ts`` (the ``t_s`` column) and ``cols`` (every other key) hold ``n`` rows in arrival order;
    ``runs`` lists ``(first row, keys)`` for each run of consecutive rows with the same keys
    (one run in a normal flight).  The first row that is not as expected stops the filling
    (``error``); the rows are still counted.
    """

    def __init__(self, capacity: int = 0):
        self.n = 0
        self.cap = max(1, min(capacity, _MAX_PREALLOC)) if capacity > 0 else _BLOCK
        self.ts: np.ndarray | None = None
        self.cols: dict[str, np.ndarray] = {}
        self.runs: list[tuple[int, tuple]] = []
        self.error: BaseException | None = None
        self._block: list[dict] = []
        self._keys: tuple | None = None
        self._filled = 0

    def add(self, row: Any) -> None:
        self.n += 1
        if self.error is not None:
            return
        if type(row) is not dict:
            self._fail(TypeError(f"a row is {type(row).__name__}, not an object"))
            return
        keys = tuple(row)
        if keys != self._keys:
            self._flush()
            self._keys = keys
            self.runs.append((self.n - 1, keys))
        self._block.append(row)
        if len(self._block) >= _BLOCK:
            self._flush()

    def finish(self) -> "_Rows":
        self._flush()
        if self.error is None and self.ts is not None:
            n = self.n
            if len(self.ts) != n:  # grown past the count: trim (a copy, so the spare room goes)
                self.ts = self.ts[:n].copy()
                self.cols = {k: v[:n].copy() for k, v in self.cols.items()}
        return self

    def _fail(self, exc: BaseException) -> None:
        self.error = exc
        self._block = []
        self.ts = None
        self.cols = {}

    def _flush(self) -> None:
        block, self._block = self._block, []
        if not block or self.error is not None:
            return
        try:
            self._convert(block)
        except (KeyError, TypeError, ValueError, IndexError, OverflowError) as exc:
            self._fail(exc)

    def _column(self, key: str, v: np.ndarray, a: int) -> None:
        col = self.cols.get(key)
        if col is None:
            col = self.cols[key] = np.zeros((self.cap,) + v.shape[1:], dtype=v.dtype)
        elif col.shape[1:] != v.shape[1:]:
            raise ValueError(f"{key!r} changes shape from {col.shape[1:]} to {v.shape[1:]}")
        elif col.dtype != v.dtype and np.result_type(col.dtype, v.dtype) != col.dtype:
            col = self.cols[key] = col.astype(np.result_type(col.dtype, v.dtype))
        col[a:a + len(v)] = v

    def _convert(self, block: list[dict]) -> None:
        a, m = self._filled, len(block)
        if a + m > self.cap:
            self._grow(a + m)
        for key in self._keys:
            v = np.array([r[key] for r in block])  # None (a NaN/inf recorded as null): object
            if key == "t_s":
                if v.ndim != 1 or v.dtype.kind not in "biuf":
                    raise TypeError("'t_s' is not a number")
                if self.ts is None:
                    self.ts = np.zeros(self.cap)
                self.ts[a:a + m] = v
            elif key not in SCALARS and v.ndim < 2:  # what tuple(r[key]) refused before
                raise TypeError(f"{key!r} is a number, not a list")
            else:
                self._column(key, v, a)
        if "t_s" not in self._keys:
            raise KeyError("t_s")
        self._filled = a + m

    def _grow(self, need: int) -> None:
        cap = self.cap
        while cap < need:
            cap *= 2

        def grown(x: np.ndarray) -> np.ndarray:
            y = np.zeros((cap,) + x.shape[1:], dtype=x.dtype)
            y[:self._filled] = x[:self._filled]
            return y

        if self.ts is not None:
            self.ts = grown(self.ts)
        self.cols = {k: grown(v) for k, v in self.cols.items()}
        self.cap = cap


def _messages(reader, f, summary, topics: list[str]):
    """``(topic, data)`` of the messages on ``topics`` in file order (what
    ``iter_messages(topics, log_time_order=False)`` yields), one chunk in memory at a time.

    The mcap reader's own file-order iteration queues every message of every chunk before
    yielding the first one (and makes an object of every record, all topics): here the chunks
    the summary indexes are decompressed one by one and their records walked with ``struct``.
    Files without chunk indexes go through the reader.
    """
    if not summary.chunk_indexes:
        for _, ch, msg in reader.iter_messages(topics=topics, log_time_order=False):
            yield ch.topic, msg.data
        return
    wanted = {cid: ch.topic for cid, ch in summary.channels.items() if ch.topic in topics}
    record, channel_id = _RECORD.unpack_from, _CHANNEL_ID.unpack_from
    for ci in summary.chunk_indexes:
        if ci.message_index_offsets and not any(c in wanted for c in ci.message_index_offsets):
            continue
        f.seek(ci.chunk_start_offset + 1 + 8)
        chunk = Chunk.read(ReadDataStream(f))
        stream, size = get_chunk_data_stream(chunk)
        del chunk
        data = stream.read(size) if size else b""
        del stream
        if len(data) != size:
            raise McapError(f"chunk at {ci.chunk_start_offset}: {len(data)} of {size} bytes")
        pos = 0
        while pos < size:
            op, length = record(data, pos)
            body = pos + 9
            pos = body + length
            if op == _MESSAGE:
                if length < _MESSAGE_HEAD or pos > size:
                    raise McapError(f"chunk at {ci.chunk_start_offset}: a message record is cut")
                topic = wanted.get(channel_id(data, body)[0])
                if topic is not None:
                    yield topic, data[body + _MESSAGE_HEAD:pos]
        if pos != size:
            raise McapError(f"chunk at {ci.chunk_start_offset}: a record is cut")


_SCAN = json.JSONDecoder().scan_once  # json.loads' C scanner, without its Python layers


def _loads(data: bytes) -> Any:
    """``json.loads(data)``: the usual message (UTF-8, one value, nothing around it) goes to the
    scanner directly (~15 % faster); anything else, errors included, to json.loads."""
    try:
        text = data.decode()
        doc, end = _SCAN(text, 0)
        if end == len(text):
            return doc
    except (ValueError, StopIteration):
        pass
    return json.loads(data)


def _read(path: str) -> tuple[_Rows, list[dict], dict[str, dict], dict[str, tuple[str, bytes]]]:
    faults: list[dict] = []
    loads = _loads
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        rows = _Rows()
        if summary is not None:
            topics = {c.topic for c in summary.channels.values()}
            want = [t for t in (INTERNALS_TOPIC, FAULTS_TOPIC) if t in topics]
            counts = summary.statistics.channel_message_counts if summary.statistics else {}
            rows = _Rows(sum(counts.get(cid, 0) for cid, c in summary.channels.items()
                             if c.topic == INTERNALS_TOPIC))
            add = rows.add
            if want:
                for topic, data in _messages(reader, f, summary, want):
                    try:
                        doc = loads(data)
                    except ValueError:
                        raise LogError(f"{path}: {topic} holds a message that is not JSON") from None
                    if topic == INTERNALS_TOPIC:
                        add(doc)
                    else:
                        faults.append(doc)
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = {a.name: (a.media_type, bytes(a.data)) for a in reader.iter_attachments()}
    return rows.finish(), faults, metadata, attachments


def _float(s: Any) -> float | None:
    try:
        v = float(s)
    except (TypeError, ValueError):
        return None
    return v if np.isfinite(v) and v > 0 else None


def load_flight(path: str | os.PathLike):
    """``(FlightLog, Scenario | None, meta)`` from a flight's MCAP (see the module docstring)."""
    p = os.fspath(path)
    check(p)  # LogError for missing / not MCAP / truncated (suggests recover) / empty
    try:
        rows, faults, metadata, attachments = _read(p)
    except LogError:
        raise
    except Exception as exc:  # a damaged file that passed the footer check
        raise LogError(f"{p}: unreadable MCAP ({type(exc).__name__}: {exc})") from None
    if not rows.n:
        raise LogError(f"{p}: holds no flight (no {INTERNALS_TOPIC} messages; "
                       f"is it a 'quadftc run' flight log?)")
    run = metadata.get(RUN_METADATA, {})
    meta: dict[str, Any] = {
        "path": p,
        "run": run,
        "metadata": metadata,
        "attachments": {n: mt for n, (mt, _) in attachments.items()},
        "scenario_error": None,
    }
    scenario = None
    try:
        scenario = scenario_from_attachments({n: d for n, (_, d) in attachments.items()},
                                             run.get("scenario"), run.get("scenario_path"))
    except Exception as exc:  # ConfigError, ValueError, OSError...: report without it
        meta["scenario_error"] = str(exc)

    def not_as_expected(exc: BaseException) -> LogError:
        return LogError(f"{p}: {INTERNALS_TOPIC} / {FAULTS_TOPIC} messages not as expected "
                        f"({type(exc).__name__}: {exc})")

    dt = scenario.dt_s if scenario is not None else _float(run.get("dt_s"))
    if dt is None:
        if rows.error is not None:
            raise not_as_expected(rows.error) from None
        d = np.diff(np.unique(np.asarray(rows.ts[:1000], dtype=float)))
        if not len(d):
            raise LogError(f"{p}: cannot tell the step length (no scenario, no dt_s, one step)")
        dt = float(np.median(d))
    law = run.get("law") or Path(p).stem
    name = scenario.name if scenario is not None else run.get("scenario", "")
    meta.update(law=law, preset=run.get("preset"), scenario=name, dt_s=dt)

    try:
        if rows.error is not None:
            raise rows.error
        log = _flightlog(rows, faults, dt, law, name, FlightLog)
    except (KeyError, TypeError, ValueError, IndexError, OverflowError) as exc:
        raise not_as_expected(exc) from None
    if scenario is not None:
        log.fault_times = scenario.faults.onsets()
    log.extra["source"] = p
    return log, scenario, meta


def _flightlog(rows: _Rows, faults: list[dict], dt: float, law: str, name: str, FlightLog):
    n = rows.n
    q = rows.ts / dt
    bad = ~(np.abs(q) < 2.0 ** 62)
    if bad.any():
        int(round(float(q[bad][0])))  # NaN, inf: the error int(round(t_s / dt)) gives
        raise ValueError(f"t_s = {float(rows.ts[bad][0])!r} is no step time")
    ks = np.rint(q).astype(np.int64)  # round half to even, as round()
    if n == 1 or bool(np.all(ks[1:] > ks[:-1])):  # in order, no repeat: the columns as they are
        steps, kept = ks, None

        def sel(a: np.ndarray) -> np.ndarray:
            return a
    else:  # sorted by step, a repeat keeps its first row (np.unique: first occurrences)
        steps, kept = np.unique(ks, return_index=True)

        def sel(a: np.ndarray) -> np.ndarray:
            return a[kept]
    first = 0 if kept is None else int(kept[0])  # the row of the first step: its keys are the log's
    starts = [s for s, _ in rows.runs]
    row_keys = rows.runs[int(np.searchsorted(starts, first, "right")) - 1][1]
    t = steps.astype(np.float64) * dt

    # fault changes, in time order; forward-filled onto the steps
    changes = []
    for f in faults:
        loss = tuple(float(x) for x in f["loss"])
        step = f.get("step")
        changes.append((float(f["t_s"]), None if step is None else int(step), loss))
    changes.sort(key=lambda c: c[0])
    n_motors = len(changes[0][2]) if changes else 4
    losses = np.zeros((len(steps), n_motors))
    for t_s, step, loss in changes:
        i = np.searchsorted(steps, step, "left") if step is not None \
            else int(np.searchsorted(t, t_s - _TOL_S, "left"))
        losses[i:] = loss

    keys = [k for k in row_keys if k not in INTERNALS_FIXED and k not in FDI_KEYS]
    used = [*keys, "attitude", "reference", "error", "motors",
            *(k for k in ("torque", "thrust") if k in row_keys)]
    if len(rows.runs) > 1:  # rows with other keys: every kept row must have the log's keys
        mask = None
        if kept is not None:
            mask = np.zeros(n, dtype=bool)
            mask[kept] = True
        ends = starts[1:] + [n]
        for key in used:
            for (s, run_keys), e in zip(rows.runs, ends):
                if key not in run_keys and (mask is None or mask[s:e].any()):
                    raise KeyError(key)
    else:
        for key in used:
            if key not in row_keys:
                raise KeyError(key)

    def col(key: str) -> np.ndarray:
        return sel(rows.cols[key])

    internals = {k: col(k) for k in keys}
    onsets, prev = [], (0.0,) * n_motors
    for t_s, _, loss in changes:
        if loss != prev and (not onsets or onsets[-1] != t_s):
            onsets.append(t_s)
        prev = loss
    log = FlightLog(law, name, t, col("attitude"), col("reference"), col("error"), col("motors"),
                    losses, internals, onsets)
    if "torque" in row_keys:
        log.extra["torque"] = col("torque")
    if "thrust" in row_keys:
        log.extra["thrust"] = col("thrust")
    if "fdi_motor" in row_keys:   # a flight with the motor FDI (logrow.FDI_FIELDS)
        log.extra["fdi"] = {k: col(k) for k in FDI_KEYS if k in row_keys}
    log.extra["fault_changes"] = [(t_s, list(loss)) for t_s, _, loss in changes]
    return log


# ------------------------------------------------------------------ writing


def write_flight(path: str | os.PathLike, log, scenario=None, *, preset: str = "",
                 torque=None, thrust=None, run: dict | None = None, dt_s: float | None = None) -> None:
    """Write a FlightLog as a flight MCAP (:mod:`.topics` layout) with the FlightRecorder.

    Rows at ``log_time = round(t * 1e9)``; a ``/vehicle/faults`` message at step 0 and at
    each step where ``log.losses`` changes (with its ``step``); the scenario and vehicle
    TOML texts as attachments when ``scenario`` is given; ``run`` adds to the
    ``quadftc.run`` metadata.
    """
    from .recorder import FlightRecorder

    n = len(log.t)
    torque = np.zeros((n, 3)) if torque is None else np.asarray(torque)
    thrust = np.zeros(n) if thrust is None else np.asarray(thrust)
    dt = dt_s if dt_s is not None else (scenario.dt_s if scenario is not None else
                                        float(np.median(np.diff(log.t))) if n > 1 else 0.001)
    with FlightRecorder(path) as rec:
        meta = {"law": log.law, "scenario": log.scenario, "preset": preset, "dt_s": repr(dt),
                "steps": str(n), "mode": "written by recording.flightlog.write_flight"}
        if scenario is not None:
            meta["scenario_path"] = scenario.path
            rec.add_attachment(Path(scenario.path).name, scenario.source.encode(), TOML_MEDIA_TYPE)
            rec.add_attachment(VEHICLE_ATTACHMENT, scenario.vehicle.source.encode(), TOML_MEDIA_TYPE)
        meta.update({k: str(v) for k, v in (run or {}).items()})
        rec.add_metadata(RUN_METADATA, meta)
        prev = None
        for k in range(n):
            ns = int(round(float(log.t[k]) * 1e9))
            loss = [float(x) for x in log.losses[k]]
            if loss != prev:
                rec.json(FAULTS_TOPIC, {"t_s": float(log.t[k]), "step": k, "loss": loss}, ns)
                prev = loss
            row = {"t_s": float(log.t[k]), "attitude": log.attitude[k].tolist(),
                   "reference": log.reference[k].tolist(), "error": log.error[k].tolist(),
                   "torque": torque[k].tolist(), "thrust": float(thrust[k]),
                   "motors": log.motors[k].tolist()}
            for name, v in log.internals.items():
                row[name] = v[k].tolist()
            rec.json(INTERNALS_TOPIC, row, ns)
