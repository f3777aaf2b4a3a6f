"""``quadftc vehicle``: the simulated quadcopter as a MAVLink system (sysid 1, compid 1).

Owns the plant (``core.sim.build_plant``: vehicle file, inertia mismatch, disturbance, initial
state; *not* the scenario's fault schedule), the fault model and two kinds of links:

* the sim link to the controller process (PX4's simulator convention): each step the truth state
  goes out as HIL_STATE_QUATERNION (time_usec = simulated time), the answer comes back as
  HIL_ACTUATOR_CONTROLS echoing that time_usec;
* ground-station links (``--gcs``, default ``udpout:127.0.0.1:14550``, and ``--cmd``, a second
  one without the telemetry stream, which ``quadftc run`` drives): HEARTBEAT and telemetry,
  the parameter protocol (SIM_* here, the controller's gains relayed), commands
  (MAV_CMD_INJECT_FAILURE, DO_PAUSE_CONTINUE, REQUEST_MESSAGE, ...), STATUSTEXT.

See ``link/__init__.py`` for the message and port tables and the design decisions.
"""
from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink

from ..core.faults import FaultValueError, check_fault
from ..sim import build_plant, vehicle_observation, vehicle_step
from ..core.wire import HOME_ALT_M, HOME_LAT_DEG, HOME_LON_DEG, euler_to_quaternion
from ..scenario import load_scenario, resolve_scenario
from .transport import (K_HELLO, Endpoint, ParentWatch, Tap, param_name,
                        statustext_messages, tap_from_fd)
from . import guard as link_guard
from .node import NodeBase
from . import signing
from .impair import Impairment
from .options import (OptionError, add_vehicle_link_args, impair_from_args, key_from_args,
                      timeout_s)

M = mavlink
SYSID, COMPID = 1, 1
HIL_ACTUATOR_CONTROLS = M.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
HIL_STATE_QUATERNION = M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
REAL32 = M.MAV_PARAM_TYPE_REAL32
BASE_MODE = M.MAV_MODE_FLAG_SAFETY_ARMED | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
CUSTOM_FLYING, CUSTOM_PAUSED = 0, 1
CAPABILITIES = (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET)
FAILURE_TYPES = {M.FAILURE_TYPE_OK: "OK", M.FAILURE_TYPE_OFF: "OFF", M.FAILURE_TYPE_SLOW: "SLOW"}

# Streamed telemetry, wall-clock intervals in seconds (MAV_CMD_SET_MESSAGE_INTERVAL changes them).
DEFAULT_INTERVALS = {
    M.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    M.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    M.MAVLINK_MSG_ID_ATTITUDE: 0.04,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 0.04,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.1,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.2,
    M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 0.1,
    M.MAVLINK_MSG_ID_ATTITUDE_TARGET: 0.1,      # relayed from the controller
    M.MAVLINK_MSG_ID_NAMED_VALUE_INT: 1.0,      # link counters: late, refused, resends, stale
}
HK_INTERVAL_S = 0.005


def _package_version() -> str:
    try:
        from importlib.metadata import version
        return version("quadftc-sitl")
    except Exception:
        return "0.1.0"


@dataclass
class SimParam:
    name: str
    lo: float
    hi: float
    doc: str
    readonly: bool = False


SIM_PARAMS = (
    SimParam("SIM_MOT1_LOSS", 0.0, 1.0, "loss of effectiveness of motor 1 (0 healthy, 1 off)"),
    SimParam("SIM_MOT2_LOSS", 0.0, 1.0, "loss of effectiveness of motor 2"),
    SimParam("SIM_MOT3_LOSS", 0.0, 1.0, "loss of effectiveness of motor 3"),
    SimParam("SIM_MOT4_LOSS", 0.0, 1.0, "loss of effectiveness of motor 4"),
    SimParam("SIM_LOCKSTEP", 0.0, 1.0, "1 lockstep (deterministic), 0 real time"),
    SimParam("SIM_SPEED", 0.01, 1000.0, "real-time factor in real-time mode"),
    SimParam("SIM_PAUSE_AT", -1.0, 1e7, "pause before the step starting at this sim time "
             "(s, rounded to the step); < 0 off"),
    SimParam("SIM_TIMEOUT_MS", 1.0, 60000.0, "lockstep: re-send the state after this (wall ms)"),
    SimParam("SIM_TIME", 0.0, math.inf, "simulated time (s), read only", readonly=True),
    SimParam("SIM_DT", 0.0, math.inf, "step (s), read only", readonly=True),
)
SIM_INDEX = {p.name: i for i, p in enumerate(SIM_PARAMS)}


def f32_decimal(v: float) -> float:
    """The shortest decimal that a float32 ``v`` is the rounding of (0.2f -> 0.2).

    MAVLink carries command and parameter values as float32, so a loss of 0.2 arrives as
    0.20000000298. Reading it back as the decimal a person (or a scenario file) wrote keeps a
    fault injected over MAVLink identical to the scenario's float64 value, hence a flight over
    UDP identical to ``core.sim.simulate``."""
    import struct
    f = struct.Struct("<f")
    if not math.isfinite(v):
        return v
    want = f.pack(v)
    for p in range(1, 10):
        d = float(f"{v:.{p}g}")
        if f.pack(d) == want:
            return d
    return v


