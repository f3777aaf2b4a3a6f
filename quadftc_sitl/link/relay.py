"""What passes between the controller and the ground stations through the vehicle.

The controller talks only on the sim link. What it says that a ground station should see
(STATUSTEXT, its counters as NAMED_VALUE_INT, the ATTITUDE_TARGET it flies to, its gain
parameters) is passed on here, and what a ground station sends it (SET_ATTITUDE_TARGET,
PARAM_SET of a gain) is passed to it.
"""
from __future__ import annotations

import time

from pymavlink.dialects.v20 import common as mavlink

from .transport import param_name

M = mavlink
REAL32 = M.MAV_PARAM_TYPE_REAL32


class ControllerRelay:
    def __init__(self, node):
        self.node = node
        self.seen = False                       # a HEARTBEAT from a controller has come
        self.last_attitude_target: bytes | None = None
        self.params: dict[int, tuple[str, float]] = {}
        self.count: int | None = None
        self.name_index: dict[str, int] = {}
        self.requested = 0.0

    # -- the controller's gains in the vehicle's list ------------------------------------
    def complete(self) -> bool:
        return self.count is not None and len(self.params) == self.count

    def forget(self) -> None:
        """A controller reconnected (maybe another law): learn its gains again."""
        self.params.clear()
        self.name_index.clear()
        self.count = None
        self.requested = 0.0

    def handle(self, m) -> None:
        n = self.node
        t = m.get_type()
        if t == "HEARTBEAT":
            if not self.seen:
                self.seen = True
                n.statustext(M.MAV_SEVERITY_INFO, "controller connected")
            if not self.complete() and time.monotonic() - self.requested > 1.0:
                self.requested = time.monotonic()
                n.sim.send(M.MAVLink_param_request_list_message(n.sysid, n.compid), n.sim_ns)
        elif t == "PARAM_VALUE":
            name = param_name(m)
            was_complete = self.complete()
            if self.count is None or m.param_count != self.count:
                if self.count is not None and was_complete:
                    self.params.clear()
                self.count = m.param_count
            if 0 <= m.param_index < m.param_count:
                self.params[m.param_index] = (name, float(m.param_value))
                self.name_index[name] = m.param_index
            if was_complete and name in self.name_index:
                # an answer to a relayed PARAM_SET: every ground station learns the value
                n.send_param(n.params.count() + self.name_index[name], n.gcs)
            elif self.complete() and not was_complete:
                n.log(f"controller has {self.count} gain parameters")
        elif t == "STATUSTEXT":
            buf = bytes(m.get_msgbuf())
            for ep in n.gcs:
                ep.send_bytes(buf, n.sim_ns)
        elif t == "ATTITUDE_TARGET":
            self.last_attitude_target = bytes(m.get_msgbuf())
        elif t == "NAMED_VALUE_INT":   # the controller's counters (c_*): on to the GCS stream
            buf = bytes(m.get_msgbuf())
            for ep in n.gcs:
                if ep.telemetry:
                    ep.send_bytes(buf, n.sim_ns)
        elif t == "HIL_ACTUATOR_CONTROLS":
            n.stale += 1

    def gain(self, i: int) -> tuple[str, float] | None:
        if self.complete() and 0 <= i < self.count:
            return self.params[i]
        return None

    def gain_index(self, name: str) -> int | None:
        return self.name_index.get(name) if self.complete() else None

    def gain_count(self) -> int:
        return self.count if self.complete() else 0

    def set_gain(self, name: str, value: float) -> None:
        # The controller owns its gains: relay, it answers PARAM_VALUE (new or old value).
        n = self.node
        n.sim.send(M.MAVLink_param_set_message(n.sysid, n.compid, name.encode(), value, REAL32),
                   n.sim_ns)

    def to_controller(self, m) -> None:
        """A ground station's message for the controller, routed unchanged (raw bytes, the
        sender's ids); the controller checks it."""
        self.node.sim.send_bytes(bytes(m.get_msgbuf()), self.node.sim_ns)
