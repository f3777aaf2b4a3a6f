"""The flight spool: raw records while flying, the decoded MCAP channels derived afterwards.

While a ``quadftc run`` flight flies, nothing is decoded: each child appends its records
(``link.transport``: ``REC_HEADER`` + payload) in blocks (64 KiB or every 20 ms, its tap's
flush) to its own file in ``FLIGHT.mcap.spool/`` (``vehicle.rec``, ``controller.rec``; the
driver its own frames to ``driver.rec``, unbuffered), opened by the driver and inherited.  What
was flushed is in the OS at once, so a SIGKILL of the driver loses nothing the children go on
to write before they stop, and a SIGKILL of a child at most its last block.  The driver does
nothing for the recording while the pair flies (before, it received every record over the
socket and appended it, which woke a third process on a machine whose two cores the lockstep
pair keeps busy: 8-13 % of the loop's rate), instead of a decode, a JSON encoding and an MCAP
write per frame (~50 µs per step in all, before issue 16).  A file's tail may hold a record cut
short (a child killed mid-write): its readers leave it out.

After the flight (or, with ``Flight.trail``, already while it flies, by a SCHED_IDLE thread
of the driver that follows the spool: off by default, see ``app/run.py``), a
:class:`Deriver` applies the records in their merged order through the same
:class:`~.recorder.FlightRecorder` calls the live path makes (raw frame, its decoded JSON
message, the Foxglove channels, the per-step rows). On Ctrl-C/SIGTERM too; the
finished file is what it was when everything was decoded in flight (every record in the same
merged order either way: ``tests/test_recording_spool.py``); then the spool is removed.  After
a crash, ``quadftc log recover FLIGHT.mcap`` finds the spool next to the file and derives it
all into a new file
(:func:`recover_with_spool`).
"""
from __future__ import annotations

import heapq
import json
import os
import shutil
import struct
from collections import deque
from pathlib import Path

from ..logrow import INTERNALS_TOPIC

SPOOL_SUFFIX = ".spool"
SOURCES = ("vehicle", "controller", "driver")


def spool_dir(mcap_path) -> Path:
    return Path(os.fspath(mcap_path) + SPOOL_SUFFIX)


def _stream():
    from ..link import transport   # the record stream's format is the link's
    return transport


class SpoolFile:
    """One source's records, appended unbuffered (whole records only)."""

    def __init__(self, path: Path):
        self.path = path
        self.f = open(path, "ab", buffering=0)
        self.bytes = 0

    def write(self, data) -> None:
        if data:
            self.f.write(data)
            self.bytes += len(data)

    def record(self, kind: int, link: int, direction: int, sim_ns: int, wall_ns: int,
               payload: bytes) -> None:
        t = _stream()
        self.write(t.REC_HEADER.pack(kind, link, direction, sim_ns, wall_ns, len(payload))
                   + payload)

    def close(self) -> None:
        self.f.close()


def open_spool(mcap_path) -> Path:
    d = spool_dir(mcap_path)
    if d.exists():
        shutil.rmtree(d)
    d.mkdir(parents=True)
    return d


def split_records(buf, put) -> int:
    """``put((kind, link, direction, sim_ns, wall_ns, payload))`` for every whole record at the
    start of ``buf``; returns the bytes they take (a record cut short is left for later)."""
    hdr = _stream().REC_HEADER
    hl, unpack = hdr.size, hdr.unpack_from
    off, n = 0, len(buf)
    while n - off >= hl:
        kind, link, d, sim_ns, wall_ns, ln = unpack(buf, off)
        if n - off - hl < ln:
            break
        put((kind, link, d, sim_ns, wall_ns, bytes(buf[off + hl:off + hl + ln])))
        off += hl + ln
    return off


def read_records(path) -> list[tuple]:
    """Every whole record of one spool file; a record cut short by a crash (the file's tail)
    is left out."""
    out: list[tuple] = []
    split_records(Path(path).read_bytes(), out.append)
    return out


