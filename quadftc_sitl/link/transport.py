"""Sockets, MAVLink framing and the recording tap, shared by the vehicle, controller and driver.

:class:`Endpoint` opens a pymavlink-style connection string (``udpin:HOST:PORT``,
``udpout:HOST:PORT``, ``udp:`` = ``udpin:``, ``tcp:HOST:PORT`` client, ``tcpin:HOST:PORT``
server) with plain sockets, so the exact bytes of every frame sent and received are at hand for
the flight record and the hot path stays short (no mavutil bookkeeping). ``udpin`` with port 0
binds a free port; :attr:`Endpoint.url` then names the real one.

:class:`Tap` writes ``(kind, link, direction, sim_ns, wall_ns, payload)`` records of every
frame, in blocks: to the flight's spool file that ``quadftc run`` opened for this process
(``recording/spool.py``; the hello and stats records also go over the run's Unix socket, so
the driver learns of them at once) or, when the driver decodes while flying (``--live``),
over that socket, to the process that owns the
:class:`~quadftc_sitl.recording.recorder.FlightRecorder`. Either way it writes with blocking
calls: back-pressure, never loss. Without a stream it only counts.
"""
from __future__ import annotations

import errno
import json
import os
import select
import socket
import struct
import sys
import time

from pymavlink.dialects.v20 import common as mavlink

from ..core.tap_layout import tap_state_words

# numpy, the compiled core's frames and the record writer: loaded with the first Tap or Endpoint
# (:func:`_load`), so that a reader of connection strings (``quadftc replay``) loads no numba
np = wire = None
FAST = SIM_CODECS = decode_sim = _frame_into = _record_into = STREAM_MESSAGES = None
_take_frames = None


def _load() -> None:
    global np, wire, FAST, SIM_CODECS, decode_sim, _frame_into, _record_into, STREAM_MESSAGES
    global _take_frames
    if wire is not None:
        return
    import numpy
    from ..core import wire as core_wire
    from ..core.jit import Fast
    from . import fastmav
    np, wire = numpy, core_wire
    FAST, SIM_CODECS, decode_sim = fastmav.FAST, fastmav.SIM_CODECS, fastmav.decode_sim
    STREAM_MESSAGES = fastmav.STREAM_MESSAGES
    _frame_into = Fast(wire.frame_into, lambda: (np.zeros(64, np.uint8), _tap_state(), True,
                                                 0, 0, 0, 0, np.zeros(1, np.uint8), 0))
    _record_into = Fast(wire.record_into, lambda: (np.zeros(64, np.uint8), _tap_state(), 0, 0,
                                                   0, 0, 0, np.zeros(1, np.uint8), 0))
    _take_frames = Fast(wire.take_frames, lambda: (
        np.zeros(64, np.uint8), 0, 0, np.zeros(wire.MAV_MAX_FRAME + wire.MAV_SIGNATURE_LEN,
                                               np.uint8),
        np.zeros(256, np.uint8), np.zeros(wire.N_HDR, np.int64), np.zeros(1, np.int64),
        np.zeros((1, wire.N_ROW_FLOATS)), np.zeros((1, wire.N_ROW_INTS), np.int64),
        np.zeros(64, np.uint8), _tap_state(), True, 0, 0, 0, 0))

# -- recording stream records ----------------------------------------------------------------
# header: kind u8, link u8, direction u8, pad, sim_ns i64, wall_ns i64, payload length u32
REC_HEADER = struct.Struct("<BBBxqqI")
K_FRAME, K_JSON, K_ROWSCHEMA, K_ROW, K_HELLO, K_STATS = 1, 2, 3, 4, 5, 6
K_ROWJSON = 7   # a K_ROW already formatted as JSON (logrow.JsonRow) by the controller
# Link names in the MCAP (topics /<link>/<tx|rx>/raw). Direction is from the viewpoint of the
# process named (docs/flight-logs.md: vehicle for sim/gcs/cmd, controller for sim_ctl,
# the run driver for driver).
LINKS = ("sim", "sim_ctl", "gcs", "cmd", "driver")
LINK_ID = {n: i for i, n in enumerate(LINKS)}
_SIM_LINKS = frozenset((LINK_ID["sim"], LINK_ID["sim_ctl"]))   # the simulator link's ends
TX, RX = 0, 1
DIRS = ("tx", "rx")

