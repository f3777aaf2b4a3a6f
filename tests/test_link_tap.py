"""The recording tap (link/transport.py Tap): records appended to its preallocated block by the
one compiled writer (core/wire.py record_into) reach the recorder's reader intact and in order,
over a real Unix socket pair."""
import json
import socket
import struct
import threading

import numpy as np

from quadftc_sitl.core import wire
from quadftc_sitl.link.transport import (FLUSH_BYTES, K_FRAME, K_JSON, K_ROW, K_STATS, LINK_ID,
                                         RX, TX, Tap)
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
