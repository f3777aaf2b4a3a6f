"""The vehicle's commands (MAVLink command protocol): one handler per MAV_CMD, in a table.

Each :class:`Command` names the parameters it reads (``used``, 0-based). A parameter not in
``used`` is ignored whatever it holds: MAVSDK, for one, fills unused parameters with NaN, as the
protocol allows, and PX4 accepts that. A used one that is not finite is refused (DENIED, with a
STATUSTEXT saying which) before the handler runs; the handler checks the rest of its meaning.
A handler returns an :class:`Outcome`; ``after`` (if any) runs once the COMMAND_ACK is out, for
commands that answer with a message (REQUEST_MESSAGE, ...).

:class:`CommandServer` is the protocol around the table: COMMAND_LONG and COMMAND_INT alike,
COMMAND_ACK to the sender, STATUSTEXTs raised by the handler after the ACK, and a command
re-sent with ``confirmation`` > 0 (its ACK was lost) ACKed again with the first result but not
run twice. A retransmission is the same command (source, id, all seven parameters) as the last
one run, with nothing else from that source in between: a PARAM_SET or another command from it
ends the window, so an identical command sent afresh after a parameter write (the run driver's
"continue" after setting the next SIM_PAUSE_AT, its first copy lost) is run, not mistaken for
a copy of the previous one.
"""
from __future__ import annotations

import math
import struct
from typing import Callable, NamedTuple

from pymavlink.dialects.v20 import common as mavlink

from ..core.faults import FaultValueError, parse_inject_failure
from ..core.wire import f32_decimal

M = mavlink
A, D, U = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED
_KEY = struct.Struct("<7d")


class Outcome(NamedTuple):
    result: int
    text: str = ""                       # STATUSTEXT to the sender (INFO if accepted, else ERROR)
    after: Callable | None = None        # () -> None, after the ACK


class Command(NamedTuple):
    name: str
    used: tuple[int, ...]                # parameters read (0 = param1); the rest are ignored
    run: Callable                        # (node, params[7], endpoint) -> Outcome


# -- handlers -------------------------------------------------------------------------------
def inject_failure(node, p, ep) -> Outcome:
    """param1 unit, param2 type, param3 motor, param4 loss (SLOW only): core.faults."""
    try:
        f = parse_inject_failure(p[0], p[1], p[2], p[3], f32_decimal)
        node.set_fault(f.motor, f.loss, f"INJECT_FAILURE {f.kind}")
    except FaultValueError as e:
        return Outcome(D, f"INJECT_FAILURE denied: {e}")
    return Outcome(A)


def pause_continue(node, p, ep) -> Outcome:
    if p[0] == 0:
        node.pause()
        return Outcome(A)
    if p[0] == 1:
        node.resume()
        return Outcome(A)
    return Outcome(D, f"DO_PAUSE_CONTINUE denied: param1 must be 0 or 1, got {p[0]!r}")


def request_message(node, p, ep) -> Outcome:
    mid = p[0]
    if mid != int(mid) or not node.can_send(int(mid)):
        return Outcome(D, f"REQUEST_MESSAGE denied: message {mid!r} not available")
    return Outcome(A, after=lambda: node.send_message(int(mid), [ep]))


def autopilot_capabilities(node, p, ep) -> Outcome:
    return Outcome(A, after=lambda: node.send_message(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, [ep]))


def get_home_position(node, p, ep) -> Outcome:   # MAVProxy asks every 2 s until it has one
    return Outcome(A, after=lambda: node.send_message(M.MAVLINK_MSG_ID_HOME_POSITION, [ep]))


def set_message_interval(node, p, ep) -> Outcome:
    """param1 message id, param2 interval in µs: 0 the default, -1 off (MAVLink's rule)."""
    mid, us = p[0], p[1]
    if mid != int(mid) or not node.telemetry.streamed(int(mid)):
        return Outcome(D, f"SET_MESSAGE_INTERVAL denied: message {mid!r} not streamed")
    if us < 0 and us != -1:
        return Outcome(D, f"SET_MESSAGE_INTERVAL denied: interval {us!r} us (> 0, 0 default, "
                          "-1 off)")
    node.telemetry.set_interval(int(mid), us)
    return Outcome(A)


def get_message_interval(node, p, ep) -> Outcome:
    """param1 message id -> MESSAGE_INTERVAL (µs; -1 off), as PX4 answers it."""
    mid = p[0]
    if mid != int(mid) or not node.telemetry.streamed(int(mid)):
        return Outcome(D, f"GET_MESSAGE_INTERVAL denied: message {mid!r} not streamed")
    msg = M.MAVLink_message_interval_message(int(mid), int(node.telemetry.interval_us(int(mid))))
    return Outcome(A, after=lambda: ep.send(msg, node.sim_ns))