FLUSH_BYTES = 64 * 1024
# the block the records are appended to: far more than a step writes between two flushes (a
# lockstep step's frames and row are < 2 KiB; the shells flush past FLUSH_BYTES)
_BLOCK_BYTES = 1 << 20

def _tap_state() -> np.ndarray:
    return np.zeros(TAP_STATE_WORDS, np.int64)


TAP_STATE_WORDS = tap_state_words(len(LINKS))   # core/tap_layout.py (no numba: the driver's)


def shared_tap_state(fd: int):
    """The tap state in the file ``fd`` (``quadftc run`` makes one per child and reads the
    vehicle's sim time out of it: no record has to reach the driver for that)."""
    import mmap
    _load()
    size = 8 * TAP_STATE_WORDS
    if os.fstat(fd).st_size < size:
        os.ftruncate(fd, size)
    return np.frombuffer(mmap.mmap(fd, size), np.int64)


class Tap:
    """Counts every frame per (link, direction) and, if given a stream, forwards it.

    Records are appended to one preallocated block (``core.wire.record_into``: the stream's
    one writer, which the nodes' per-step fast paths call from compiled code too) and written
    past 64 KiB or every ``flush_interval_s`` (:meth:`maybe_flush`): to ``spool_fd`` if given
    (this process's spool file: while flying, no third process has to wake for the recording,
    on a machine whose two cores the lockstep pair keeps busy), else with ``sendall`` to
    ``sock``. With a spool the hello and stats records go to ``sock`` as well, as they are
    recorded. ``frames=False``: frames are counted only (the stream still carries the other
    records: hello, stats, rows, JSON); the counts go out with the stats, ``frames_recorded``
    says which. ``state``: the int64 state array to use (:func:`shared_tap_state`)."""

    # the nodes' compiled per-step paths may count and record frames in the block directly
    # (a tap that must see each frame itself, recording.live's, says False)
    fast = True

    def __init__(self, sock: socket.socket | None = None, flush_interval_s: float = 0.02,
                 frames: bool = True, spool_fd: int | None = None, state=None):
        _load()
        self.sock = sock
        self.spool_fd = spool_fd
        self.recording = sock is not None or spool_fd is not None
        self.frames = frames
        self.keep = self.recording and frames   # frames recorded, not only counted
        self.block = np.zeros(_BLOCK_BYTES if self.recording else 64, np.uint8)
        self.st = _tap_state() if state is None else state   # core.wire T_*: fill, counters
        self.flush_interval_s = flush_interval_s
        self._next_flush = time.monotonic() + flush_interval_s
        self.broken = False        # the records' way out failed: they are dropped from then on
        self._sock_dead = False    # the socket failed (the driver is gone)
        self.error: str | None = None   # why records were dropped (the spool's disk full...)

    def _room(self, n: int) -> None:
        """Room for one record of ``n`` payload bytes (flushing, or for a record larger than
        the block, a larger block)."""
        need = wire.REC_HEADER_LEN + n
        if self.st[wire.T_POS] + need > self.block.shape[0]:
            self.flush()
            if need > self.block.shape[0]:
                self.block = np.zeros(need, np.uint8)

    def cut(self, start: int, end: int, link: int, direction: int) -> None:
        """Take back the frame recorded at ``block[start:end]`` (a frame the socket then
        refused: Endpoint.send_bytes records only what went out), uncounted."""
        st, b = self.st, self.block
        pos = int(st[wire.T_POS])
        if end > start:
            b[start:pos - (end - start)] = b[end:pos].copy()
            st[wire.T_POS] = pos - (end - start)
        st[wire.T_COUNTS + 2 * link + direction] -= 1

    def count(self, link: int, direction: int) -> None:
        self.st[wire.T_COUNTS + 2 * link + direction] += 1

    def frame(self, link: int, direction: int, sim_ns: int, data: bytes) -> None:
        n = len(data)
        if self.keep:
            self._room(n)
        _frame_into(self.block, self.st, self.keep, link, direction, sim_ns, time.time_ns(),
                    np.frombuffer(data, np.uint8), n)
        if self.st[wire.T_POS] >= FLUSH_BYTES:
            self.flush()

    def record(self, kind: int, sim_ns: int, payload: bytes, link: int = 0) -> None:
        if self.recording:
            n = len(payload)
            self._room(n)
            pos = int(self.st[wire.T_POS])
            _record_into(self.block, self.st, kind, link, 0, sim_ns, time.time_ns(),
                         np.frombuffer(payload, np.uint8), n)
            if self.spool_fd is not None and kind in (K_HELLO, K_STATS) \
                    and self.sock is not None and not self._sock_dead:
                try:   # the driver waits for these; the spool file gets them with the block
                    self.sock.sendall(memoryview(self.block)[pos:int(self.st[wire.T_POS])])
                except OSError:
                    self._sock_dead = True
            if self.st[wire.T_POS] >= FLUSH_BYTES:
                self.flush()

    def json(self, topic: str, obj: dict, sim_ns: int) -> None:
        self.record(K_JSON, sim_ns, topic.encode() + b"\n" + json.dumps(obj).encode())

    def flush(self) -> None:
        pos = int(self.st[wire.T_POS])
        self.st[wire.T_POS] = 0
        if not self.recording or not pos or self.broken:
            return
        data = memoryview(self.block)[:pos]
        if self.spool_fd is not None:
            try:
                while data:
                    data = data[os.write(self.spool_fd, data):]
            except OSError as e:   # a full disk: what is on it stays readable (whole records
                # up to here, the cut tail is left out by its reader)
                self._broke(f"the spool file: {e}")
            return
        try:
            self.sock.sendall(data)
        except OSError as e:
            # The recorder is gone (parent died): nothing to keep the records for.
            self._sock_dead = True
            self._broke(f"the run's socket: {e}")

    def _broke(self, why: str) -> None:
        self.broken = True
        self.error = self.error or why

    def maybe_flush(self, now: float) -> None:
        if now >= self._next_flush:
            self._next_flush = now + self.flush_interval_s
            self.flush()

    def counts_by_name(self) -> dict[str, int]:
        c = self.st[wire.T_COUNTS:].tolist()
        return {f"{LINKS[i // 2]}/{DIRS[i % 2]}": n for i, n in enumerate(c) if n}

    def close(self, stats: dict | None = None) -> None:
        if stats is not None:
            stats = {**stats, "frames_recorded": self.recording and self.frames,
                     "max_rss_kib": _max_rss_kib()}   # the process's peak, just before exit
            if self.error:
                stats["record_error"] = self.error
            self.record(K_STATS, 0, json.dumps(stats).encode())
        self.flush()
        if self.spool_fd is not None:
            try:
                os.close(self.spool_fd)
            except OSError:
                pass
            self.spool_fd = None
        if self.sock is not None:
            try:
                self.sock.shutdown(socket.SHUT_WR)
                self.sock.close()
            except OSError:
                pass
            self.sock = None