class VehicleNode(NodeBase):
    def __init__(self, scenario, sim_url: str, gcs_urls: list[tuple[str, str, bool]],
                 tap: Tap, lockstep: bool = True, speed: float = 1.0, start_paused: bool = False,
                 pause_at: float = -1.0, timeout_ms: float = 50.0, quiet: bool = False,
                 spin_us: float = 0.0):
        self.scenario = scenario
        self.plant = build_plant(scenario)
        self.dt = scenario.dt_s
        self.tap = tap
        self.quiet = quiet
        self.sim = Endpoint(sim_url, "sim", tap, SYSID, COMPID)
        self.spin_s = max(0.0, spin_us) * 1e-6   # lockstep only (real time waits for deadlines)
        self.gcs = [Endpoint(u, link, tap, SYSID, COMPID, telemetry=tel)
                    for u, link, tel in gcs_urls]
        self.lockstep = lockstep
        self.speed = float(speed)
        self.timeout_s = timeout_ms / 1000.0
        self.paused = start_paused
        self.pause_at = float(pause_at)
        self.pause_step = self._pause_step(self.pause_at)
        self.stop = False
        self.watch = ParentWatch()
        # controller link
        self.ctl_seen = False
        self.ctl_params: dict[int, tuple[str, float]] = {}
        self.ctl_count: int | None = None
        self.ctl_name_index: dict[str, int] = {}
        self.ctl_params_requested = 0.0
        self.ctl_law = ""
        self.last_attitude_target: bytes | None = None
        # counters
        self.resends = 0
        self.stale = 0
        self.late = 0
        self.overruns = 0
        self.handler_errors = 0
        self.steps_lockstep = 0
        self.last_command = None
        self._deferred: list | None = None
        # telemetry schedule
        self.intervals = dict(DEFAULT_INTERVALS)
        self.next_send = {k: 0.0 for k in self.intervals}
        self.next_hk = 0.0
        self.next_parent_check = 0.0
        self.next_pause_notice = 0.0
        self.rt_base: tuple[float, int] | None = None
        self.rtf_mark = (time.monotonic(), 0)
        self.rtf = 0.0
        self.boot_wall = time.monotonic()
        self.last_faults = self.plant.faults.snapshot()
        self._record_faults()
        self.setup_links()

    # -- helpers --------------------------------------------------------------------------
    def _pause_step(self, t: float) -> int | None:
        if not math.isfinite(t) or t < 0:
            return None
        return int(round(t / self.dt))

    @property
    def sim_ns(self) -> int:
        return self.plant.time_usec * 1000

    def _log(self, text: str) -> None:
        if not self.quiet:
            print(f"vehicle: {text}", file=sys.stderr, flush=True)

    def statustext(self, severity: int, text: str, eps=None) -> None:
        if self._deferred is not None:   # inside a command: said after its COMMAND_ACK
            self._deferred.append((severity, text, eps))
            return
        for ep in (self.gcs if eps is None else eps):
            for m in statustext_messages(severity, text):
                ep.send(m, self.sim_ns)
        self._log(text)

    def _broadcast(self, msg, telemetry_only: bool = False) -> None:
        ns = self.sim_ns
        for ep in self.gcs:
            if ep.telemetry or not telemetry_only:
                ep.send(msg, ns)

    def _record_faults(self) -> None:
        self.tap.json("/vehicle/faults", {"t_s": self.plant.t, "step": self.plant.step_index,
                                          "loss": list(self.plant.faults.loss)}, self.sim_ns)

    # -- faults ---------------------------------------------------------------------------
    def set_fault(self, motor: int, loss: float, how: str) -> None:
        """Validate (``check_fault``) and apply; raises FaultValueError and changes nothing."""
        self.plant.faults.set(motor, loss)
        now = self.plant.faults.snapshot()
        if now != self.last_faults:
            for i, (a, b) in enumerate(zip(self.last_faults, now)):
                if a != b:
                    if b == 0:
                        txt = f"Fault cleared: motor {i + 1} at t={self.plant.t:.3f}s ({how})"
                        sev = M.MAV_SEVERITY_NOTICE
                    else:
                        txt = (f"Fault: motor {i + 1} loss {b * 100:g}% at "
                               f"t={self.plant.t:.3f}s ({how})")
                        sev = M.MAV_SEVERITY_WARNING
                    self.statustext(sev, txt)
            self.last_faults = now
            self._record_faults()

    # -- parameters -----------------------------------------------------------------------
    def _ctl_complete(self) -> bool:
        return self.ctl_count is not None and len(self.ctl_params) == self.ctl_count

    def param_count(self) -> int:
        return len(SIM_PARAMS) + (self.ctl_count if self._ctl_complete() else 0)

    def sim_param_value(self, i: int) -> float:
        p = SIM_PARAMS[i]
        n = p.name
        if n.startswith("SIM_MOT"):
            return self.plant.faults.loss[int(n[7]) - 1]
        return {"SIM_LOCKSTEP": 1.0 if self.lockstep else 0.0, "SIM_SPEED": self.speed,
                "SIM_PAUSE_AT": self.pause_at, "SIM_TIMEOUT_MS": self.timeout_s * 1000.0,
                "SIM_TIME": self.plant.t, "SIM_DT": self.dt}[n]

    def param_by_index(self, i: int) -> tuple[str, float] | None:
        if 0 <= i < len(SIM_PARAMS):
            return SIM_PARAMS[i].name, self.sim_param_value(i)
        j = i - len(SIM_PARAMS)
        if self._ctl_complete() and 0 <= j < self.ctl_count:
            return self.ctl_params[j]
        return None

    def param_index(self, name: str) -> int | None:
        if name in SIM_INDEX:
            return SIM_INDEX[name]
        if self._ctl_complete() and name in self.ctl_name_index:
            return len(SIM_PARAMS) + self.ctl_name_index[name]
        return None

    def send_param(self, i: int, eps) -> None:
        p = self.param_by_index(i)
        if p is None:
            return
        msg = M.MAVLink_param_value_message(p[0].encode(), p[1], REAL32, self.param_count(), i)
        for ep in eps:
            ep.send(msg, self.sim_ns)

    def set_sim_param(self, name: str, value: float, ep) -> None:
        i = SIM_INDEX[name]
        p = SIM_PARAMS[i]
        why = None
        if p.readonly:
            why = "is read only"
        elif not math.isfinite(value) or not p.lo <= value <= p.hi:
            why = f"must be in [{p.lo:g}, {p.hi:g}], got {value!r}"
        else:
            try:
                self._apply_sim_param(name, value)
            except (FaultValueError, ValueError) as e:
                why = str(e)
        if why:
            self.refusals += 1
            self.statustext(M.MAV_SEVERITY_ERROR, f"{name} not set: {why}", [ep])
        self.send_param(i, self.gcs)

    def _apply_sim_param(self, name: str, v: float) -> None:
        if name.startswith("SIM_MOT"):
            self.set_fault(int(name[7]), f32_decimal(v), name)
        elif name == "SIM_LOCKSTEP":
            if v not in (0.0, 1.0):
                raise ValueError("must be 0 or 1")
            self.lockstep = v == 1.0
            self.rt_base = None
        elif name == "SIM_SPEED":
            self.speed = v
            self.rt_base = None
        elif name == "SIM_PAUSE_AT":
            self.pause_at = v
            self.pause_step = self._pause_step(v)
        elif name == "SIM_TIMEOUT_MS":
            self.timeout_s = v / 1000.0

    # -- ground-station messages ----------------------------------------------------------
    @staticmethod
    def _for_us(m, comp_field="target_component") -> bool:
        ts = getattr(m, "target_system", 0)
        tc = getattr(m, comp_field, 0)
        return ts in (0, SYSID) and tc in (0, COMPID)

    def handle_gcs(self, ep, m) -> None:
        t = m.get_type()
        if t == "PARAM_REQUEST_LIST":
            if self._for_us(m):
                for i in range(self.param_count()):
                    self.send_param(i, [ep])
        elif t == "PARAM_REQUEST_READ":
            if self._for_us(m):
                i = m.param_index if m.param_index >= 0 else self.param_index(param_name(m))
                if i is not None:
                    self.send_param(i, [ep])
        elif t == "PARAM_SET":
            if self._for_us(m):
                self.handle_param_set(ep, m)
        elif t in ("COMMAND_LONG", "COMMAND_INT"):
            if self._for_us(m):
                self.handle_command(ep, m)
        elif t == "SET_ATTITUDE_TARGET":
            if self._for_us(m):
                # Routed unchanged (raw bytes, the sender's ids) to the controller, which checks it.
                self.sim.send_bytes(bytes(m.get_msgbuf()), self.sim_ns)
        elif t == "MISSION_REQUEST_LIST":
            if self._for_us(m):
                ep.send(M.MAVLink_mission_count_message(m.get_srcSystem(), m.get_srcComponent(),
                                                        0, m.mission_type), self.sim_ns)

    def handle_param_set(self, ep, m) -> None:
        name = param_name(m)
        value = float(m.param_value)
        if name in SIM_INDEX:
            self.set_sim_param(name, value, ep)
        elif self._ctl_complete() and name in self.ctl_name_index:
            # The controller owns its gains: relay, it answers PARAM_VALUE (new or old value).
            self.sim.send(M.MAVLink_param_set_message(SYSID, COMPID, name.encode(), value,
                                                      REAL32), self.sim_ns)
        else:
            self.refusals += 1
            self.statustext(M.MAV_SEVERITY_ERROR, f"PARAM_SET: unknown parameter {name!r}", [ep])

    def handle_command(self, ep, m) -> None:
        cmd = m.command
        params = (m.param1, m.param2, m.param3, m.param4)
        key = (m.get_srcSystem(), m.get_srcComponent(), cmd, params)
        if getattr(m, "confirmation", 0) > 0 and self.last_command is not None \
                and self.last_command[0] == key:
            # a retransmission of the command just executed (its ACK was lost): ACK again only
            ep.send(M.MAVLink_command_ack_message(cmd, self.last_command[1], 0, 0,
                                                  m.get_srcSystem(), m.get_srcComponent()),
                    self.sim_ns)
            return
        self._deferred = []
        faults_before = self.plant.faults.snapshot()
        try:
            result, text = self.run_command(cmd, params, ep)
        except Exception as e:   # never crash on a command
            self.handler_errors += 1
            result, text = M.MAV_RESULT_FAILED, f"command {cmd} failed: {e}"
        deferred, self._deferred = self._deferred, None
        self.last_command = (key, result)
        if result != M.MAV_RESULT_ACCEPTED:
            self.refusals += 1
        ep.send(M.MAVLink_command_ack_message(cmd, result, 0, 0, m.get_srcSystem(),
                                              m.get_srcComponent()), self.sim_ns)
        if text:
            sev = M.MAV_SEVERITY_INFO if result == M.MAV_RESULT_ACCEPTED else M.MAV_SEVERITY_ERROR
            self.statustext(sev, text, [ep])
        for sev, txt, eps in deferred:
            self.statustext(sev, txt, eps)
        # A fault set by command changes SIM_MOTn_LOSS: announce it (as PX4 and ArduPilot
        # announce a changed parameter), or a ground station's parameter list goes stale.
        for i, (a, b) in enumerate(zip(faults_before, self.plant.faults.snapshot())):
            if a != b:
                self.send_param(SIM_INDEX[f"SIM_MOT{i + 1}_LOSS"], self.gcs)
        if result == M.MAV_RESULT_ACCEPTED:
            self._after_ack(cmd, params, ep)

    def run_command(self, cmd: int, p, ep) -> tuple[int, str]:
        A, D, U = M.MAV_RESULT_ACCEPTED, M.MAV_RESULT_DENIED, M.MAV_RESULT_UNSUPPORTED
        if cmd == M.MAV_CMD_INJECT_FAILURE:
            unit, ftype, motor, loss = p
            if not all(math.isfinite(x) for x in p):
                return D, f"INJECT_FAILURE denied: non-finite parameter {tuple(p)}"
            if unit != M.FAILURE_UNIT_SYSTEM_MOTOR:
                return D, (f"INJECT_FAILURE denied: unit {unit:g} unsupported "
                           "(only 101 = FAILURE_UNIT_SYSTEM_MOTOR)")
            if ftype not in FAILURE_TYPES:
                return D, (f"INJECT_FAILURE denied: failure type {ftype:g} unsupported "
                           "(0 OK, 1 OFF, 5 SLOW with param4 = loss)")
            if motor != int(motor):
                return D, f"INJECT_FAILURE denied: motor must be 0..4, got {motor:g}"
            loss_v = {M.FAILURE_TYPE_OK: 0.0, M.FAILURE_TYPE_OFF: 1.0}.get(int(ftype),
                                                                          f32_decimal(loss))
            try:
                check_fault(int(motor), float(loss_v))
                self.set_fault(int(motor), float(loss_v),
                               f"INJECT_FAILURE {FAILURE_TYPES[int(ftype)]}")
            except FaultValueError as e:
                return D, f"INJECT_FAILURE denied: {e}"
            return A, ""
        if cmd == M.MAV_CMD_DO_PAUSE_CONTINUE:
            if p[0] == 0:
                self.paused = True
                self.next_pause_notice = 0.0
                return A, ""
            if p[0] == 1:
                self.resume()
                return A, ""
            return D, f"DO_PAUSE_CONTINUE denied: param1 must be 0 or 1, got {p[0]!r}"
        if cmd == M.MAV_CMD_REQUEST_MESSAGE:
            if p[0] not in self._requestable():
                return D, f"REQUEST_MESSAGE denied: message {p[0]!r} not available"
            return A, ""
        if cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            return A, ""
        if cmd == M.MAV_CMD_GET_HOME_POSITION:   # MAVProxy asks every 2 s until it has one
            return A, ""
        if cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            mid, us = p[0], p[1]
            if mid not in self.intervals or not math.isfinite(us):
                return D, f"SET_MESSAGE_INTERVAL denied: message {mid!r} not streamed"
            iv = DEFAULT_INTERVALS[int(mid)] if us == 0 else (math.inf if us < 0 else us * 1e-6)
            self.intervals[int(mid)] = max(iv, 0.001)
            self.next_send[int(mid)] = 0.0
            return A, ""
        if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1:
                return A, ""
            return D, "disarm denied: the simulated vehicle is always armed"
        return U, f"command {cmd} unsupported"

    def _requestable(self) -> set:
        return {M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, M.MAVLINK_MSG_ID_HOME_POSITION,
                *self.intervals}

    def _after_ack(self, cmd, p, ep) -> None:
        if cmd == M.MAV_CMD_REQUEST_MESSAGE:
            self.send_message(int(p[0]), [ep])
        elif cmd == M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            self.send_message(M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, [ep])
        elif cmd == M.MAV_CMD_GET_HOME_POSITION:
            self.send_message(M.MAVLINK_MSG_ID_HOME_POSITION, [ep])

    def resume(self) -> None:
        k = self.plant.step_index
        if self.pause_step is not None and self.pause_step <= k:
            self.pause_step = None   # consumed: resuming must not pause again at once
        if self.paused:
            self._log(f"resumed at t={self.plant.t:.6f}s (step {k})")
        self.paused = False
        self.rt_base = None

    # -- controller (sim-link) messages other than the hot answer -------------------------
    def handle_sim(self, m) -> None:
        t = m.get_type()
        if t == "HEARTBEAT":
            if not self.ctl_seen:
                self.ctl_seen = True
                self.statustext(M.MAV_SEVERITY_INFO, "controller connected")
            if not self._ctl_complete() and time.monotonic() - self.ctl_params_requested > 1.0:
                self.ctl_params_requested = time.monotonic()
                self.sim.send(M.MAVLink_param_request_list_message(SYSID, COMPID), self.sim_ns)
        elif t == "PARAM_VALUE":
            name = param_name(m)
            was_complete = self._ctl_complete()
            if self.ctl_count is None or m.param_count != self.ctl_count:
                if self.ctl_count is not None and was_complete:
                    self.ctl_params.clear()
                self.ctl_count = m.param_count
            if 0 <= m.param_index < m.param_count:
                self.ctl_params[m.param_index] = (name, float(m.param_value))
                self.ctl_name_index[name] = m.param_index
            if was_complete and name in self.ctl_name_index:
                # an answer to a relayed PARAM_SET: every ground station learns the value
                self.send_param(len(SIM_PARAMS) + self.ctl_name_index[name], self.gcs)
            elif self._ctl_complete() and not was_complete:
                self._log(f"controller has {self.ctl_count} gain parameters")
        elif t == "STATUSTEXT":
            buf = bytes(m.get_msgbuf())
            for ep in self.gcs:
                ep.send_bytes(buf, self.sim_ns)
        elif t == "ATTITUDE_TARGET":
            self.last_attitude_target = bytes(m.get_msgbuf())
        elif t == "NAMED_VALUE_INT":   # the controller's counters (c_*): on to the GCS stream
            buf = bytes(m.get_msgbuf())
            for ep in self.gcs:
                if ep.telemetry:
                    ep.send_bytes(buf, self.sim_ns)
        elif t == "HIL_ACTUATOR_CONTROLS":
            self.stale += 1

    # -- telemetry ------------------------------------------------------------------------
    def send_message(self, mid: int, eps) -> None:
        msg = self.make_message(mid)
        if msg is None:
            if mid == M.MAVLINK_MSG_ID_ATTITUDE_TARGET and self.last_attitude_target:
                for ep in eps:
                    ep.send_bytes(self.last_attitude_target, self.sim_ns)
            return
        if isinstance(msg, list):
            for x in msg:
                for ep in eps:
                    ep.send(x, self.sim_ns)
            return
        for ep in eps:
            ep.send(msg, self.sim_ns)

    def make_message(self, mid: int):
        s = self.plant.state
        ms = int(self.plant.time_usec // 1000) & 0xFFFFFFFF
        if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
            return M.MAVLink_heartbeat_message(
                M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_GENERIC, BASE_MODE,
                CUSTOM_PAUSED if self.paused else CUSTOM_FLYING, self.system_status(), 3)
        if mid == M.MAVLINK_MSG_ID_ATTITUDE:
            return M.MAVLink_attitude_message(ms, s[3], -s[4], -s[5], s[9], -s[10], -s[11])
        if mid == M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            q = euler_to_quaternion(s[3], -s[4], -s[5])
            return M.MAVLink_attitude_quaternion_message(ms, q[0], q[1], q[2], q[3], s[9],
                                                         -s[10], -s[11], [0.0] * 4)
        if mid == M.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return M.MAVLink_local_position_ned_message(ms, s[0], -s[1], -s[2], s[6], -s[7],
                                                        -s[8])
        if mid == M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            h = vehicle_observation(self.plant)
            return M.MAVLink_global_position_int_message(
                ms, h.lat, h.lon, h.alt, int(round(s[2] * 1000)), h.vx, h.vy, h.vz,
                int(round(math.degrees(-s[5]) % 360 * 100)))
        if mid == M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW:
            v = self.plant.vehicle
            sat = self.plant.mixer.saturate(self.plant.last_u)
            pwm = [int(round(1000 + 1000 * (u - v.u_min) / (v.u_max - v.u_min))) for u in sat]
            return M.MAVLink_servo_output_raw_message(self.plant.time_usec & 0xFFFFFFFF, 0,
                                                      *pwm, 0, 0, 0, 0)
        if mid == M.MAVLINK_MSG_ID_SYS_STATUS:
            sensors = (M.MAV_SYS_STATUS_SENSOR_3D_GYRO | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
                       | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
                       | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                       | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
            health = sensors
            if any(self.plant.faults.loss):
                health &= ~M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
            c = lambda n: n & 0xFFFF  # noqa: E731
            return M.MAVLink_sys_status_message(
                sensors, sensors, health, 0, 65535, -1, -1, 0, c(self.rx_dropped()), c(self.late),
                c(self.plant.rejected_commands), c(self.resends), c(self.stale))
        if mid == M.MAVLINK_MSG_ID_NAMED_VALUE_INT:
            return [M.MAVLink_named_value_int_message(ms, n.encode(), v & 0x7FFFFFFF)
                    for n, v in (("late", self.late), ("refused", self.plant.rejected_commands),
                                 ("resends", self.resends), ("stale", self.stale),
                                 ("step", self.plant.step_index))] + \
                [M.MAVLink_named_value_float_message(ms, b"rtf", self.rtf)] + self.drop_values(ms)
        if mid == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            major, minor, patch = (int(x) for x in (_package_version().split(".") + ["0"] * 3)[:3])
            sw = (major << 24) | (minor << 16) | (patch << 8) | 0xFF   # FIRMWARE_VERSION_TYPE_OFFICIAL
            return M.MAVLink_autopilot_version_message(
                CAPABILITIES, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, 0x51FDC0DE, [0] * 18)
        if mid == M.MAVLINK_MSG_ID_HOME_POSITION:   # home = the local origin (core.wire)
            return M.MAVLink_home_position_message(
                int(round(HOME_LAT_DEG * 1e7)), int(round(HOME_LON_DEG * 1e7)),
                int(round(HOME_ALT_M * 1000)), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                0.0, 0.0, 0.0, self.plant.time_usec)
        return None

    def telemetry(self, now: float) -> None:
        for mid, iv in self.intervals.items():
            if now >= self.next_send[mid] and math.isfinite(iv):
                nxt = self.next_send[mid] + iv
                self.next_send[mid] = nxt if nxt > now else now + iv
                if mid == M.MAVLINK_MSG_ID_HEARTBEAT:
                    self.send_message(mid, self.gcs)
                else:
                    eps = [ep for ep in self.gcs if ep.telemetry]
                    if eps:
                        self.send_message(mid, eps)
        if self.paused and now >= self.next_pause_notice:
            self.next_pause_notice = now + 1.0
            self.pause_notice()

    def pause_notice(self) -> None:
        """While paused, say so once a second: STATUSTEXT, and NAMED_VALUE_INT "paused" = step
        (time_boot_ms = simulated ms) for scripts (the run driver waits for it)."""
        k = self.plant.step_index
        ms = int(self.plant.time_usec // 1000) & 0xFFFFFFFF
        self.statustext(M.MAV_SEVERITY_INFO, f"SIM paused at t={self.plant.t:.6f}s (step {k})")
        self._broadcast(M.MAVLink_named_value_int_message(ms, b"paused", k))

    # -- robustness: link guards, signing, impairment, controller watch, failsafe ----------
    ctl_lost = False      # no frame from the controller for ctl_timeout_s (failsafe)
    refusals = 0          # commands not ACCEPTED, parameter writes refused
    ctl_losses = 0
    ctl_reconnects = 0

    def setup_links(self, key: bytes | None = None, impair: dict | None = None,
                    ctl_timeout_s: float = 0.5) -> None:
        """Guards on every link (drop counters, peer policy, and with ``key`` signatures: all
        of the sim link, the protected messages of the ground-station links; one Verifier, so a
        frame replayed onto another link is refused too), signing of everything sent,
        ``impair`` on the sim link's sends. See link/guard.py."""
        self.ctl_timeout_s = float(ctl_timeout_s)
        self.signing_on = key is not None
        ver = signing.Verifier(key) if key is not None else None
        link_guard.install(self.sim, link_guard.Guard(ver, require_all=True,
                                                      takeover_s=self.ctl_timeout_s),
                           key, Impairment(impair, 1) if impair else None)
        for ep in self.gcs:
            link_guard.install(ep, link_guard.Guard(ver, multi_peer=ep.kind == "udpin"), key)
        self.failsafe_u = (self.plant.vehicle.hover_u,) * len(self.plant.vehicle.motors)
        self.next_sig_notice = 0.0
        self.next_sim_heartbeat = 0.0

    def system_status(self) -> int:
        """HEARTBEAT system_status: ACTIVE; controller lost: CRITICAL in lockstep (the
        simulation holds), EMERGENCY in real time (flying on the failsafe command)."""
        if self.ctl_lost:
            return M.MAV_STATE_CRITICAL if self.lockstep else M.MAV_STATE_EMERGENCY
        return M.MAV_STATE_ACTIVE

    def _guards(self):
        return [ep.guard for ep in (self.sim, *self.gcs) if ep.guard is not None]

    def rx_dropped(self) -> int:
        return sum(g.total() for g in self._guards())

    def drop_values(self, ms: int) -> list:
        """NAMED_VALUE_INT per drop reason (all links summed) and "denied" (refusals)."""
        tot = dict.fromkeys(link_guard.REASONS, 0)
        for g in self._guards():
            for k, v in g.drops.items():
                tot[k] += v
        return [M.MAVLink_named_value_int_message(ms, link_guard.NV_NAMES[k].encode(),
                                                  v & 0x7FFFFFFF) for k, v in tot.items()] + \
            [M.MAVLink_named_value_int_message(ms, b"denied", self.refusals & 0x7FFFFFFF)]

    def watch_links(self, now: float) -> None:
        """Housekeeping: controller lost / back (failsafe), signing clock, signature notices."""
        if self.signing_on:
            for ep in (self.sim, *self.gcs):
                signing.refresh(ep.mav)
        if now >= self.next_sim_heartbeat and self.sim.peer is not None:
            # the controller's sign of life from us, paused or not (0.2 s: it waits after 0.5 s)
            self.next_sim_heartbeat = now + 0.2
            self.sim.send(self.make_message(M.MAVLINK_MSG_ID_HEARTBEAT), self.sim_ns)
        g = self.sim.guard
        if g is not None and self.ctl_seen and self.sim.peer is not None:
            silent = now - g.peer_rx
            if not self.ctl_lost and silent > self.ctl_timeout_s:
                self.ctl_lost = True
                self.ctl_losses += 1
                what = (f"lockstep holds at step {self.plant.step_index}, waiting"
                        if self.lockstep else "hover thrust, zero torque commanded")
                self.statustext(M.MAV_SEVERITY_CRITICAL,
                                f"Controller lost: no frame for {silent:.2f}s at "
                                f"t={self.plant.t:.3f}s; failsafe: {what}")
                self.next_send[M.MAVLINK_MSG_ID_HEARTBEAT] = 0.0
            elif self.ctl_lost and silent <= self.ctl_timeout_s:
                self.ctl_lost = False
                self.ctl_reconnects += 1
                self.statustext(M.MAV_SEVERITY_NOTICE, f"Controller reconnected at "
                                f"t={self.plant.t:.3f}s: flight resumes")
                self.next_send[M.MAVLINK_MSG_ID_HEARTBEAT] = 0.0
                # maybe another law: learn its gains again
                self.ctl_params.clear()
                self.ctl_name_index.clear()
                self.ctl_count = None
                self.ctl_params_requested = 0.0
        if now >= self.next_sig_notice:
            self.next_sig_notice = now + 1.0
            n = sum(x.sig_notice() for x in self._guards())
            if n:
                tot = sum(x.sig_drops() for x in self._guards())
                self.statustext(M.MAV_SEVERITY_WARNING, f"Signing: refused {n} unsigned, badly "
                                f"signed or replayed frames ({tot} in all)")

    def robust_stats(self) -> dict:
        return {"drops": {ep.name: ep.guard.stats() for ep in (self.sim, *self.gcs)
                          if ep.guard is not None},
                "refusals": self.refusals, "ctl_losses": self.ctl_losses,
                "ctl_reconnects": self.ctl_reconnects, "signing": self.signing_on,
                "impair": self.sim.impair.stats() if self.sim.impair is not None else None}

    # -- the loop -------------------------------------------------------------------------
    def housekeeping(self, now: float) -> None:
        self.next_hk = now + HK_INTERVAL_S
        ns = self.sim_ns
        for ep in self.gcs:
            try:
                msgs = ep.recv(ns)
            except Exception:
                self.handler_errors += 1
                continue
            for m in msgs:
                ep.reply_to = getattr(m, "_addr", None)   # multi-peer link: answer the sender
                try:
                    self.handle_gcs(ep, m)
                except Exception as e:
                    self._handler_error(e)
            ep.reply_to = None
        try:
            self.watch_links(now)
        except Exception as e:
            self._handler_error(e)
        try:
            self.telemetry(now)
        except Exception as e:
            self._handler_error(e)
        if now - self.rtf_mark[0] >= 1.0:
            k = self.plant.step_index
            self.rtf = (k - self.rtf_mark[1]) * self.dt / (now - self.rtf_mark[0])
            self.rtf_mark = (now, k)
        self.tap.maybe_flush(now)
        if now >= self.next_parent_check:
            self.next_parent_check = now + 0.5
            if self.watch.parent_gone():
                self._log("parent process gone: exiting")
                self.stop = True

    def _handle_sim_msgs(self, msgs) -> None:
        for m in msgs:
            try:
                self.handle_sim(m)
            except Exception as e:
                self._handler_error(e)

    def idle(self) -> None:
        """Paused or waiting for the controller: serve every link, step nothing."""
        timeout = max(0.0, min(0.02, self.next_hk - time.monotonic()))
        import select
        fds = [self.sim] + self.gcs
        try:
            select.select(fds, [], [], timeout)
        except (OSError, ValueError):
            time.sleep(timeout)
        self._handle_sim_msgs(self.sim.recv(self.sim_ns))

    def lockstep_step(self) -> None:
        plant, sim = self.plant, self.sim
        hil = vehicle_observation(plant)
        awaited = hil.time_usec
        ns = awaited * 1000
        sim.spin_s = self.spin_s
        sim.send_fields(HIL_STATE_QUATERNION, hil.fields(), ns)
        mono = time.monotonic
        deadline = mono() + self.timeout_s
        controls = None
        while controls is None:
            now = mono()
            if now >= self.next_hk:
                self.housekeeping(now)
                if self.paused or self.stop or not self.lockstep:
                    return   # state k is sent again on resume; the controller answers from cache
            if now >= deadline:
                self.resends += 1
                sim.send_fields(HIL_STATE_QUATERNION, hil.fields(), ns)
                deadline = now + self.timeout_s
                continue
            if not sim.wait(min(deadline, self.next_hk) - now):
                continue
            for m in sim.recv(ns):
                if m.get_msgId() == HIL_ACTUATOR_CONTROLS:   # not m.id: a field
                    if m.time_usec == awaited and controls is None:
                        controls = m.controls
                    else:
                        self.stale += 1
                else:
                    self._handle_sim_msgs((m,))
        vehicle_step(plant, controls)
        self.steps_lockstep += 1

    def realtime_step(self) -> None:
        plant, sim = self.plant, self.sim
        mono = time.monotonic
        period = self.dt / self.speed
        k = plant.step_index
        if self.rt_base is None:
            self.rt_base = (mono(), k)
        base_t, base_k = self.rt_base
        t_next = base_t + (k + 1 - base_k) * period
        hil = vehicle_observation(plant)
        awaited = hil.time_usec
        ns = awaited * 1000
        sim.spin_s = 0.0
        sim.send_fields(HIL_STATE_QUATERNION, hil.fields(), ns)
        got_current = False
        newest = None
        last_t = getattr(self, "_rt_last_cmd_time", -1)
        while True:
            now = mono()
            if now >= self.next_hk:
                self.housekeeping(now)
                if self.paused or self.stop or self.lockstep:
                    return
            if now >= t_next:
                break
            if not sim.wait(min(t_next, self.next_hk) - now):
                continue
            for m in sim.recv(ns):
                if m.get_msgId() == HIL_ACTUATOR_CONTROLS:   # not m.id: a field
                    if last_t < m.time_usec <= awaited:
                        newest, last_t = m.controls, m.time_usec
                        got_current = got_current or m.time_usec == awaited
                    else:
                        self.stale += 1
                else:
                    self._handle_sim_msgs((m,))
        if not got_current:
            self.late += 1
        self._rt_last_cmd_time = last_t
        if self.ctl_lost:
            plant.step(self.failsafe_u)   # failsafe (controller lost): hover thrust, no torque
        elif newest is not None:
            vehicle_step(plant, newest)
        else:
            plant.step(None)   # late: hold the last command
        if mono() - t_next > 0.25:   # far behind (stalled): restart the clock, don't race
            self.overruns += 1
            self.rt_base = None

    def run(self) -> int:
        self.install_signals()
        if self.paused:
            self.next_pause_notice = 0.0
        mono = time.monotonic
        try:
            while not self.stop:
                now = mono()
                if now >= self.next_hk:
                    self.housekeeping(now)
                    continue
                k = self.plant.step_index
                if not self.paused and self.pause_step is not None and k >= self.pause_step:
                    self.paused = True
                    self.next_pause_notice = 0.0
                    self.next_hk = 0.0
                    continue
                if self.paused or not self.ctl_seen or self.sim.peer is None:
                    self.rt_base = None
                    self.idle()
                    continue
                if self.lockstep:
                    self.lockstep_step()
                else:
                    self.realtime_step()
        finally:
            self.close()
        return 0

    def stats(self) -> dict:
        return {"process": "vehicle", "steps": self.plant.step_index, "t_s": self.plant.t,
                "resends": self.resends, "stale": self.stale, "late": self.late,
                "overruns": self.overruns, "refused": self.plant.rejected_commands,
                "handler_errors": self.handler_errors, "counts": self.tap.counts_by_name(),
                "faults": list(self.plant.faults.loss), **self.robust_stats()}

    def close(self) -> None:
        st = self.stats()
        self._log(f"stopped at t={self.plant.t:.3f}s, step {self.plant.step_index}; "
                  f"resends {self.resends}, stale {self.stale}, late {self.late}, "
                  f"refused {self.plant.rejected_commands}")
        self.tap.close(st)
        for ep in [self.sim, *self.gcs]:
            ep.close()


def register(sub) -> None:
    p = sub.add_parser("vehicle", help="run the simulated vehicle process",
                       description="The simulated vehicle (plant, faults) as MAVLink system 1, "
                                   "component 1. See quadftc_sitl/link/__init__.py for ports "
                                   "and messages.")
    add_vehicle_args(p)
    p.set_defaults(func=main)


def add_vehicle_args(p) -> None:
    p.add_argument("--scenario", default=None, help="scenario file or name (plant part only: "
                   "vehicle, mismatch, disturbance, initial state; default scenario2)")
    p.add_argument("--sim", default="udpin:127.0.0.1:4560",
                   help="link to the controller (default udpin:127.0.0.1:4560)")
    p.add_argument("--gcs", default="udpout:127.0.0.1:14550",
                   help="ground-station link with telemetry (default udpout:127.0.0.1:14550; "
                        "'none' for no ground station)")
    p.add_argument("--cmd", default="udpin:127.0.0.1:14580",
                   help="extra ground-station link without the telemetry stream, for scripts "
                        "('quadftc fault', 'quadftc run'); default udpin:127.0.0.1:14580, "
                        "'none' to disable")
    p.add_argument("--realtime", action="store_true", help="pace by the wall clock "
                   "(default: lockstep)")
    p.add_argument("--speed", type=float, default=1.0, help="real-time factor with --realtime")
    p.add_argument("--start-paused", action="store_true",
                   help="wait for MAV_CMD_DO_PAUSE_CONTINUE before the first step")
    p.add_argument("--pause-at", type=float, default=-1.0,
                   help="SIM_PAUSE_AT at start (s; < 0 off)")
    p.add_argument("--timeout-ms", type=float, default=50.0,
                   help="lockstep: re-send the state after this much wall time (ms)")
    p.add_argument("--spin-us", type=float, default=200.0,
                   help="lockstep: busy-poll the sim link this long before blocking (default "
                        "200 us; 0 = always block, one busy core instead of two)")
    p.add_argument("--record-fd", type=int, default=None, help=argparse_suppress())
    p.add_argument("--no-record-frames", dest="record_frames", action="store_false",
                   help=argparse_suppress())   # count frames, do not forward them
    p.add_argument("--quiet", action="store_true")
    add_vehicle_link_args(p)


def argparse_suppress():
    import argparse
    return argparse.SUPPRESS


def main(args) -> int:
    scenario = load_scenario(resolve_scenario(args.scenario))
    if not (math.isfinite(args.speed) and 0.01 <= args.speed <= 1000):
        print("quadftc vehicle: --speed must be in [0.01, 1000]", file=sys.stderr)
        return 2
    tap = tap_from_fd(args.record_fd, frames=args.record_frames)
    gcs = []
    if args.gcs and args.gcs != "none":
        gcs.append((args.gcs, "gcs", True))
    if args.cmd and args.cmd != "none":
        gcs.append((args.cmd, "cmd", False))
    node = VehicleNode(scenario, args.sim, gcs, tap, lockstep=not args.realtime,
                       speed=args.speed, start_paused=args.start_paused, pause_at=args.pause_at,
                       timeout_ms=args.timeout_ms, quiet=args.quiet, spin_us=args.spin_us)
    try:
        node.setup_links(key_from_args(args), impair_from_args(args),
                         timeout_s(args.ctl_timeout_ms, "--ctl-timeout-ms"))
    except OptionError as e:
        print(f"quadftc vehicle: {e}", file=sys.stderr)
        return 2
    urls = {"sim": node.sim.url, **{ep.name: ep.url for ep in node.gcs}}
    import json
    tap.record(K_HELLO, 0, json.dumps({"process": "vehicle", "urls": urls}).encode())
    tap.flush()
    print("READY " + " ".join(f"{k}={v}" for k, v in urls.items()), flush=True)
    return node.run()