class RecordApplier:
    """Writes one source's records into a FlightRecorder: the single place that knows what each
    record kind becomes in the MCAP (used while flying with ``--live``, and by :func:`derive`).
    K_HELLO and K_STATS are returned to the caller, who owns them."""

    def __init__(self, rec):
        self.rec = rec
        self.row = None
        self.template = None
        self.schema = None
        t = _stream()
        self.links, self.dirs = t.LINKS, t.DIRS
        self.K = (t.K_FRAME, t.K_ROWJSON, t.K_ROW, t.K_JSON, t.K_ROWSCHEMA)

    def apply(self, kind, link, d, sim_ns, wall_ns, payload, pre=None) -> bool:
        """True if the record went into the MCAP (False: hello, stats, unknown kind).
        ``pre``: the record's JSON as the precoder made it (see :func:`derive`), or None."""
        K_FRAME, K_ROWJSON, K_ROW, K_JSON, K_ROWSCHEMA = self.K
        rec = self.rec
        if kind == K_FRAME:
            rec.frame(self.links[link], self.dirs[d], bytes(payload), sim_ns, wall_ns,
                      decoded=pre)
        elif kind == K_ROW:
            rec.json_row(INTERNALS_TOPIC, self.template, self.row.unpack(payload), sim_ns,
                         wall_ns, payload=pre)
        elif kind == K_ROWJSON:   # formatted by the controller (before issue 16)
            rec.json_bytes(INTERNALS_TOPIC, bytes(payload), sim_ns, wall_ns)
        elif kind == K_JSON:
            topic, _, js = bytes(payload).partition(b"\n")
            rec.json(topic.decode(), json.loads(js), sim_ns, wall_ns)
        elif kind == K_ROWSCHEMA:
            self.set_schema(json.loads(payload))
        else:
            return False
        return True

    def set_schema(self, s: dict) -> None:
        from ..logrow import internals_schema
        self.schema, self.row, self.template = row_layout(s)
        self.rec.declare_json(INTERNALS_TOPIC, internals_schema(self.schema))


def row_layout(s: dict):
    """A K_ROWSCHEMA record's ``[(name, n)]``, its rows' ``struct`` and their ``JsonRow``."""
    from ..logrow import internals_row
    fields = [(name, int(n)) for name, n in s["fields"]]
    return fields, struct.Struct("<%dd" % sum(n for _, n in fields)), internals_row(fields)


