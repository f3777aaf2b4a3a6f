"""What a link accepts: per-datagram drop counters, the peer policy, signatures, and the send
side's multi-peer fan-out and impairment. Installed on an :class:`~.transport.Endpoint` by
:func:`install`; without it an Endpoint behaves as before (the driver's, for instance).

Receiving (:meth:`Guard.accept`, once per UDP datagram, after the parser):

* a datagram that yields no accepted message is **dropped** and counted once, by its first
  reason: ``junk`` (no MAVLink frame, truncated frame, bad length or flags), ``crc`` (bad
  CRC), ``unknown`` (message id not in the dialect), ``foreign`` (from an address this link
  does not talk to, see below), ``unsigned`` / ``badsig`` / ``replay`` (signing, below);
* **peers.** ``udpout`` links talk to one fixed address: datagrams from anywhere else are
  foreign. The sim link's ``udpin`` side (the vehicle) has one peer, the controller: the
  first sender of a valid (and, with a key, signed) frame; another address takes over only
  once the peer has been silent for ``takeover_s`` (a restarted controller reconnects; a
  stray sender cannot steal the link mid-flight). Ground-station ``udpin`` links (``cmd``)
  keep every address that sent a valid frame (up to 16, forgotten after 30 s of silence):
  answers go to the sender of the request, the stream and notices to all of them;
* **signing** (a key configured): on links with ``require_all`` (the sim link, both ends)
  every frame must be signed; elsewhere (ground-station links) the messages in
  :data:`PROTECTED` must be, the others (HEARTBEAT, parameter reads, REQUEST_MESSAGE ...) may
  come unsigned. Any signed frame is checked, and a bad or replayed one is dropped even if
  it need not have been signed.

Sending (:class:`Sender`, only where needed: multi-peer links and impaired links): fan-out
to the peers or to the requester, and :class:`~.impair.Impairment`. The recording tap counts
one ``tx`` frame per frame put on the wire (a frame sent to three peers is recorded once; a
datagram the impairment drops is not recorded, a duplicated one twice).
"""
from __future__ import annotations

import time

from pymavlink.dialects.v20 import common as mavlink

from . import signing
from .signing import OK, Verifier

M = mavlink
REASONS = ("junk", "crc", "unknown", "foreign", "unsigned", "badsig", "replay")
SIG_REASONS = ("unsigned", "badsig", "replay")
# NAMED_VALUE_INT names (<= 10 chars) of the drop counters; the controller's start with c_.
NV_NAMES = {"junk": "rx_junk", "crc": "rx_crc", "unknown": "rx_unknown",
            "foreign": "rx_foreign", "unsigned": "rx_nosig", "badsig": "rx_badsig",
            "replay": "rx_replay"}
NV_NAMES_CTL = {k: "c_" + v[3:] for k, v in NV_NAMES.items()}

# With a key, these must come signed on ground-station links (they change something).
PROTECTED = {M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT,
             M.MAVLINK_MSG_ID_PARAM_SET, M.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET,
             M.MAVLINK_MSG_ID_PARAM_EXT_SET, M.MAVLINK_MSG_ID_SETUP_SIGNING,
             M.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS, M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION}
# ... except these commands, which only read.
READ_ONLY_COMMANDS = {M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES}

MAX_PEERS = 16
PEER_TTL_S = 30.0


def _bad_reason(m) -> str:
    if m.get_msgId() == M.MAVLINK_MSG_ID_UNKNOWN:
        return "unknown"
    r = str(getattr(m, "reason", ""))
    return "crc" if "CRC" in r else "junk"


