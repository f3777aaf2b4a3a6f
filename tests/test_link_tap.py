"""The recording tap (link/transport.py Tap): records appended to its preallocated block by the
one compiled writer (core/wire.py record_into) reach the recorder's reader intact and in order,
over a real Unix socket pair or into the process's spool file (hello and stats over the socket
too); its state shared through a file mapped by a reader; a spool file that cannot be written
(a full disk) drops the records it says it dropped and nothing else breaks."""
import json
import os
import socket
import struct
import threading

import numpy as np

from quadftc_sitl.core import wire
from quadftc_sitl.link.transport import (FLUSH_BYTES, K_FRAME, K_HELLO, K_JSON, K_ROW, K_STATS,
                                         LINK_ID, RX, TAP_STATE_WORDS, TX, Tap,
                                         shared_tap_state)
from quadftc_sitl.recording.spool import read_records


class Reader(threading.Thread):
    """The recorder's end of the stream: everything to a file, read back by the spool's
    reader (a thread: the tap blocks once the socket's buffer is full, as with the recorder)."""

    def __init__(self, sock, path):
        super().__init__(daemon=True)
        self.sock, self.path = sock, path
        self.start()

    def run(self):
        with open(self.path, "wb") as f:
            while True:
                b = self.sock.recv(1 << 20)
                if not b:
                    break
                f.write(b)

    def records(self):
        self.join(timeout=60)
        return list(read_records(self.path))


