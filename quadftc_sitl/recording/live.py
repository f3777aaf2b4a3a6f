"""A flight served live to Foxglove over its WebSocket protocol, with the official ``foxglove-sdk``.

``quadftc run --live``, ``quadftc vehicle --live`` and ``quadftc replay FLIGHT --live`` serve
the channels a recording has (the decoded MAVLink JSON channels, ``/controller/internals``,
``/vehicle/faults``) and Foxglove's well-known ones (:mod:`.wellknown`), with the same topics,
schema names and schemas as the MCAP file, so one layout (``docs/foxglove-layout.json``) works
on both.  Raw MAVLink channels are not served (Foxglove cannot show them).

Never slows the flight: :meth:`LiveServer.offer` is called on the recording path and only
compares a time stamp and queues the bytes; every :data:`BATCH_S` of wall time the queue goes to
the SDK in one burst, whose server threads (Rust, off the GIL) write to the clients.  Data
channels are thinned to ``rate_hz`` of *simulated* time per topic
(``/tf`` and ``/vehicle/pose`` too; the scene, the log and the faults never); what is thinned
is counted in :attr:`LiveServer.thinned`.  A client that reads too slowly loses the oldest messages of its
own queue (the SDK's ``message_backlog_size``, default :data:`BACKLOG`): the SDK does not say
how many, so that loss is bounded but not counted here.
"""
from __future__ import annotations

import sys
import time
from time import monotonic as _monotonic

__all__ = ["BACKLOG", "DEFAULT_ADDRESS", "LiveServer", "parse_address"]

DEFAULT_ADDRESS = "127.0.0.1:8765"
BACKLOG = 1024
# of simulated time, per topic: a lockstep flight runs 5-10x real time, so 20 Hz of it is
# 100-200 Hz on the screen; every message costs the server, the socket and the client
RATE_HZ = 20.0
BATCH_S = 0.05   # wall time between bursts to the SDK (20 screen updates a second)
CLOSE_GRACE_S = 0.2   # for the SDK's sender to write the last burst before the server stops
# rare and each one matters: never thinned
_UNTHINNED = ("/vehicle/scene", "/log", "/vehicle/faults")
_TF = "/tf"


def parse_address(text: str | None) -> tuple[str, int]:
    """``HOST:PORT``, ``:PORT``, ``PORT`` or None (the default) -> (host, port)."""
    text = (text or DEFAULT_ADDRESS).strip()
    host, sep, port = text.rpartition(":")
    if not sep:
        host, port = "", text
    host = host.strip("[]") or "127.0.0.1"
    try:
        p = int(port)
    except ValueError:
        raise ValueError(f"--live: not HOST:PORT: {text!r}") from None
    if not 0 <= p <= 65535:
        raise ValueError(f"--live: port out of range: {p}")
    return host, p