class Deriver:
    """The spool into a FlightRecorder in the merged order: records of all sources by wall
    time, ties by source (``SOURCES`` order), each source in its own order (what
    ``heapq.merge`` of the three files gives).  The files may still be growing: :meth:`read`
    takes what has been appended since the last call (whole records only) and :meth:`emit`
    applies every record whose place in the merge is already settled, i.e. that no source
    still open can precede.  A source's future records are no earlier than its ``bound``:
    the wall time of its last record read (each process stamps its records from its own
    clock, in order), or what the caller knows (the run driver's own records are stamped
    under the lock it reads them under, so "now" bounds them).  Over finished files,
    ``read(); emit()`` is the whole merge at once (:func:`derive`)."""

    def __init__(self, directory, rec):
        from .topics import FAULTS_SCHEMA, FAULTS_TOPIC
        t = _stream()
        self.K_HELLO, self.K_STATS = t.K_HELLO, t.K_STATS
        rec.declare_json(FAULTS_TOPIC, FAULTS_SCHEMA)   # as quadftc run does before a flight
        self.dir = Path(directory)
        n = len(SOURCES)
        self.files: list = [None] * n
        self.tails = [bytearray() for _ in range(n)]
        self.pending = [deque() for _ in range(n)]
        self.bound: list[int | None] = [None] * n
        self.closed = [False] * n
        self.appliers = [RecordApplier(rec) for _ in range(n)]
        self.hello: dict = {}
        self.stats: dict = {}
        self.records = 0
        self.precoded = 0   # records whose JSON the precoder made

    def read(self, closed=None, bounds=None) -> None:
        """Take the new whole records of every source; ``closed``: names of sources that will
        write no more (all of them if None); ``bounds``: {name: wall_ns} lower bounds of
        sources' future records."""
        for i, src in enumerate(SOURCES):
            if self.closed[i]:
                continue
            f = self.files[i]
            if f is None:
                p = self.dir / f"{src}.rec"
                if p.exists():
                    f = self.files[i] = open(p, "rb", buffering=0)
            if f is not None:
                new = f.readall()
                if new:
                    buf = self.tails[i]
                    buf += new
                    out = self.pending[i]
                    del buf[:split_records(buf, out.append)]
                    if out:
                        self.bound[i] = out[-1][4]
            if bounds and src in bounds:
                b = bounds[src]
                self.bound[i] = b if self.bound[i] is None else max(self.bound[i], b)
            if closed is None or src in closed:
                # a record cut short by a crash (the file's tail) is left out
                self.closed[i] = True
                if f is not None:
                    f.close()

    def emit(self, pre=None) -> int:
        """Apply every settled record; returns how many went into the recording. ``pre``: a
        :class:`Precoded` stream of the records' JSON (finished spools only)."""
        if all(self.closed):
            return self._emit_all(pre)
        pending, closed, bound = self.pending, self.closed, self.bound
        n0 = self.records
        nsrc = len(SOURCES)
        take = self._take
        while True:
            best = None
            for i in range(nsrc):
                if pending[i]:
                    key = (pending[i][0][4], i)
                    if best is None or key < best:
                        best = key
            if best is None:
                break
            for j in range(nsrc):   # a source still open with nothing read may come first
                if not pending[j] and not closed[j] and (bound[j] is None or (bound[j], j) < best):
                    return self.records - n0
            i = best[1]
            take(i, pending[i].popleft())
        return self.records - n0

    def _emit_all(self, pre=None) -> int:
        """:meth:`emit` once every source is closed: :func:`merged` (~1 µs a record against the
        scan's ~3)."""
        n0 = self.records
        take = self._take
        if pre is None:
            for i, r in merged(self.pending):
                take(i, r)
        else:
            nxt = pre.next
            for i, r in merged(self.pending):
                take(i, r, nxt(i, r[4]))
            self.precoded += pre.taken
        for q in self.pending:
            q.clear()
        return self.records - n0

    def _take(self, i: int, r: tuple, pre=None) -> None:
        kind = r[0]
        if kind == self.K_HELLO:
            self.hello[SOURCES[i]] = json.loads(r[5])
        elif kind == self.K_STATS:
            self.stats[SOURCES[i]] = json.loads(r[5])
        elif self.appliers[i].apply(*r, pre=pre):
            self.records += 1

    def summary(self) -> dict:
        return {"records": self.records, "hello": self.hello, "stats": self.stats}


def merged(sources):
    """``(source index, record)`` of every record of finished sources (sequences in their
    order, read once at the first record), in :class:`Deriver`'s order: by wall time, then
    source, then place."""
    streams = [[(r[4], i, k, r) for k, r in enumerate(q)] for i, q in enumerate(sources)]
    for _, i, _, r in heapq.merge(*streams):
        yield i, r


# -- the derive over two processes ------------------------------------------------------------
# A third of a record's derive is its JSON (the fast decoder's template of a frame, a row's
# JsonRow): a pure function of the record.  Over a finished spool large enough, derive() starts
# the precoder (``python -m quadftc_sitl.recording.spool DIR``), which walks the same merge and
# sends every record's JSON down a pipe while this process writes the MCAP and takes each JSON
# as it comes.  One stream entry per merged record: PRE (source, msgid, wall_ns, JSON length,
# -1: none) + the JSON.  The precoder only saves work: what it does not deliver, or delivers
# for another record than the one at hand, is made here (Precoded.next).
PRE = struct.Struct("<BxxxIqi")
PRE_ROW = 0xFFFFFFFF           # the msgid of a row's entry (MAVLink ids have 24 bits)
PARALLEL_MIN_BYTES = 2 << 20   # smaller spools (< ~4k steps): starting a process does not pay


