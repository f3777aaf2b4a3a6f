"""The vehicle's simulator link to the controller (PX4's simulator convention over UDP).

Each step the truth state goes out as HIL_STATE_QUATERNION (``time_usec`` = simulated time,
``sim.vehicle_observation``) and the answer comes back as HIL_ACTUATOR_CONTROLS echoing
that ``time_usec``. The link has one peer (the controller; ``guard.py``'s takeover rule), is
signed with a key, may be impaired for tests, and carries the vehicle's HEARTBEAT to the
controller every 0.2 s (its sign of life from us, paused or not: it waits after 0.5 s).
"""
from __future__ import annotations

import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ..core import plant as core_plant
from ..core import wire
from ..core.jit import entry
from ..sim import vehicle_observation
from ..core.wire import HilState
from . import guard as link_guard
from . import signing
from .fastmav import FAST
from .impair import Impairment
from .transport import FLUSH_BYTES, TX, Endpoint, Tap

M = mavlink
HIL_ACTUATOR_CONTROLS = M.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
HIL_STATE_QUATERNION = M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
HEARTBEAT_S = 0.2


class SimLink:
    def __init__(self, url: str, tap: Tap, sysid: int, compid: int, key: bytes | None,
                 impair: dict | None, takeover_s: float):
        self.ep = Endpoint(url, "sim", tap, sysid, compid)
        self.key = key
        link_guard.install(self.ep, link_guard.Guard(
            signing.Verifier(key) if key is not None else None, require_all=True,
            takeover_s=takeover_s), key, Impairment(impair, 1) if impair else None)
        self.next_heartbeat = 0.0
        self.fast: HalfSteps | None = None

    def go_fast(self, plant) -> None:
        """Fly lockstep's per-step frames through :class:`HalfSteps` (one compiled call each
        way) where they are plain: no key (signing needs HMAC: pymavlink's), no impairment,
        a tap that takes frames in its block."""
        if FAST and self.key is None and self.ep.impair is None and self.ep.tap.fast:
            self.fast = HalfSteps(self.ep, plant)

    @property
    def url(self) -> str:
        return self.ep.url

    @property
    def connected(self) -> bool:
        return self.ep.peer is not None

    def frame_due(self, step_index: int) -> bool:
        return True   # a state every step

    def send_state(self, plant) -> HilState | None:
        """The state before step k, as HIL_STATE_QUATERNION carries it; sent, and returned
        (``resend`` sends it again; None: the fast path's frame, kept in its buffer)."""
        if self.fast is not None and self.fast.send_state(plant):
            return None
        hil = vehicle_observation(plant)
        self.ep.send_fields(HIL_STATE_QUATERNION, hil.fields(), hil.time_usec * 1000)
        return hil

    @staticmethod
    def answers(m, awaited_us: int) -> bool:
        return m.time_usec == awaited_us

    def handle(self, m, node) -> bool:
        return False   # nothing of the controller's is the link's own business

    def resend(self, hil: HilState | None) -> None:
        if hil is None:
            self.fast.resend()
            return
        self.ep.send_fields(HIL_STATE_QUATERNION, hil.fields(), hil.time_usec * 1000)

    def heartbeat(self, now: float, msg, sim_ns: int) -> None:
        if now >= self.next_heartbeat and self.ep.peer is not None:
            self.next_heartbeat = now + HEARTBEAT_S
            self.ep.send(msg, sim_ns)

    def silent_s(self, now: float) -> float | None:
        """Wall time since the controller's last frame, or None before it has a peer."""
        g = self.ep.guard
        if g is None or self.ep.peer is None:
            return None
        return now - g.peer_rx

    def close(self) -> None:
        self.ep.close()