def _max_rss_kib() -> int:
    try:
        import resource
        return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)   # KiB on Linux
    except Exception:
        return 0


def add_record_args(p) -> None:
    """What ``quadftc run`` gives a node it starts (hidden: not for people): the record
    stream's socket, the node's spool file, the shared tap state."""
    import argparse
    hide = argparse.SUPPRESS
    p.add_argument("--record-fd", type=int, default=None, help=hide)
    p.add_argument("--spool-fd", type=int, default=None, help=hide)
    p.add_argument("--tap-state-fd", type=int, default=None, help=hide)
    p.add_argument("--no-record-frames", dest="record_frames", action="store_false",
                   help=hide)   # count frames, do not record them


def tap_from_args(args, prog: str = "quadftc") -> Tap:
    """The node's :class:`Tap` from :func:`add_record_args`'s flags. A descriptor that is not
    open (or not what its flag says) ends the process with one line and exit code 2."""
    fd, spool = getattr(args, "record_fd", None), getattr(args, "spool_fd", None)
    state_fd = getattr(args, "tap_state_fd", None)
    flag = "--tap-state-fd"
    try:
        state = shared_tap_state(state_fd) if state_fd is not None and state_fd >= 0 else None
        sock = None
        if fd is not None and fd >= 0:
            flag = "--record-fd"
            sock = socket.socket(fileno=fd)
            sock.setblocking(True)
        if spool is not None and spool >= 0:
            flag = "--spool-fd"
            os.fstat(spool)
    except (OSError, ValueError) as e:
        print(f"{prog}: {flag}: {getattr(e, 'strerror', None) or e} (a descriptor quadftc run "
              "passes its nodes)", file=sys.stderr)
        raise SystemExit(2) from None
    if sock is None and state is None:
        return Tap(None)
    return Tap(sock, frames=getattr(args, "record_frames", True),
               spool_fd=spool if spool is not None and spool >= 0 else None, state=state)