def arm_disarm(node, p, ep) -> Outcome:
    if p[0] == 1:
        return Outcome(A)
    if p[0] == 0:
        return Outcome(D, "disarm denied: the simulated vehicle is always armed")
    return Outcome(D, f"ARM_DISARM denied: param1 must be 0 or 1, got {p[0]!r}")


COMMANDS: dict[int, Command] = {
    M.MAV_CMD_INJECT_FAILURE: Command("INJECT_FAILURE", (0, 1, 2), inject_failure),
    M.MAV_CMD_DO_PAUSE_CONTINUE: Command("DO_PAUSE_CONTINUE", (0,), pause_continue),
    M.MAV_CMD_REQUEST_MESSAGE: Command("REQUEST_MESSAGE", (0,), request_message),
    M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: Command("REQUEST_AUTOPILOT_CAPABILITIES", (),
                                                      autopilot_capabilities),
    M.MAV_CMD_GET_HOME_POSITION: Command("GET_HOME_POSITION", (), get_home_position),
    M.MAV_CMD_SET_MESSAGE_INTERVAL: Command("SET_MESSAGE_INTERVAL", (0, 1),
                                            set_message_interval),
    M.MAV_CMD_GET_MESSAGE_INTERVAL: Command("GET_MESSAGE_INTERVAL", (0,), get_message_interval),
    M.MAV_CMD_COMPONENT_ARM_DISARM: Command("COMPONENT_ARM_DISARM", (0,), arm_disarm),
}


def command_params(m) -> tuple[float, ...]:
    """param1..param7 of a COMMAND_LONG or COMMAND_INT (x, y, z as params 5..7)."""
    if m.get_type() == "COMMAND_INT":
        return (m.param1, m.param2, m.param3, m.param4, float(m.x), float(m.y), m.z)
    return (m.param1, m.param2, m.param3, m.param4, m.param5, m.param6, m.param7)


class CommandServer:
    def __init__(self, table: dict[int, Command] = COMMANDS):
        self.table = table
        self.last: tuple | None = None   # (key, result) of the last command run
        self.runs = 0                    # commands run (a confirmed re-send is not)
        self.reacks = 0                  # re-sends answered with the first ACK

    def forget(self, src: tuple[int, int]) -> None:
        """Something else came from ``src`` (a PARAM_SET): its next command is a new one."""
        if self.last is not None and self.last[0][:2] == src:
            self.last = None

    def outcome(self, node, cmd: int, p, ep) -> Outcome:
        c = self.table.get(cmd)
        if c is None:
            return Outcome(U, f"command {cmd} unsupported")
        for i in c.used:
            if not math.isfinite(p[i]):
                return Outcome(D, f"{c.name} denied: param{i + 1} must be finite, got {p[i]!r}")
        return c.run(node, p, ep)

    def handle(self, node, ep, m) -> None:
        cmd = m.command
        p = command_params(m)
        src = (m.get_srcSystem(), m.get_srcComponent())
        key = (*src, cmd, _KEY.pack(*p))   # bytes: a NaN parameter compares equal to itself
        if getattr(m, "confirmation", 0) > 0 and self.last is not None and self.last[0] == key:
            # a retransmission of the command just run (its ACK was lost): ACK again only
            self.reacks += 1
            ep.send(M.MAVLink_command_ack_message(cmd, self.last[1], 0, 0, *src), node.sim_ns)
            return
        faults_before = node.plant.faults.snapshot()
        with node.deferred_statustext():
            try:
                out = self.outcome(node, cmd, p, ep)
            except Exception as e:   # never crash on a command
                node.handler_errors += 1
                out = Outcome(M.MAV_RESULT_FAILED, f"command {cmd} failed: {e}")
            self.runs += 1
            self.last = (key, out.result)
            if out.result != A:
                node.refusals += 1
            ep.send(M.MAVLink_command_ack_message(cmd, out.result, 0, 0, *src), node.sim_ns)
            if out.text:
                node.statustext(M.MAV_SEVERITY_INFO if out.result == A else M.MAV_SEVERITY_ERROR,
                                out.text, [ep], now=True)
        # A fault set by command changes SIM_MOTn_LOSS: announce it (as PX4 and ArduPilot
        # announce a changed parameter), or a ground station's parameter list goes stale.
        for i, (a, b) in enumerate(zip(faults_before, node.plant.faults.snapshot())):
            if a != b:
                node.announce_param(f"SIM_MOT{i + 1}_LOSS")
        if out.result == A and out.after is not None:
            out.after()