class HalfSteps:
    """The vehicle's lockstep frames in one compiled call each way (core/plant.py
    ``vehicle_state_frame``, ``vehicle_controls_frame``), on buffers made once, with
    ``sendto``/``recvfrom_into``: the state out (encoded, framed, counted and recorded in the
    tap's block), and the answer in (checked, decoded, flown). A datagram the compiled call
    does not take (another message, a late answer, a new peer on trial, a frame it cannot
    read) goes through :meth:`Endpoint.datagram` as before, so the guard, the relay and the
    counters see it exactly as they did."""

    def __init__(self, ep: Endpoint, plant) -> None:
        self.ep = ep
        self.tx = np.zeros(wire.MAV_MAX_FRAME, np.uint8)
        self.txv = memoryview(self.tx)
        self.rx = np.zeros(65536, np.uint8)   # a datagram of any size: what recvfrom takes
        self.rxv = memoryview(self.rx)
        self.f, self.i = np.zeros(7), np.zeros(wire.N_INTS, np.int64)
        self.pay, self.h = np.zeros(256, np.uint8), np.zeros(wire.N_HDR, np.int64)
        self.controls, self.u = np.zeros(wire.N_CONTROLS), np.zeros(4)
        self.n = 0
        self.ns = 0
        tap = ep.tap
        # entry points for these types (core/jit.py), loaded now rather than on the first step
        self._state = entry(core_plant.vehicle_state_frame, plant.const, plant.arrays, 0, 0, 0, 0,
                            self.f, self.i, self.pay, self.tx, tap.block, tap.st, True, 0, 0, 0)
        self._controls = entry(core_plant.vehicle_controls_frame, plant.const, plant.arrays, 0,
                               self.rx, 0, 0, self.pay, self.h, self.controls, self.u,
                               tap.block, tap.st, True, 0, 0, 0)

    def send_state(self, plant) -> bool:
        """The state before step k out; False (nothing sent) if there is no peer yet or the
        state is not finite: the caller's path then does as it always did."""
        ep = self.ep
        if ep.peer is None:
            return False
        tap, mav = ep.tap, ep.mav
        tu = plant.time_usec
        ns = tu * 1000
        st = tap.st
        pos = int(st[wire.T_POS])
        n = self._state(plant.const, plant.arrays, tu, mav.seq, mav.srcSystem, mav.srcComponent,
                        self.f, self.i, self.pay, self.tx, tap.block, st, tap.keep, ep.link,
                        ns, time.time_ns())
        if not n:
            return False
        mav.seq = (mav.seq + 1) & 255
        self.n, self.ns = n, ns
        try:
            ep.sock.sendto(self.txv[:n], ep.peer)
        except OSError:   # not sent: not recorded either (Endpoint.send_bytes)
            ep.send_errors += 1
            tap.cut(pos, int(st[wire.T_POS]), ep.link, TX)
        return True

    def resend(self) -> None:
        self.ep.send_bytes(self.tx[:self.n].tobytes(), self.ns)

    def receive(self, plant, awaited_us: int, sim_ns: int):
        """Read datagrams until one is the answer to ``awaited_us`` (flown: True) or one is not
        for the compiled path (its messages, a list, from Endpoint.datagram); [] if nothing
        (more) is there; at most 64 a call, as Endpoint.recv (housekeeping runs between)."""
        ep = self.ep
        tap = ep.tap
        rx = self.rx
        for _ in range(64):
            try:
                n, addr = ep.sock.recvfrom_into(rx)
            except (BlockingIOError, InterruptedError):
                return []
            except OSError:
                return []
            if not ep.screen(self.rxv[:n], addr, sim_ns):
                continue
            if ep.guard is None or ep.guard.settled:
                code = self._controls(plant.const, plant.arrays, plant.step_index, rx, n,
                                      awaited_us, self.pay, self.h, self.controls, self.u,
                                      tap.block, tap.st, tap.keep, ep.link, sim_ns,
                                      time.time_ns())
                if code != core_plant.V_OTHER:
                    if code == core_plant.V_REFUSED:
                        plant.rejected_commands += 1
                    plant.step_index += 1
                    if tap.st[wire.T_POS] >= FLUSH_BYTES:
                        tap.flush()
                    return True
            return ep.datagram(rx[:n].tobytes(), addr, sim_ns, [])
        return []