# -- connection strings ------------------------------------------------------------------------
class EndpointError(ValueError):
    pass


def parse_url(url: str) -> tuple[str, str, int]:
    try:
        kind, rest = url.split(":", 1)
        host, port = rest.rsplit(":", 1)
        port = int(port)
    except ValueError:
        raise EndpointError(f"bad connection string {url!r} (want udpin:HOST:PORT, "
                            "udpout:HOST:PORT, tcp:HOST:PORT or tcpin:HOST:PORT)") from None
    kind = {"udp": "udpin"}.get(kind, kind)
    if kind not in ("udpin", "udpout", "tcp", "tcpin") or not 0 <= port <= 65535:
        raise EndpointError(f"bad connection string {url!r}")
    return kind, host or "127.0.0.1", port


def new_mav(src_system: int, src_component: int) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=src_system, srcComponent=src_component)
    mav.robust_parsing = True
    return mav


def _reset_parser(mav) -> None:
    """Datagrams are whole frames: drop a left-over partial frame (garbage) before the next."""
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink.HEADER_LEN_V1 + 2
    mav.have_prefix_error = False


# Sockets bound by the parent (``quadftc run`` binds the vehicle's listening ports itself, so it
# knows them before the vehicle has started and can start both children at once): URL -> fd,
# given with the hidden ``--bound URL=FD`` option; an Endpoint on that URL takes the socket.
PREBOUND: dict[str, int] = {}


def bind_for_child(url: str) -> tuple[socket.socket, str]:
    """A listening socket for ``udpin:``/``tcpin:`` ``url`` (port 0: a free one) to hand to a
    child process; returns it and the URL with the real port."""
    kind, host, port = parse_url(url)
    if kind == "udpin":
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind((host, port))
    elif kind == "tcpin":
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind((host, port))
        s.listen(1)
    else:
        raise EndpointError(f"only udpin/tcpin links can be bound ahead, not {url!r}")
    return s, f"{kind}:{host}:{s.getsockname()[1]}"


def add_bound_arg(p) -> None:
    import argparse
    p.add_argument("--bound", action="append", default=[], metavar="URL=FD",
                   help=argparse.SUPPRESS)


def take_bound(specs) -> None:
    """The ``--bound URL=FD`` options into :data:`PREBOUND`."""
    for spec in specs or ():
        url, _, fd = spec.rpartition("=")
        PREBOUND[url] = int(fd)