class Guard:
    def __init__(self, verifier: Verifier | None = None, require_all: bool = False,
                 multi_peer: bool = False, takeover_s: float = 0.5):
        self.verifier = verifier
        self.require_all = require_all
        self.multi = multi_peer
        self.takeover_s = takeover_s
        self.drops = dict.fromkeys(REASONS, 0)
        self.peer_rx = 0.0            # monotonic time of the last datagram from the peer
        self.gap = 0.0                # udpout: silence before the datagram being handled
        self.peers: dict = {}         # multi-peer: addr -> last accepted frame (monotonic)
        self.takeovers = 0
        self._sig_noticed = 0
        self._tentative = None        # (old peer, old peer_rx) while a new one is on trial

    # -- counters -------------------------------------------------------------------------
    def total(self) -> int:
        return sum(self.drops.values())

    def sig_drops(self) -> int:
        return sum(self.drops[r] for r in SIG_REASONS)

    def sig_notice(self) -> int:
        """Signature drops since the last call (for a rate-limited STATUSTEXT)."""
        n = self.sig_drops()
        new, self._sig_noticed = n - self._sig_noticed, n
        return new

    def stats(self) -> dict:
        d = {k: v for k, v in self.drops.items() if v}
        if self.takeovers:
            d["peer_takeovers"] = self.takeovers
        return d

    @property
    def settled(self) -> bool:
        """No new peer on trial (after :meth:`pre`): the datagram is from the link's peer."""
        return self._tentative is None

    # -- receiving ------------------------------------------------------------------------
    def _needs_signature(self, m) -> bool:
        mid = m.get_msgId()
        if self.require_all:
            return True
        if mid not in PROTECTED:
            return False
        if mid in (M.MAVLINK_MSG_ID_COMMAND_LONG, M.MAVLINK_MSG_ID_COMMAND_INT):
            return m.command not in READ_ONLY_COMMANDS
        return True

    def pre(self, ep, addr) -> bool:
        """Before parsing a UDP datagram from ``addr``: False drops it as foreign (counted)."""
        now = time.monotonic()
        self._tentative = None
        if ep.kind == "udpout":
            if addr != ep.peer:
                self.drops["foreign"] += 1
                return False
            self.gap = now - self.peer_rx
            self.peer_rx = now
            return True
        if self.multi or addr == ep.peer:
            if not self.multi:
                self.peer_rx = now
            return True
        if ep.peer is not None and now - self.peer_rx < self.takeover_s:
            self.drops["foreign"] += 1
            return False
        # a new peer (none yet, or the old one silent): taken if the datagram is accepted
        self._tentative = (ep.peer, self.peer_rx)
        ep.peer = addr
        self.peer_rx = now
        return True

    def accept(self, ep, msgs, addr) -> list:
        """The messages of one datagram (or stream read) that this link accepts."""
        good = []
        reason = None
        v = self.verifier
        for m in msgs:
            if m.get_msgId() < 0:
                if reason is None:
                    reason = _bad_reason(m)
                continue
            if v is not None:
                mb = m.get_msgbuf()
                signed = mb[0] == 0xFD and mb[2] & 1
                if signed or self._needs_signature(m):
                    r = v.check(mb)
                    if r != OK:
                        if reason is None:
                            reason = r
                        continue
            good.append(m)
        tentative, self._tentative = self._tentative, None
        if not good:
            self.drops[reason or "junk"] += 1
            if tentative is not None:     # not a peer after all
                ep.peer, self.peer_rx = tentative
            return good
        if tentative is not None and tentative[0] is not None:
            self.takeovers += 1
        if addr is not None and self.multi and ep.kind == "udpin":
            now = time.monotonic()
            self._remember(addr, now)
            for m in good:
                m._addr = addr
            ep.peer = addr
        return good

    def _remember(self, addr, now: float) -> None:
        peers = self.peers
        peers.pop(addr, None)
        peers[addr] = now
        if len(peers) > MAX_PEERS:
            del peers[next(iter(peers))]

    def live_peers(self, now: float) -> list:
        out = [a for a, t in self.peers.items() if now - t <= PEER_TTL_S]
        return out


class Sender:
    """Endpoint.send_hook for a UDP link: fan-out to the peers (multi-peer links) and/or the
    impairment. Returns like send_bytes (True if at least one copy went)."""

    def __init__(self, ep, guard: Guard | None, impair=None):
        self.ep, self.guard, self.impair = ep, guard, impair

    def __call__(self, buf: bytes, sim_ns: int) -> bool:
        ep = self.ep
        if self.guard is not None and self.guard.multi:
            targets = [ep.reply_to] if ep.reply_to is not None else \
                (self.guard.live_peers(time.monotonic()) or [ep.peer])
        else:
            targets = [ep.peer]
        sent = 0
        for a in targets:
            if self.impair is not None:
                sent = max(sent, self.impair.send(ep.sock, buf, a))
                continue
            try:
                ep.sock.sendto(buf, a)
                sent = max(sent, 1)
            except OSError:
                ep.send_errors += 1
        for _ in range(sent):
            ep.tap.frame(ep.link, 0, sim_ns, buf)
        return sent > 0


def install(ep, guard: Guard | None = None, key: bytes | None = None, impair=None) -> None:
    """Put ``guard`` (receive policy), signing with ``key`` (every frame sent is signed, link id
    = the endpoint's link number) and ``impair`` (send impairment, UDP only) on ``ep``."""
    ep.guard = guard
    if key is not None:
        signing.enable(ep.mav, key, ep.link)
    ep.impair = impair
    if not ep.stream and ((guard is not None and guard.multi) or impair is not None):
        ep.send_hook = Sender(ep, guard, impair)
    else:
        ep.send_hook = None