class LiveServer:
    """The Foxglove WebSocket server of one process.  ``schemas``: topic -> (schema name, JSON
    Schema bytes), e.g. the recorder's :attr:`~.recorder.FlightRecorder.schemas` (shared, so a
    channel is advertised with its schema the first time a message comes)."""

    def __init__(self, address: str | None = None, *, schemas: dict | None = None,
                 rate_hz: float = RATE_HZ, name: str = "quadftc-sitl", backlog: int = BACKLOG,
                 quiet: bool = False):
        import foxglove
        self._fg = foxglove
        self.host, port = parse_address(address)
        self.context = foxglove.Context()
        self.subscriptions = 0
        live = self

        class _Listener:
            def on_subscribe(self, client, channel):
                live.subscriptions += 1

            def on_unsubscribe(self, client, channel):
                live.subscriptions -= 1

        self.server = foxglove.start_server(name=name, host=self.host, port=port,
                                            context=self.context, message_backlog_size=backlog,
                                            server_listener=_Listener())
        self.port = self.server.port
        self.schemas = schemas if schemas is not None else {}
        self.period_ns = int(1e9 / rate_hz)
        self.channels: dict[str, object] = {}
        self.due: dict[str, int] = {}
        self.sent = 0
        self.thinned = 0
        self.pending: list = []
        self.batch_s = BATCH_S
        self.next_flush = 0.0
        self.errors = 0
        if not quiet:
            print(f"live: Foxglove WebSocket server on ws://{self.host}:{self.port} "
                  f"(Foxglove: Open connection, Foxglove WebSocket)", file=sys.stderr, flush=True)

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    def _channel(self, topic: str):
        fg = self._fg
        entry = self.schemas.get(topic)
        if entry is None:
            ch = fg.Channel(topic, message_encoding="json", context=self.context)
        else:
            name, data = entry
            ch = fg.Channel(topic, message_encoding="json", context=self.context,
                            schema=fg.Schema(name=name, encoding="jsonschema", data=bytes(data)))
        self.channels[topic] = ch
        return ch

    def offer(self, topic: str, payload: bytes, log_time_ns: int) -> None:
        """One JSON message of ``topic`` at simulated ``log_time_ns``: served unless thinned.
        Never raises, never blocks."""
        if topic not in _UNTHINNED:
            due, last = self.due.get(topic, (0, -1))
            if log_time_ns < due and log_time_ns + self.period_ns >= due and \
                    not (log_time_ns == last and topic == _TF):
                self.thinned += 1
                return
            # /tf: the reference's transform at the body's time stamp passes too
            self.due[topic] = (log_time_ns - log_time_ns % self.period_ns + self.period_ns,
                               log_time_ns)
        self.pending.append((topic, payload, log_time_ns))
        now = _monotonic()
        if now >= self.next_flush:
            self.next_flush = now + self.batch_s
            self.flush()

    def flush(self) -> None:
        """Hand the messages offered since the last flush to the SDK, in one burst: the
        server's threads and the client wake once per burst (every :data:`BATCH_S` of wall
        time) instead of once per message, which on two busy cores is what costs the flight."""
        pending, self.pending = self.pending, []
        for topic, payload, log_time_ns in pending:
            try:
                ch = self.channels.get(topic)
                if ch is None:
                    ch = self._channel(topic)
                ch.log(payload, log_time=log_time_ns)
                self.sent += 1
            except Exception:
                self.errors += 1

    def reset(self, schemas: dict) -> None:
        """A new flight (the next law): its recorder's schemas; the old channels are
        unadvertised, so a law's internals come with their own schema."""
        self.flush()
        for ch in self.channels.values():
            try:
                ch.close()
            except Exception:
                pass
        self.channels.clear()
        self.due.clear()
        self.schemas = schemas

    def stats(self) -> dict:
        return {"url": self.url, "sent": self.sent, "thinned": self.thinned,
                "errors": self.errors, "channels": len(self.channels),
                "subscriptions": self.subscriptions}

    def close(self) -> None:
        """The last burst handed to the SDK, then the server stopped. ``stop`` drops what the
        SDK's sender has not written yet (a client lost the last of a /tf pair 2 times in 4):
        the server waits ``CLOSE_GRACE_S`` between the two."""
        try:
            self.flush()
            if self.channels:
                time.sleep(CLOSE_GRACE_S)
            self.server.stop()
        except Exception:
            pass


def live_tap(tap, address: str | None, motors, quiet: bool = False):
    """``quadftc vehicle --live``: a :class:`~quadftc_sitl.link.transport.Tap` that does what
    ``tap`` does and also serves the well-known channels (and ``/vehicle/faults``) from the
    frames the vehicle sends and receives, as the recorder would write them."""
    from ..link.transport import DIRS, LINKS, Tap
    from .fastdecode import fast_decoder
    from .topics import FAULTS_SCHEMA, FAULTS_TOPIC
    from .wellknown import TOPICS, FrameWatch, SceneView, schema_bytes
    import json

    server = LiveServer(address, quiet=quiet)
    for topic, name in TOPICS.items():
        server.schemas[topic] = (name, schema_bytes(name))
    server.schemas[FAULTS_TOPIC] = (FAULTS_SCHEMA["title"],
                                    json.dumps(FAULTS_SCHEMA).encode())
    watch = FrameWatch(SceneView(motors, server.offer))
    table = {(LINKS.index(k[0]), DIRS.index(k[1])): v for k, v in watch.watch.items()}
    decode = fast_decoder()

    class LiveTap(Tap):
        fast = False   # every frame through frame() below: what --live serves is decoded here

        def frame(self, link, direction, sim_ns, data):
            Tap.frame(self, link, direction, sim_ns, data)
            w = table.get((link, direction))
            if w and len(data) > 9 and data[0] == 0xFD:
                cb = w.get(data[7] | (data[8] << 8) | (data[9] << 16))
                if cb is not None:
                    r = decode(bytes(data))
                    if r is not None:
                        try:
                            cb(r[2], sim_ns)
                        except Exception:
                            server.errors += 1

        def json(self, topic, obj, sim_ns):
            Tap.json(self, topic, obj, sim_ns)
            if topic == FAULTS_TOPIC:
                server.offer(topic, json.dumps(obj).encode(), sim_ns)
                watch.faults(obj, sim_ns)

        def close(self, stats=None):
            try:
                Tap.close(self, stats)
            finally:
                server.close()

    out = LiveTap(tap.sock, tap.flush_interval_s, frames=tap.frames, spool_fd=tap.spool_fd,
                  state=tap.st)
    out.server = server
    return out