class Endpoint:
    """One MAVLink link over UDP or TCP, with its own sequence numbers and parser."""

    def __init__(self, url: str, link: str, tap: Tap, src_system: int = 1, src_component: int = 1,
                 telemetry: bool = True, connect_timeout_s: float = 10.0):
        self.kind, self.host, self.port = parse_url(url)
        self.link = LINK_ID[link]
        self.name = link
        self.tap = tap
        self.telemetry = telemetry   # vehicle: send the periodic stream here (GCS) or not (cmd)
        self.mav = new_mav(src_system, src_component)
        self.peer = None
        self.stream = self.kind in ("tcp", "tcpin")
        self.listener = None
        self.sock = None
        self.send_errors = 0
        self.last_rx = 0.0
        fd = PREBOUND.pop(url, None)
        if fd is not None and self.kind == "udpin":
            self.sock = socket.socket(fileno=fd)
        elif fd is not None and self.kind == "tcpin":
            self.listener = socket.socket(fileno=fd)
            self.listener.setblocking(False)
        elif self.kind == "udpin":
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.bind((self.host, self.port))
            self.port = self.sock.getsockname()[1]
        elif self.kind == "udpout":
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.bind(("0.0.0.0" if self.host not in ("127.0.0.1", "localhost")
                            else "127.0.0.1", 0))
            self.peer = (socket.gethostbyname(self.host), self.port)
        elif self.kind == "tcpin":
            self.listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self.listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self.listener.bind((self.host, self.port))
            self.listener.listen(1)
            self.listener.setblocking(False)
            self.port = self.listener.getsockname()[1]
        else:  # tcp client: connect, retrying for a while (the server may start later)
            deadline = time.monotonic() + connect_timeout_s
            while True:
                try:
                    self.sock = socket.create_connection((self.host, self.port), timeout=1.0)
                    break
                except OSError:
                    if time.monotonic() > deadline:
                        raise
                    time.sleep(0.1)
            self._tcp_setup()
        if self.sock is not None:
            self.sock.setblocking(False)
            if not self.stream:
                self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)

    def _tcp_setup(self) -> None:
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.setblocking(False)

    @property
    def url(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"

    def fileno(self) -> int:
        if self.sock is not None:
            return self.sock.fileno()
        return self.listener.fileno()

    # -- sending ----------------------------------------------------------------------------
    def pack(self, msg) -> bytes:
        """``msg`` (a pymavlink message object) framed with this link's ids and sequence."""
        mav = self.mav
        buf = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 255
        return buf

    def send(self, msg, sim_ns: int) -> bytes | None:
        """Pack ``msg`` (a pymavlink message object) with this link's ids and sequence, send it."""
        buf = self.pack(msg)
        self.send_bytes(buf, sim_ns)
        return buf

    def send_together(self, msgs, sim_ns: int) -> bool:
        """Several messages, each packed and recorded as its own frame; on a TCP link in one
        ``sendall`` (one segment, one wake-up of the peer instead of one per message: PX4's
        sensor frame is HIL_SENSOR with HIL_GPS / HIL_STATE_QUATERNION beside it)."""
        if not self.stream:
            return all([self.send(m, sim_ns) is not None for m in msgs])
        return self.send_frames([self.pack(m) for m in msgs], sim_ns)

    def send_frames(self, bufs: list[bytes], sim_ns: int) -> bool:
        """Frames already packed, on a TCP link in one send, each recorded once it went."""
        if not self.stream:
            return all([self.send_bytes(b, sim_ns) for b in bufs])
        if not self.stream_send(b"".join(bufs)):
            return False
        for b in bufs:
            self.tap.frame(self.link, TX, sim_ns, b)
        return True

    def stream_send(self, data) -> bool:
        """All of ``data`` onto the TCP connection: a plain send first (a sensor frame fits a
        socket buffer that is not full), blocking for the rest if any; False (counted, the
        connection dropped if the peer has gone) if it could not."""
        sock = self.sock
        if sock is None:
            return False
        try:
            try:
                sent = sock.send(data)
            except (BlockingIOError, InterruptedError):
                sent = 0
            if sent < len(data):
                sock.setblocking(True)
                try:
                    sock.sendall(memoryview(data)[sent:])
                finally:
                    sock.setblocking(False)
        except OSError as e:
            self.send_errors += 1
            if e.errno in (errno.EPIPE, errno.ECONNRESET):
                self._drop_tcp()
            return False
        return True

    def send_fields(self, msgid: int, args, sim_ns: int) -> bytes | None:
        """``send(cls(*args))`` for the sim link's per-step messages, the same bytes without
        building the message object (``fastmav``); pymavlink when it would sign."""
        _load()
        mav = self.mav
        codec = SIM_CODECS[msgid]
        if not FAST or mav.signing.sign_outgoing:
            return self.send(codec.cls(*args), sim_ns)
        buf = codec.pack(mav.seq, mav.srcSystem, mav.srcComponent, args)
        mav.seq = (mav.seq + 1) & 255
        self.send_bytes(buf, sim_ns)
        return buf

    def send_bytes(self, buf: bytes, sim_ns: int) -> bool:
        if self.stream:
            if not self.stream_send(buf):
                return False
            self.tap.frame(self.link, TX, sim_ns, buf)
            return True
        if self.peer is None:
            return False   # udpin before anyone talked to us: nowhere to send
        try:
            if self.send_hook is not None:   # fan-out to peers / impairment (link/guard.py)
                return self.send_hook(buf, sim_ns)
            self.sock.sendto(buf, self.peer)
        except OSError:
            self.send_errors += 1
            return False
        self.tap.frame(self.link, TX, sim_ns, buf)
        return True

    # -- receiving --------------------------------------------------------------------------
    # Busy-poll this long before blocking in wait(): in lockstep the answer usually comes within
    # ~100 us, and a blocked process's wake-up costs as much as a whole step (it doubles the
    # lockstep rate on a 2-core machine, at the price of a second busy core).
    spin_s = 0.0

    # Robustness hooks, installed by link.guard.install (None: the behaviour above, unchanged).
    guard = None       # receive policy: peers, drop counters, signatures
    send_hook = None   # UDP send: fan-out to several peers and/or impairment
    impair = None      # link.impair.Impairment (closed with the endpoint)
    reply_to = None    # multi-peer link: send to this address only (the requester)

    def wait(self, timeout: float) -> bool:
        """Block up to ``timeout`` s until something can be read."""
        if timeout <= 0:
            return True
        r = self._reader
        if r is not None and r.end > r.start and r.ready():
            return True   # whole frames read already, not yet taken
        if self.spin_s > 0:
            end = time.perf_counter() + min(self.spin_s, timeout)
            fd = [self.fileno()]
            while time.perf_counter() < end:
                if select.select(fd, [], [], 0)[0]:
                    return True
                # between polls, let another runnable task have this core: on 2 cores the
                # recorder otherwise waits for a spinner's time slice to end
                os.sched_yield()
        try:
            r, _, _ = select.select([self.fileno()], [], [], timeout)
        except (OSError, ValueError):
            return False
        return bool(r)

    def recv(self, sim_ns: int) -> list:
        """Everything available now (non-blocking): decoded messages, each frame recorded."""
        if self.listener is not None and self.sock is None:
            try:
                s, _ = self.listener.accept()
            except OSError:
                return []
            self.sock = s
            self._tcp_setup()
        if self.sock is None:
            return []
        if self.stream:
            reader = self.stream_reader()
            if reader is not None:
                return self._recv_stream(reader, sim_ns)
        out: list = []
        mav = self.mav
        tap = self.tap
        for _ in range(64):
            try:
                if self.stream:
                    data = self.sock.recv(65536)
                    if not data:
                        self._drop_tcp()
                        break
                else:
                    data, addr = self.sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            if not self.stream:
                if self.screen(data, addr, sim_ns):
                    self.datagram(data, addr, sim_ns, out)
                continue
            self.last_rx = time.monotonic()
            msgs = mav.parse_buffer(data) or []
            for m in msgs:
                if m.get_msgId() >= 0:
                    tap.frame(self.link, RX, sim_ns, bytes(m.get_msgbuf()))
            if self.guard is not None:
                out.extend(self.guard.accept(self, msgs, None))
                continue
            out.extend(m for m in msgs if m.get_msgId() >= 0)
        return out

    def screen(self, data, addr, sim_ns: int) -> bool:
        """A UDP datagram from ``addr`` before it is parsed: the peer policy (link/guard.py;
        without a guard a udpin link answers the last sender). False: dropped as foreign
        (counted, recorded). The nodes' fast paths call this too, then :meth:`datagram` for
        what they do not handle themselves."""
        if self.guard is not None:
            if not self.guard.pre(self, addr):
                self.tap.frame(self.link, RX, sim_ns, data)
                return False
        elif self.kind == "udpin":
            self.peer = addr
        self.last_rx = time.monotonic()
        return True

    def datagram(self, data: bytes, addr, sim_ns: int, out: list) -> list:
        """One screened UDP datagram: recorded, parsed (the per-step sim messages by
        ``fastmav``, everything else by pymavlink), its accepted messages appended to
        ``out`` (returned)."""
        mav = self.mav
        self.tap.frame(self.link, RX, sim_ns, data)
        m = None
        if self.link in _SIM_LINKS:   # only the sim link carries them: the others (the run
            # driver's, the ground stations') need no compiled code (nor numba) to read theirs
            _load()
            if FAST and mav.signing.secret_key is None:
                m = decode_sim(data)
        if m is not None:
            msgs = [m]
        else:
            try:
                msgs = mav.parse_buffer(data) or []
            except Exception:
                msgs = []
            if mav.buf_len():
                _reset_parser(mav)
        if self.guard is not None:   # drop counters, signatures (link/guard.py)
            out.extend(self.guard.accept(self, msgs, addr))
            return out
        for m in msgs:
            if m.get_msgId() >= 0:
                out.append(m)
        return out

    # -- a TCP link's byte stream (PX4's simulator link) ------------------------------------
    _reader = None

    def stream_reader(self) -> "StreamReader | None":
        """The compiled reader of this TCP link's stream (:class:`StreamReader`), or None where
        pymavlink reads it all: a signing link (HMAC: pymavlink's), a tap that must see each
        frame itself, ``QUADFTC_SIM_CODEC=pymavlink``."""
        if self._reader is None:
            _load()
            if not (FAST and self.tap.fast and self.mav.signing.secret_key is None):
                return None
            self._reader = StreamReader()
        return self._reader

    def stream_read(self, reader: "StreamReader") -> bool:
        """One read of the TCP connection into ``reader``; False if nothing came (nothing
        there, or the connection gone: then dropped). Afterwards ``reader.drained`` says
        whether the read took all there was."""
        space = reader.space()
        try:
            n = self.sock.recv_into(space)
        except OSError:   # (BlockingIOError: nothing there)
            return False
        if not n:
            self._drop_tcp()
            return False
        reader.end += n
        reader.drained = n < len(space)
        self.last_rx = time.monotonic()
        return True

    def accepted(self, msgs: list) -> list:
        """What the link's guard lets through of one read's messages (without a guard: the
        good ones, not pymavlink's bad data)."""
        if self.guard is not None:
            return self.guard.accept(self, msgs, None)
        return [m for m in msgs if m.get_msgId() >= 0]

    def _recv_stream(self, reader: "StreamReader", sim_ns: int) -> list:
        out: list = []
        for _ in range(64):
            if not self.stream_read(reader):
                break
            out.extend(self.accepted(reader.messages(self, sim_ns)))
            if reader.drained:
                break   # all there was (what comes later wakes the next wait)
        return out

    def _drop_tcp(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass
        self.sock = None
        _reset_parser(self.mav)
        if self._reader is not None:
            self._reader.clear()   # a new connection starts a new stream

    def close(self) -> None:
        if self.impair is not None:
            self.impair.close()   # what the impairment still holds goes out first
        for s in (self.sock, self.listener):
            if s is not None:
                try:
                    s.close()
                except OSError:
                    pass


def prepare_stream_reader() -> None:
    """The stream reader's compiled entry found now (on a cold cache: compiled, seconds), at a
    node's start, not on its link's first read, when a ground station already waits for it."""
    _load()
    if FAST:
        _take_frames(*_take_frames.example())


class StreamReader:
    """A TCP link's received bytes and the compiled reading of them (``core.wire.take_frames``):
    the simulator link's four messages become :class:`~.fastmav.StreamMessage` objects,
    recorded from the compiled call; any other unit (another message, MAVLink 1, a signed or
    bad frame, garbage) goes to pymavlink's parser as the very bytes pymavlink would have cut
    there, in stream order, and is recorded as :meth:`Endpoint.recv` always did. A frame split
    across reads waits here for its rest."""

    def __init__(self) -> None:
        self.buf = np.zeros(1 << 17, np.uint8)
        self.view = memoryview(self.buf)
        self.start = self.end = 0
        self.drained = True
        self.one = np.zeros(wire.MAV_MAX_FRAME + wire.MAV_SIGNATURE_LEN, np.uint8)
        self.pay, self.h = np.zeros(256, np.uint8), np.zeros(wire.N_HDR, np.int64)
        self.kinds = np.zeros(wire.N_ROWS, np.int64)
        self.vals = np.zeros((wire.N_ROWS, wire.N_ROW_FLOATS))
        self.ints = np.zeros((wire.N_ROWS, wire.N_ROW_INTS), np.int64)

    def clear(self) -> None:
        self.start = self.end = 0

    def space(self) -> memoryview:
        """Where the next read goes (the unread rest moved to the front first when the room
        behind it is short: at most one partial frame is ever left unread)."""
        if self.end > self.buf.shape[0] - 65536:
            n = self.end - self.start
            self.buf[:n] = self.buf[self.start:self.end].copy()
            self.start, self.end = 0, n
        return self.view[self.end:]

    def ready(self) -> bool:
        """A whole unit is here, unread (``Endpoint.wait`` does not block then)."""
        n = self.end - self.start
        if n <= 0:
            return False
        b = int(self.buf[self.start])
        if b != wire.MAV_STX2 and b != wire.MAV_STX1:
            return True
        if n < 3:
            return False
        k = int(self.buf[self.start + 1]) + (wire.MAV_HEADER_LEN + 2 if b == wire.MAV_STX2
                                             else 8)
        if b == wire.MAV_STX2 and int(self.buf[self.start + 2]) & 1:
            k += wire.MAV_SIGNATURE_LEN
        return k <= n

    def take(self, tap: "Tap", link: int, sim_ns: int, stop_id: int = -2) -> int:
        """The rows of the whole frames at the head (``core.wire.take_frames``); 0: none."""
        if tap.st[wire.T_POS] >= FLUSH_BYTES:
            tap.flush()   # room for the rows' records
        rows, pos = _take_frames(self.buf, self.start, self.end, self.one, self.pay, self.h,
                                 self.kinds, self.vals, self.ints, tap.block, tap.st, tap.keep,
                                 link, sim_ns, time.time_ns(), stop_id)
        self.start = pos
        if self.start == self.end:
            self.start = self.end = 0
        return rows

    def messages(self, ep: "Endpoint", sim_ns: int) -> list:
        """Every whole unit read so far, as messages (pymavlink's ``MAVLink_bad_data`` for
        garbage, as its parser gives it)."""
        out: list = []
        while self.end > self.start:
            rows = self.take(ep.tap, ep.link, sim_ns)
            if not rows:
                break
            self.row_messages(ep, sim_ns, rows, out)
        return out

    def row_messages(self, ep: "Endpoint", sim_ns: int, rows: int, out: list) -> None:
        """The ``rows`` last taken as messages, onto ``out``."""
        tap = ep.tap
        kinds = self.kinds[:rows].tolist()
        for r, k in enumerate(kinds):
            iv = self.ints[r].tolist()
            if k == wire.OTHER:   # the very bytes pymavlink's parser would have cut here
                data = self.buf[iv[0]:iv[0] + iv[1]].tobytes()
                try:
                    msgs = ep.mav.parse_buffer(data) or []
                except Exception:
                    msgs = []
                if ep.mav.buf_len():
                    _reset_parser(ep.mav)
                for m in msgs:
                    if m.get_msgId() >= 0:
                        tap.frame(ep.link, RX, sim_ns, bytes(m.get_msgbuf()))
                out.extend(msgs)
            else:
                out.append(STREAM_MESSAGES[k](iv[0] & _U64, (iv[1], iv[2]),
                                              self.vals[r].tolist(), iv[3:]))


_U64 = (1 << 64) - 1


# -- small helpers -------------------------------------------------------------------------
def statustext_messages(severity: int, text: str) -> list:
    """STATUSTEXT message(s) for ``text``: one if it fits in 50 chars, else MAVLink 2 chunks."""
    raw = text.encode("utf-8", errors="replace")
    if len(raw) <= 50:
        return [mavlink.MAVLink_statustext_message(severity, raw, 0, 0)]
    statustext_messages.seq = getattr(statustext_messages, "seq", 0) % 65535 + 1
    chunks = [raw[i:i + 50] for i in range(0, len(raw), 50)]
    if len(chunks[-1]) == 50:
        chunks.append(b"")   # a full last chunk is followed by an empty one (terminator)
    return [mavlink.MAVLink_statustext_message(severity, c, statustext_messages.seq, i)
            for i, c in enumerate(chunks)]


def param_name(m) -> str:
    pid = m.param_id
    if isinstance(pid, bytes):
        pid = pid.decode("ascii", errors="replace")
    return pid.split("\x00", 1)[0]


class ParentWatch:
    """Exit when the parent dies: PR_SET_PDEATHSIG on Linux, and polling os.getppid()."""

    def __init__(self, enabled: bool = True):
        import quadftc_sitl   # the package's own __init__: captured before any heavy import
        self.enabled = enabled
        self.ppid = quadftc_sitl.PARENT_PID_AT_START
        if enabled and sys.platform.startswith("linux"):
            try:
                import ctypes
                import signal
                libc = ctypes.CDLL(None, use_errno=True)
                libc.prctl(1, int(signal.SIGTERM), 0, 0, 0)   # PR_SET_PDEATHSIG
            except Exception:
                pass

    def parent_gone(self) -> bool:
        return self.enabled and os.getppid() != self.ppid