def test_records_reach_the_reader_in_order_counts_and_a_record_larger_than_the_block(tmp_path):
    a, b = socket.socketpair()
    reader = Reader(b, tmp_path / "rec")
    tap = Tap(a)
    sim, gcs = LINK_ID["sim"], LINK_ID["gcs"]
    frames = [bytes([k % 256]) * (1 + k % 300) for k in range(2000)]   # > FLUSH_BYTES in all
    assert sum(map(len, frames)) > FLUSH_BYTES
    sent = []
    for k, fr in enumerate(frames):
        link, d = (sim, TX) if k % 3 else (gcs, RX)
        # bytes, bytearray and memoryview: what the links hand the tap
        tap.frame(link, d, 1000 * k, (bytes, bytearray, memoryview)[k % 3](fr))
        sent.append((K_FRAME, link, d, 1000 * k, fr))
    row = struct.pack("<3d", 1.5, -2.0, 3.25)
    tap.record(K_ROW, 7, row)
    tap.json("/vehicle/faults", {"loss": [0.5]}, 8)
    big = bytes(range(256)) * (len(tap.block) // 256 + 10)   # larger than the whole block
    tap.record(K_ROW, 9, big)
    sent += [(K_ROW, 0, 0, 7, row), (K_JSON, 0, 0, 8, b'/vehicle/faults\n{"loss": [0.5]}'),
             (K_ROW, 0, 0, 9, big)]
    tap.close({"x": 1})
    got = reader.records()
    assert [(k, lk, d, ns, bytes(p)) for k, lk, d, ns, _, p in got[:-1]] == sent
    assert got[-1][0] == K_STATS and json.loads(got[-1][5])["x"] == 1
    walls = [r[4] for r in got]
    assert walls == sorted(walls) and walls[0] > 0
    n_sim = sum(1 for k in range(len(frames)) if k % 3)
    assert tap.counts_by_name() == {"sim/tx": n_sim, "gcs/rx": len(frames) - n_sim}


def test_frames_counted_not_recorded_without_a_stream_or_with_frames_off(tmp_path):
    tap = Tap(None)
    tap.frame(0, TX, 1, b"abc")
    tap.record(K_ROW, 1, b"x" * 8)
    assert tap.counts_by_name() == {"sim/tx": 1} and tap.st[wire.T_POS] == 0
    a, b = socket.socketpair()
    reader = Reader(b, tmp_path / "rec")
    tap = Tap(a, frames=False)
    tap.frame(0, RX, 1, b"abc")
    tap.record(K_ROW, 2, b"y" * 8)
    tap.close()
    got = reader.records()
    assert [(r[0], r[3], bytes(r[5])) for r in got] == [(K_ROW, 2, b"y" * 8)]
    assert tap.counts_by_name() == {"sim/rx": 1}


def test_cut_takes_back_one_frame_and_keeps_what_follows(tmp_path):
    a, b = socket.socketpair()
    reader = Reader(b, tmp_path / "rec")
    tap = Tap(a)
    tap.frame(0, RX, 1, b"first")
    start = int(tap.st[wire.T_POS])
    tap.frame(0, TX, 2, b"refused by the socket")
    end = int(tap.st[wire.T_POS])
    tap.record(K_ROW, 3, np.arange(2.0).tobytes())
    tap.cut(start, end, 0, TX)
    tap.close()
    got = reader.records()
    assert [(r[0], r[3], bytes(r[5])) for r in got] == [
        (K_FRAME, 1, b"first"), (K_ROW, 3, np.arange(2.0).tobytes())]
    assert tap.counts_by_name() == {"sim/rx": 1}


def test_spool_file_gets_every_record_and_the_socket_only_hello_and_stats(tmp_path):
    a, b = socket.socketpair()
    reader = Reader(b, tmp_path / "socket")
    spool = tmp_path / "vehicle.rec"
    fd = os.open(spool, os.O_WRONLY | os.O_CREAT | os.O_APPEND)
    tap = Tap(a, spool_fd=fd)
    tap.record(K_HELLO, 0, b'{"process": "vehicle"}')
    frames = [bytes([k % 256]) * (1 + k % 200) for k in range(3000)]   # several flushes
    for k, fr in enumerate(frames):
        tap.frame(LINK_ID["sim"], TX, 1000 * k, fr)
    tap.record(K_ROW, 5, struct.pack("<2d", 1.0, 2.0))
    tap.close({"x": 2})
    on_socket = reader.records()
    assert [r[0] for r in on_socket] == [K_HELLO, K_STATS]
    assert json.loads(on_socket[1][5])["x"] == 2
    got = read_records(spool)
    assert [r[0] for r in got] == [K_HELLO] + [K_FRAME] * len(frames) + [K_ROW, K_STATS]
    assert [bytes(r[5]) for r in got[1:-2]] == frames
    assert [bytes(r[5]) for r in (got[0], got[-1])] == [bytes(r[5]) for r in on_socket]
    with __import__("pytest").raises(OSError):
        os.fstat(fd)   # the tap closed its spool file


def test_shared_state_shows_the_latest_frame_time_to_a_reader(tmp_path):
    import mmap
    with open(tmp_path / "state", "w+b") as f:
        st = shared_tap_state(f.fileno())
        view = mmap.mmap(f.fileno(), 8 * TAP_STATE_WORDS)   # the run driver's side

        def sim_ns():
            return struct.unpack_from("<q", view, 8 * wire.T_SIM)[0]
        tap = Tap(None, state=st)   # unrecorded (--record off): progress still moves
        assert sim_ns() == 0
        tap.frame(LINK_ID["sim"], TX, 5_000_000, b"abc")
        tap.frame(LINK_ID["gcs"], TX, 3_000_000, b"older")   # not back in time
        assert sim_ns() == 5_000_000 and tap.counts_by_name() == {"sim/tx": 1, "gcs/tx": 1}
        tap.frame(LINK_ID["sim"], RX, 6_000_000, b"abc")
        assert sim_ns() == 6_000_000


def test_full_disk_drops_records_says_so_and_the_flight_goes_on(tmp_path):
    if not os.path.exists("/dev/full"):
        __import__("pytest").skip("no /dev/full here")
    a, b = socket.socketpair()
    reader = Reader(b, tmp_path / "socket")
    tap = Tap(a, spool_fd=os.open("/dev/full", os.O_WRONLY))
    tap.record(K_HELLO, 0, b"{}")
    for k in range(2000):
        tap.frame(0, TX, k, b"x" * 100)   # flushes hit ENOSPC: no exception here
    assert tap.broken and "spool file" in tap.error
    tap.close({"y": 1})
    on_socket = reader.records()
    stats = json.loads(on_socket[-1][5])
    assert stats["y"] == 1 and "No space left" in stats["record_error"]
    assert tap.counts_by_name() == {"sim/tx": 2000}   # counted all the same


def test_a_node_given_a_bad_recording_descriptor_refuses_on_one_line(tmp_path):
    import subprocess
    import sys
    for flag in ("--tap-state-fd", "--record-fd", "--spool-fd"):
        r = subprocess.run([sys.executable, "-m", "quadftc_sitl.cli", "vehicle", flag, "77",
                            "--sim", "udpin:127.0.0.1:0", "--gcs", "none", "--cmd", "none"],
                           capture_output=True, text=True, timeout=120)
        assert r.returncode == 2, r.stderr
        assert r.stderr.strip().splitlines() == [
            f"quadftc vehicle: {flag}: Bad file descriptor (a descriptor quadftc run passes "
            "its nodes)"], r.stderr