class Precoder:
    """One source's records' JSON, as the recorder makes it (``RecordApplier``'s kinds):
    ``(msgid, json)`` of a frame, ``(PRE_ROW, json)`` of a row, or None (the recorder's)."""

    def __init__(self):
        from .fastdecode import fast_decoder
        t = _stream()
        self.K_FRAME, self.K_ROW, self.K_ROWSCHEMA = t.K_FRAME, t.K_ROW, t.K_ROWSCHEMA
        self.fast = fast_decoder()
        self.row = self.template = None

    def __call__(self, kind: int, payload: bytes):
        if kind == self.K_FRAME:
            r = self.fast(payload)
            return None if r is None else (r[0].msgid, r[2])
        if kind == self.K_ROW:
            js = self.template.encode(self.row.unpack(payload)) if self.template else None
            return None if js is None else (PRE_ROW, js)
        if kind == self.K_ROWSCHEMA:
            _, self.row, self.template = row_layout(json.loads(payload))
        return None


def precode(directory, out) -> int:
    """The precoder: the JSON of every record of a finished spool, in the merged order, to the
    binary stream ``out``. Returns the records."""
    d = Path(directory)
    sources = [read_records(d / f"{s}.rec") if (d / f"{s}.rec").exists() else []
               for s in SOURCES]
    coders = [Precoder() for _ in SOURCES]
    pack = PRE.pack
    block: list = []
    size = n = 0
    for i, r in merged(sources):
        p = coders[i](r[0], r[5])
        if p is None:
            block.append(pack(i, 0, r[4], -1))
        else:
            block.append(pack(i, p[0], r[4], len(p[1])))
            block.append(p[1])
            size += len(p[1])
        n += 1
        if size >= 1 << 20:
            out.write(b"".join(block))
            block.clear()
            size = 0
    out.write(b"".join(block))
    out.flush()
    return n


class Precoded:
    """This process's end of the precoder.  :meth:`next` gives the JSON of the merge's next
    record in the form the recorder takes (``decoded`` of a frame, ``payload`` of a row), or
    None: made here.  It never waits for the precoder: a record whose entry has not arrived
    is made here and its entry skipped when it comes, so a precoder that gets no core (it runs
    at SCHED_IDLE) costs a read attempt a record, not a wait.  A stream that ends early or
    names another record than the one at hand (a precoder that died, a bug) is dropped."""

    def __init__(self, directory, argv=None):
        import subprocess
        import sys
        from .fastdecode import spec_for
        self.spec_for, self.specs = spec_for, {}
        self.buf, self.off = b"", 0
        self.k = 0        # the merge's record at hand
        self.j = 0        # the stream's next entry
        self.taken = 0    # entries used
        self.retry_at = 0
        self.proc = subprocess.Popen(
            argv or [sys.executable, "-m", "quadftc_sitl.recording.spool", os.fspath(directory)],
            stdout=subprocess.PIPE, stdin=subprocess.DEVNULL)
        self.fd = self.proc.stdout.fileno()
        os.set_blocking(self.fd, False)
        try:   # a 1 MiB pipe (Linux's F_SETPIPE_SZ; the default 64 KiB is a read per ~60 records)
            import fcntl
            fcntl.fcntl(self.fd, 1031, 1 << 20)
        except (ImportError, OSError):
            pass
        self.ok = True

    def _more(self) -> bool:
        """Whatever the precoder has sent since (False: nothing yet, or its end)."""
        if self.k < self.retry_at:
            return False
        try:
            more = os.read(self.fd, 1 << 20)
        except BlockingIOError:   # behind: look again some records later (a syscall each)
            self.retry_at = self.k + 64
            return False
        if not more:   # its end: every entry is in, or it died
            self.ok = False
            return False
        self.buf = self.buf[self.off:] + more
        self.off = 0
        return True

    def next(self, i: int, wall_ns: int):
        k = self.k
        self.k = k + 1
        hl, unpack = PRE.size, PRE.unpack_from
        while self.ok or len(self.buf) - self.off >= hl:
            buf, off = self.buf, self.off
            if len(buf) - off < hl:
                if not self._more():
                    return None
                continue
            src, msgid, wall, jl = unpack(buf, off)
            end = off + hl + max(jl, 0)
            if end > len(buf):
                if not self._more():
                    return None
                continue
            self.off = end
            j = self.j
            self.j = j + 1
            if j < k:
                continue   # made here already
            if src != i or wall != wall_ns:
                return self._drop()
            if jl < 0:
                return None
            self.taken += 1
            js = buf[off + hl:end]
            if msgid == PRE_ROW:
                return js
            spec = self.specs.get(msgid)
            if spec is None:
                spec = self.specs[msgid] = self.spec_for(msgid)
                if spec is None:
                    return self._drop()
            return (spec, None, js)
        return None

    def _drop(self):
        self.ok = False
        self.buf, self.off = b"", 0
        self.close()
        return None

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.stdout.close()
        self.proc.wait()


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def derive(directory, rec, parallel: bool | None = None, argv=None) -> dict:
    """Replay a (finished) spool directory into ``rec``, merged as :class:`Deriver` says.
    Returns {"records": n, "hello": {...}, "stats": {...}, "precoded": n}: the children's
    hello and stats records, which are not MCAP messages, and how many records' JSON the
    precoder made.  ``parallel``: with the precoder (None: if this process may use two cores
    and the spool is large); the same file either way (``tests/test_recording_spool.py``).
    ``argv``: the precoder's command (tests)."""
    d = Deriver(directory, rec)
    if parallel is None:
        parallel = _cores() >= 2 and sum(
            f.stat().st_size for f in Path(directory).glob("*.rec")) >= PARALLEL_MIN_BYTES
    pre = None
    if parallel:   # started first: its start and its read of the files overlap this one's
        try:
            pre = Precoded(directory, argv)
        except OSError:
            pre = None
    try:
        d.read()
        d.emit(pre)
    finally:
        if pre is not None:
            pre.close()
    return {**d.summary(), "precoded": d.precoded}


