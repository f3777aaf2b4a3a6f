"""Seeded link impairment at the sending side of a UDP link: loss, duplication, reordering,
delay and jitter, for testing what the protocol does when the network misbehaves.

``--impair loss=0.1,dup=0.02,reorder=0.02,delay_ms=5,jitter_ms=20,seed=1`` (any subset):

* ``loss``     probability that a datagram is not sent at all;
* ``dup``      probability that a sent datagram is sent twice;
* ``reorder``  probability that a datagram is held back and sent after the next one (or after
  ``reorder_ms``, default 2 ms, if no next one comes);
* ``delay_ms`` fixed delay of every datagram, ``jitter_ms`` plus a uniform random extra in
  [0, jitter_ms] (with jitter, datagrams can overtake each other, as on a real network);
* ``seed``     the random stream (one ``random.Random`` per link: the same seed and the same
  sequence of datagrams give the same decisions).

Recording: a datagram dropped here never reaches the wire and is **not** recorded as sent; a
duplicated one is recorded twice; a delayed or reordered one is recorded once, when it is
handed to the link (its wall time in the MCAP is the hand-off, not the wire time). Every
decision is counted (:meth:`Impairment.stats`, in the process's ``quadftc.link.stats``).
Delayed datagrams are sent by one helper thread per impaired link; at close whatever is still
waiting is sent at once.
"""
from __future__ import annotations

import heapq
import random
import threading
import time

KEYS = {"loss": float, "dup": float, "reorder": float, "delay_ms": float, "jitter_ms": float,
        "reorder_ms": float, "seed": int}


class ImpairError(ValueError):
    pass


def parse_impair(spec: str | None) -> dict | None:
    """``"loss=0.1,dup=0.02,seed=1"`` -> dict; None/""/"none" -> None. Refuses unknown keys and
    out-of-range values."""
    if spec is None or spec.strip() in ("", "none", "off"):
        return None
    out = {"loss": 0.0, "dup": 0.0, "reorder": 0.0, "delay_ms": 0.0, "jitter_ms": 0.0,
           "reorder_ms": 2.0, "seed": 0}
    for part in spec.split(","):
        part = part.strip()
        if not part:
            continue
        k, sep, v = part.partition("=")
        k = k.strip()
        if not sep or k not in KEYS:
            raise ImpairError(f"bad impairment {part!r} (keys: {', '.join(KEYS)})")
        try:
            out[k] = KEYS[k](v)
        except ValueError:
            raise ImpairError(f"bad value in {part!r}") from None
    for k in ("loss", "dup", "reorder"):
        if not 0.0 <= out[k] <= 1.0:
            raise ImpairError(f"{k} must be in [0, 1], got {out[k]!r}")
    if out["loss"] >= 1.0:
        raise ImpairError("loss must be below 1")
    for k in ("delay_ms", "jitter_ms", "reorder_ms"):
        if not 0.0 <= out[k] <= 10_000.0:
            raise ImpairError(f"{k} must be in [0, 10000], got {out[k]!r}")
    return out


class Impairment:
    """Decides per datagram; sends now, later (helper thread) or never."""

    def __init__(self, spec: dict, seed_offset: int = 0):
        self.spec = dict(spec)
        self.rng = random.Random(int(spec.get("seed", 0)) * 1000 + seed_offset)
        self.loss, self.dup, self.reorder = spec["loss"], spec["dup"], spec["reorder"]
        self.delay = spec["delay_ms"] * 1e-3
        self.jitter = spec["jitter_ms"] * 1e-3
        self.reorder_s = spec.get("reorder_ms", 2.0) * 1e-3
        self.counts = {"offered": 0, "dropped": 0, "duplicated": 0, "reordered": 0,
                       "delayed": 0, "sent": 0}
        self._held = None                 # (sock, buf, peer) held back for reordering
        self._heap: list = []
        self._seq = 0
        self._cv = threading.Condition()
        self._thread: threading.Thread | None = None
        self._closed = False

    def stats(self) -> dict:
        return {"spec": {k: v for k, v in self.spec.items()}, **self.counts}

    # -- the decision, called from Endpoint.send_bytes -------------------------------------
    def send(self, sock, buf: bytes, peer) -> int:
        """How many copies of ``buf`` will go on the wire (0, 1 or 2); they are sent now or
        queued. Socket errors are swallowed (UDP: the caller counts nothing either way)."""
        c = self.counts
        c["offered"] += 1
        r = self.rng.random
        if r() < self.loss:
            c["dropped"] += 1
            self._release_held(sock)
            return 0
        copies = 2 if r() < self.dup else 1
        if copies == 2:
            c["duplicated"] += 1
        hold = r() < self.reorder
        extra = [self.delay + (r() * self.jitter if self.jitter else 0.0) for _ in range(copies)]
        for d in extra:
            if hold and self._held is None:
                c["reordered"] += 1
                self._held = (sock, buf, peer)
                self._schedule(self.reorder_s + d, sock, buf, peer, held=True)
                hold = False
                continue
            if d > 0:
                c["delayed"] += 1
                self._schedule(d, sock, buf, peer)
            else:
                self._sendto(sock, buf, peer)
        if not hold:
            self._release_held(sock, after=buf)
        return copies

    def _release_held(self, sock, after: bytes | None = None) -> None:
        """The next datagram went (or was lost): the held one goes now, after it."""
        with self._cv:
            h = self._held
            if h is None or h[1] is after:
                return
            self._held = None
            # mark the queued copy as already sent
            for i, item in enumerate(self._heap):
                if item[4] is h[1] and item[5]:
                    self._heap[i] = (item[0], item[1], None, None, None, False)
        self._sendto(h[0], h[1], h[2])

    def _sendto(self, sock, buf, peer) -> None:
        try:
            sock.sendto(buf, peer)
            self.counts["sent"] += 1
        except OSError:
            pass

    def _schedule(self, delay_s: float, sock, buf, peer, held: bool = False) -> None:
        with self._cv:
            self._seq += 1
            heapq.heappush(self._heap, (time.monotonic() + delay_s, self._seq, sock, peer, buf,
                                        held))
            if self._thread is None:
                self._thread = threading.Thread(target=self._run, name="impair", daemon=True)
                self._thread.start()
            self._cv.notify()

    def _run(self) -> None:
        while True:
            with self._cv:
                while not self._closed and (not self._heap
                                            or self._heap[0][0] > time.monotonic()):
                    timeout = None if not self._heap else self._heap[0][0] - time.monotonic()
                    self._cv.wait(timeout)
                if self._closed and not self._heap:
                    return
                due, _, sock, peer, buf, held = heapq.heappop(self._heap)
                if held and self._held is not None and self._held[1] is buf:
                    self._held = None
            if sock is not None:
                self._sendto(sock, buf, peer)

    def close(self) -> None:
        """Send whatever still waits, now (then the socket may close)."""
        with self._cv:
            pending = sorted(self._heap)
            self._heap.clear()
            self._held = None
            self._closed = True
            self._cv.notify_all()
        for item in pending:
            if item[2] is not None:
                self._sendto(item[2], item[4], item[3])
        if self._thread is not None:
            self._thread.join(timeout=1.0)