def recover_with_spool(path, out):
    """``log recover`` of a flight whose driver died while flying (its spool is still there):
    the attachments and metadata of ``path`` and every record of the spool, decoded as the
    driver would have done, into a complete MCAP ``out``. Returns :func:`.logtools.check` of
    ``out``."""
    from mcap.records import Attachment, Metadata
    from .logtools import LogError, _Stream, _open_checked, check
    from .recorder import FlightRecorder
    from .flightlog import scenario_from_attachments
    from .wellknown import motors_of
    p, f = _open_checked(path)
    attachments, metadata = [], []
    with f:
        stream = _Stream(f)
        for r in stream:
            if isinstance(r, Attachment):
                attachments.append(r)
            elif isinstance(r, Metadata) and r.name != "quadftc.recorder.stats":
                metadata.append(r)
    motors = None
    try:
        sc = scenario_from_attachments({a.name: a.data for a in attachments})
        if sc is not None:
            motors = motors_of(sc.vehicle)
    except Exception:   # a damaged scenario attachment: no Foxglove 3D channels, still the data
        motors = None
    rec = FlightRecorder(out, motors=motors)
    try:
        for a in attachments:
            rec.add_attachment(a.name, a.data, a.media_type, a.log_time)
        for m in metadata:
            rec.add_metadata(m.name, dict(m.metadata))
        res = derive(spool_dir(path), rec)
        rec.add_metadata("quadftc.recovery", {
            "source": os.fspath(path), "spool": os.fspath(spool_dir(path)),
            "records": str(res["records"]),
            "stopped_because": stream.error or "the flight was not finished (driver killed)"})
        if res["stats"]:
            rec.add_metadata("quadftc.link.stats", {k: json.dumps(v)
                                                    for k, v in res["stats"].items()})
    finally:
        rec.close()
    if res["records"] == 0:
        os.unlink(out)
        raise LogError(f"{path}: nothing recoverable, the spool holds no record")
    return check(out)


if __name__ == "__main__":   # the precoder of derive(parallel=True)
    import signal
    import sys
    # a terminal's Ctrl-C reaches the whole group: the derive it helps goes on (the file is
    # finished on Ctrl-C too), and ends this with the pipe
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:   # only a core nothing else wants: the caller makes what this has not made
        os.sched_setscheduler(0, os.SCHED_IDLE, os.sched_param(0))
    except (AttributeError, OSError):
        os.nice(19)
    try:
        precode(sys.argv[1], sys.stdout.buffer)
    except BrokenPipeError:   # the caller is done (or gave up on this stream)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
