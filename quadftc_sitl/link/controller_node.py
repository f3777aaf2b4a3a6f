"""``quadftc controller``: one control law behind the sim link (MAVLink system 1, component 191).

Built like ``sim.build_controller`` (nominal vehicle model from the vehicle file, reference
from the scenario). Per HIL_STATE_QUATERNION it steps the law once (``sim.controller_step``)
and answers HIL_ACTUATOR_CONTROLS echoing the state's time_usec; a repeated state (same
time_usec: the vehicle re-sent it after a timeout) is answered from the cache *without* stepping
the law again, which keeps lockstep deterministic. It is its own MAVLink component
(MAV_COMP_ID_ONBOARD_COMPUTER, HEARTBEAT MAV_TYPE_ONBOARD_CONTROLLER / MAV_AUTOPILOT_INVALID)
with its own parameter list, its gains; it talks only on the sim link and the vehicle forwards
its frames to and from the ground stations like a MAVLink router (``relay.py``).

``--fdi watch|supervise`` or the scenario's ``[fdi] mode`` (``fdi_shell.py``, around
controllers/spin.py ``Supervisor``, docs/fdi.md): the motor FDI runs on every state; a
detection or a clearing is a STATUSTEXT (CRITICAL / NOTICE), each motor's loss estimate a
NAMED_VALUE_FLOAT ``fdi_m1`` .. ``fdi_m4`` at 1 Hz wall, and the HEARTBEAT says
MAV_STATE_EMERGENCY while a motor is declared failed (the vehicle's own HEARTBEAT follows it);
with ``supervise`` the degraded modes replace the law's commands (reallocation, relaxed hover).
"""
from __future__ import annotations

import json
import math
import struct
import sys
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ..controllers.closedloop import (C_OTHER, F_LAST_US, F_RX_NS, F_TX_END, F_TX_START,
                                      frame_scratch)
from ..core import wire
from ..core.jit import entry

from ..core.reference import HoldReference
from ..sim import build_controller, controller_step
from ..core.wire import HilState, decode_motors, euler_to_quaternion, \
    quaternion_to_euler, state_is_finite
from ..scenario import load_scenario, resolve_scenario
from ..logrow import FDI_KEYS, INTERNALS_FIXED, row_schema
from .transport import (FLUSH_BYTES, K_HELLO, K_ROW, K_ROWSCHEMA, TX, Endpoint, ParentWatch,
                        Tap, add_record_args, param_name, statustext_messages,
                        tap_from_args)
from .fastmav import FAST
from . import guard as link_guard
from .node import NodeBase, exit_now, run_loop
from . import signing
from .impair import Impairment
from .options import (OptionError, add_controller_link_args, impair_from_args, key_from_args,
                      timeout_s)

M = mavlink
SYSID, COMPID = 1, M.MAV_COMP_ID_ONBOARD_COMPUTER   # relay.CTL_COMPID
MODE = M.MAV_MODE_FLAG_SAFETY_ARMED | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
FLAGS = M.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
REAL32 = M.MAV_PARAM_TYPE_REAL32
HIL_STATE_QUATERNION = M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
HIL_ACTUATOR_CONTROLS = M.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
ATTITUDE_TARGET_HZ = 20.0     # of simulated time: deterministic in lockstep
MAX_SETPOINT_TILT_RAD = 1.0
HEARTBEAT_S = 0.2             # wall: the vehicle counts the controller lost after 0.5 s of silence
RESTART_BACK_US = 1_000_000   # a state this much older than the last one: a new flight


def gain_param_names(law) -> dict[str, str]:
    """MAVLink parameter name (<= 16 chars) -> gain key, e.g. NN_LAMBDA1 -> lambda1."""
    prefix = law.prefix()   # the law class says (param_prefix), one registry
    out = {}
    for k in law.GAINS:
        n = f"{prefix}_{k.upper()}"[:16]
        i = 1
        while n in out:   # cannot happen with today's laws; keep names unique anyway
            n = f"{prefix}_{k.upper()}"[:14] + f"{i:02d}"
            i += 1
        out[n] = k
    return out


class ControllerNode(NodeBase):
    record_internals = True   # the per-step row to /controller/internals (quadftc run --record)
    fast: "FrameSteps | None" = None

    def __init__(self, scenario, law: str, preset: str, sim_url: str, tap: Tap,
                 quiet: bool = False, fdi: str = "off"):
        self.scenario = scenario
        self.fc = build_controller(scenario, law, preset)
        self.law = self.fc.law
        self.law_name, self.preset = law, preset
        self.fdi = None   # the motor FDI and supervisor (--fdi watch|supervise), link/fdi_shell.py
        if fdi != "off":
            from .fdi_shell import FdiShell
            self.fdi = FdiShell(scenario.vehicle, scenario.dt_s, fdi, self.statustext,
                                controller=self.fc)
        self.tap = tap
        self.quiet = quiet
        self.sim = Endpoint(sim_url, "sim_ctl", tap, SYSID, COMPID)
        self.names = gain_param_names(self.law)
        self.name_list = list(self.names)
        self.schema = row_schema(self.law.internals(), fdi=self.fdi is not None)
        self.row = struct.Struct("<%dd" % sum(n for _, n in self.schema))
        self.internal_keys = [k for k, _ in self.schema if k not in INTERNALS_FIXED + FDI_KEYS]
        self.target_every = max(1, int(round(1.0 / (ATTITUDE_TARGET_HZ * scenario.dt_s))))
        self.cache_time: int | None = None
        self.cache_controls = None
        self.steps = 0
        self.repeats = 0
        self.refused_states = 0
        self.param_sets = 0
        self.param_refusals = 0
        self.setpoints = 0
        self.setpoints_refused = 0
        self.handler_errors = 0
        self.stop = False
        self.watch = ParentWatch()
        self.last_ns = 0
        self.hello_sent = False
        tap.record(K_ROWSCHEMA, 0, json.dumps({"law": law, "preset": preset,
                                               "fields": self.schema}).encode())
        self.setup_links()

    def _log(self, text: str) -> None:
        if not self.quiet:
            print(f"controller[{self.law_name}]: {text}", file=sys.stderr, flush=True)

    def statustext(self, severity: int, text: str) -> None:
        for m in statustext_messages(severity, text):
            self.sim.send(m, self.last_ns)
        self._log(text)

    # -- the hot path ---------------------------------------------------------------------
    def handle_state(self, m) -> None:
        tu = m.time_usec
        if self.cache_time is not None and tu < self.cache_time and not self.older_state(tu):
            return   # a late duplicate or reordered state: answering it would step the law
        ns = tu * 1000
        self.last_ns = ns
        if tu == self.cache_time:
            # A re-sent state: same answer, the law is NOT stepped again (determinism).
            self.repeats += 1
            controls = self.cache_controls
            if controls is None:   # answered by the fast path: its controls are still there
                controls = self.fast.s.controls.tolist()
            self.sim.send_fields(HIL_ACTUATOR_CONTROLS, (tu, controls, MODE, FLAGS), ns)
            return
        hil = HilState.from_message(m)
        try:
            if not state_is_finite(hil):
                raise ValueError("non-finite attitude or rates")
            obs, controls = controller_step(self.fc, hil)
        except ValueError as e:
            self.refused_states += 1
            if self.refused_states <= 3:
                self.statustext(M.MAV_SEVERITY_ERROR, f"state refused: {e}")
            return
        if self.fdi is not None:
            st = self.fc.last
            controls = self.fdi.step(obs.t_s, (hil.rollspeed, -hil.pitchspeed, -hil.yawspeed),
                                     obs.attitude, obs.altitude_m, obs.climb_m_s,
                                     self.fc.reference.altitude_m, (st.thrust, *st.torques),
                                     controls)   # FRD rates -> FLU
        self.sim.send_fields(HIL_ACTUATOR_CONTROLS, (tu, controls, MODE, FLAGS), ns)
        self.cache_time, self.cache_controls = tu, controls
        self.steps += 1
        fc = self.fc
        st = fc.last
        if self.record_internals:
            v = fc.vehicle
            # in the order of logrow.STEP_FIELDS, then the law's internals
            vals = [obs.t_s, *obs.attitude, *st.reference, *st.error,
                    *st.torques, st.thrust, *decode_motors(controls, v.u_min, v.u_max,
                                                             speed=v.command_map == "speed")]
            if self.fdi is not None:
                vals.extend(self.fdi.row_values())
            for vv in self.law.internals().values():
                vals.extend(vv)
            # binary (one pack, ~1 µs): the recorder formats the JSON after the flight, off
            # the lockstep loop (formatting ~80 floats here cost ~12 µs of every step)
            self.tap.record(K_ROW, ns, self.row.pack(*vals))
        if self.steps % self.target_every == 1 or self.target_every == 1:
            self.send_attitude_target(obs.t_s, st.thrust)

    def answered(self, tu: int, t_s: float, thrust: float) -> None:
        """The fast path (:class:`FrameSteps`) answered the state of ``tu``: the cache and the
        counters as :meth:`handle_state` keeps them."""
        self.last_ns = tu * 1000
        self.cache_time, self.cache_controls = tu, None
        self.steps += 1
        if self.steps % self.target_every == 1 or self.target_every == 1:
            self.send_attitude_target(t_s, thrust)

    def send_attitude_target(self, t_s: float, thrust_n: float) -> None:
        xd, xd_dot, _ = self.fc.reference.at(t_s)
        q = euler_to_quaternion(xd[0], -xd[1], -xd[2])
        v = self.fc.vehicle
        thrust_max = len(v.motors) * v.thrust_coefficient * v.u_max
        thrust = min(max(thrust_n / thrust_max, 0.0), 1.0)
        self.sim.send(M.MAVLink_attitude_target_message(
            int(round(t_s * 1000)) & 0xFFFFFFFF, 0, q, xd_dot[0], -xd_dot[1], -xd_dot[2],
            thrust), self.last_ns)

    # -- parameters -----------------------------------------------------------------------
    def send_param(self, i: int) -> None:
        name = self.name_list[i]
        val = self.law.gains[self.names[name]]
        self.sim.send(M.MAVLink_param_value_message(name.encode(), val, REAL32,
                                                    len(self.name_list), i), self.last_ns)

    def handle_param_set(self, m) -> None:
        name = param_name(m)
        if name not in self.names:
            self.statustext(M.MAV_SEVERITY_ERROR, f"PARAM_SET: unknown gain {name!r}")
            return
        key = self.names[name]
        old = self.law.gains[key]
        try:
            self.law.set_param(key, float(m.param_value))
            self.param_sets += 1
            self._log(f"{name} = {self.law.gains[key]:g} (was {old:g})")
        except (ValueError, KeyError) as e:
            # set_param may have stored the value before a consistency check failed: restore
            self.law.set_param(key, old)
            self.param_refusals += 1
            self.statustext(M.MAV_SEVERITY_ERROR, f"{name} refused: {e}")
        self.send_param(self.name_list.index(name))

    # -- attitude setpoints ---------------------------------------------------------------
    def handle_setpoint(self, m) -> None:
        if m.type_mask & M.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
            return
        vals = [*m.q, m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate, m.thrust]
        try:
            if not all(math.isfinite(x) for x in vals):
                raise ValueError("NaN/inf in the setpoint")
            roll, pitch, yaw = quaternion_to_euler(m.q)   # NED/FRD
            if abs(roll) > MAX_SETPOINT_TILT_RAD or abs(pitch) > MAX_SETPOINT_TILT_RAD:
                raise ValueError(f"tilt above {MAX_SETPOINT_TILT_RAD:g} rad")
        except ValueError as e:
            self.setpoints_refused += 1
            self.statustext(M.MAV_SEVERITY_ERROR, f"SET_ATTITUDE_TARGET refused: {e}")
            return
        att = (roll, -pitch, -yaw)   # paper frame, as in core.wire
        self.fc.reference = HoldReference(att, self.scenario.reference.altitude_m)
        self.setpoints += 1
        self.statustext(M.MAV_SEVERITY_INFO, "holding roll %.1f pitch %.1f yaw %.1f deg"
                        % tuple(math.degrees(a) for a in (roll, pitch, yaw)))

    # -- dispatch -------------------------------------------------------------------------
    @staticmethod
    def for_us(m, broadcast: bool = True) -> bool:
        """Addressed to this component (or, with ``broadcast``, to every component)."""
        ts = getattr(m, "target_system", 0)
        tc = getattr(m, "target_component", 0)
        return ts in (0, SYSID) and (tc == COMPID or (broadcast and tc == 0))

    def handle(self, m) -> None:
        t = m.get_type()
        if t == "SET_ATTITUDE_TARGET":   # for the vehicle's attitude loop: ours
            self.handle_setpoint(m)
            return
        if t in ("COMMAND_LONG", "COMMAND_INT"):
            # only those addressed to us: a broadcast command is the vehicle's to answer
            if self.for_us(m, broadcast=False):
                self.sim.send(M.MAVLink_command_ack_message(
                    m.command, M.MAV_RESULT_UNSUPPORTED, 0, 0, m.get_srcSystem(),
                    m.get_srcComponent()), self.last_ns)
            return
        if not self.for_us(m):
            return
        if t == "PARAM_REQUEST_LIST":
            for i in range(len(self.name_list)):
                self.send_param(i)
        elif t == "PARAM_REQUEST_READ":
            i = m.param_index
            if i < 0:
                n = param_name(m)
                i = self.name_list.index(n) if n in self.names else -1
            if 0 <= i < len(self.name_list):
                self.send_param(i)
        elif t == "PARAM_SET":
            self.handle_param_set(m)

    # -- robustness: link guard, signing, impairment, vehicle watch ------------------------
    vehicle_lost = False
    vehicle_losses = 0
    restarts = 0          # law reset because the vehicle started a new flight
    stale_states = 0      # older states ignored (duplicated / reordered)
    _stale_run = 0
    _stale_steps = -1

    def setup_links(self, key: bytes | None = None, impair: dict | None = None,
                    vehicle_timeout_s: float = 0.5) -> None:
        """The sim link's guard (only the vehicle's address; with ``key`` every frame signed),
        signing of everything sent, ``impair`` on sends. See link/guard.py."""
        self.vehicle_timeout_s = float(vehicle_timeout_s)
        self.signing_on = key is not None
        link_guard.install(self.sim, link_guard.Guard(
            signing.Verifier(key) if key is not None else None, require_all=True), key,
            Impairment(impair, 2) if impair else None)
        self.next_counters = 0.0
        self.next_sig_notice = 0.0

    def older_state(self, tu: int) -> bool:
        """A state older than the last one: a new flight (reset the law, answer it) if the
        vehicle had been silent for the vehicle timeout before it, time went back by more than
        RESTART_BACK_US or five older states came in a row (a vehicle restarted quickly); else a
        stale copy (ignored)."""
        if self._stale_steps != self.steps:   # a state was answered since: a new run
            self._stale_run, self._stale_steps = 0, self.steps
        self._stale_run += 1
        g = self.sim.guard
        gap = g.gap if g is not None else 0.0   # silence before this state
        if not (gap > self.vehicle_timeout_s or self.cache_time - tu > RESTART_BACK_US
                or self._stale_run >= 5):
            self.stale_states += 1
            return False
        self._stale_run = 0
        self.restarts += 1
        self.fc.reset()
        if self.fdi is not None:
            self.fdi.reset()
        self.fc.reference = self.scenario.reference
        self.cache_time = self.cache_controls = None
        self.statustext(M.MAV_SEVERITY_NOTICE, f"new flight from the vehicle (t={tu * 1e-6:.3f}"
                        "s): law reset")
        return True

    def watch_links(self, now: float) -> None:
        if self.signing_on:
            signing.refresh(self.sim.mav)
        g = self.sim.guard
        if g is not None and g.peer_rx > 0:
            silent = now - g.peer_rx
            if not self.vehicle_lost and silent > self.vehicle_timeout_s:
                self.vehicle_lost = True
                self.vehicle_losses += 1
                self._log(f"vehicle lost (no frame for {silent:.2f}s): waiting for it")
            elif self.vehicle_lost and silent <= self.vehicle_timeout_s:
                self.vehicle_lost = False
                self._log("vehicle back")
        if now >= self.next_counters and g is not None:
            self.next_counters = now + 1.0
            ms = int(self.last_ns // 1_000_000) & 0xFFFFFFFF
            vals = [(link_guard.NV_NAMES_CTL[k], v) for k, v in g.drops.items()]
            vals += [("c_denied", self.param_refusals + self.setpoints_refused
                      + self.refused_states), ("c_stale", self.stale_states)]
            for n, v in vals:
                self.sim.send(M.MAVLink_named_value_int_message(ms, n.encode(), v & 0x7FFFFFFF),
                              self.last_ns)
        if now >= self.next_sig_notice and g is not None:
            self.next_sig_notice = now + 1.0
            n = g.sig_notice()
            if n:
                self.statustext(M.MAV_SEVERITY_WARNING, f"controller: refused {n} unsigned, "
                                f"badly signed or replayed frames ({g.sig_drops()} in all)")

    def robust_stats(self) -> dict:
        g = self.sim.guard
        return {"drops": {self.sim.name: g.stats() if g is not None else {}},
                "vehicle_losses": self.vehicle_losses, "restarts": self.restarts,
                "stale_states": self.stale_states, "signing": self.signing_on,
                "impair": self.sim.impair.stats() if self.sim.impair is not None else None}

    def heartbeat(self) -> None:
        degraded = self.fdi is not None and self.fdi.degraded
        self.sim.send(M.MAVLink_heartbeat_message(
            M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0,
            M.MAV_STATE_EMERGENCY if degraded else M.MAV_STATE_ACTIVE, 3), self.last_ns)

    def run(self) -> int:
        self.install_signals()
        mono = time.monotonic
        sim = self.sim
        next_hb = 0.0
        self.go_fast()
        fast = self.fast
        try:
            while not self.stop:
                now = mono()
                if now >= next_hb:
                    next_hb = now + HEARTBEAT_S
                    self.heartbeat()
                    self.watch_links(now)
                    if self.fdi is not None and now >= self.fdi.next_report:
                        self.fdi.next_report = now + 1.0
                        for m in self.fdi.estimate_messages(int(self.last_ns // 1_000_000)):
                            self.sim.send(m, self.last_ns)
                    if not self.hello_sent and sim.peer is not None and self.steps:
                        self.hello_sent = True
                        self.statustext(M.MAV_SEVERITY_INFO,
                                        f"controller {self.law_name} ({self.preset}) flying")
                    if self.watch.parent_gone():
                        self._log("parent process gone: exiting")
                        break
                self.tap.maybe_flush(now)
                if not sim.wait(min(0.05, next_hb - now)):
                    continue
                if fast is not None:
                    fast.receive()
                else:
                    self.dispatch(sim.recv(self.last_ns))
        finally:
            self.close()
        return 0

    def dispatch(self, msgs) -> None:
        for m in msgs:
            try:
                if m.get_msgId() == HIL_STATE_QUATERNION:   # m.id: a field
                    self.handle_state(m)
                else:
                    self.handle(m)
            except Exception as e:   # never crash on input
                self._handler_error(e)

    def go_fast(self) -> None:
        """Answer states through :class:`FrameSteps` (one compiled call a step) where the link
        is plain: a compiled law, no FDI (its supervisor is Python), no key (signing needs
        HMAC), no impairment, a tap that takes frames in its block."""
        sim = self.sim
        if (FAST and self.law.compiled and type(self.law).frame is not None and self.fdi is None
                and not self.signing_on and sim.impair is None and sim.send_hook is None
                and not sim.stream and self.tap.fast):
            self.fast = FrameSteps(self)

    def stats(self) -> dict:
        return {"process": "controller", "law": self.law_name, "steps": self.steps,
                "repeats": self.repeats, "refused_states": self.refused_states,
                "param_sets": self.param_sets, "param_refusals": self.param_refusals,
                "setpoints": self.setpoints, "setpoints_refused": self.setpoints_refused,
                "handler_errors": self.handler_errors, "counts": self.tap.counts_by_name(),
                "gains": dict(self.law.gains), **self.robust_stats()}

    def close(self) -> None:
        self._log(f"stopped after {self.steps} steps ({self.repeats} repeated states)")
        self.tap.close(self.stats())
        self.sim.close()


class FrameSteps:
    """The controller's answer to each new state in one compiled call (the law's ``frame``,
    controllers/closedloop.py ``controller_frame``: frame checked and decoded, the law's step,
    the answer framed, the row written, the frames and the row recorded in the tap's block),
    on buffers made once, with ``recvfrom_into``/``sendto``. What it does not take (a repeated
    or older state, an unusable one, any other message) goes through
    :meth:`Endpoint.datagram` and :meth:`ControllerNode.dispatch` as before."""

    def __init__(self, node: ControllerNode) -> None:
        self.node = node
        self.s = frame_scratch(len(node.law.INTERNALS))
        self.tx = np.zeros(wire.MAV_MAX_FRAME, np.uint8)
        self.txv = memoryview(self.tx)
        self.rx = np.zeros(65536, np.uint8)
        self.rxv = memoryview(self.rx)
        tap = node.tap
        # the row as controller_frame writes it is the row the schema announced
        if node.row.size != 8 * self.s.row.shape[0]:
            raise ValueError("the law's internals do not fit the row schema")
        self.keep = (tap.keep, node.record_internals and tap.recording)
        self._frame = entry(type(node.law).frame, *self._args(), self.rx, 0, self.tx,
                            (0, 0, 0, 0, 0), self.s, tap.block, tap.st, self.keep, 0)

    def _args(self):
        law, fc = self.node.law, self.node.fc
        return ((law.g, law.model, law.dt, law.torque_limit, law.state),
                (fc.const, fc.ref_offsets, fc.ref_sines, fc.lead))

    def receive(self) -> None:
        """Every datagram there now."""
        node = self.node
        ep = node.sim
        tap = ep.tap
        s, io, rx = self.s, self.s.io, self.rx
        mav = ep.mav
        for _ in range(64):
            try:
                n, addr = ep.sock.recvfrom_into(rx)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if not ep.screen(self.rxv[:n], addr, node.last_ns):
                continue
            io[F_LAST_US] = -1 if node.cache_time is None else node.cache_time
            io[F_RX_NS] = node.last_ns
            law, ctl = self._args()
            m = self._frame(law, ctl, rx, n, self.tx, (mav.seq, SYSID, COMPID, MODE, FLAGS), s,
                            tap.block, tap.st, self.keep, time.time_ns())
            if m == C_OTHER:
                node.dispatch(ep.datagram(rx[:n].tobytes(), addr, node.last_ns, []))
                continue
            mav.seq = (mav.seq + 1) & 255
            try:
                ep.sock.sendto(self.txv[:m], ep.peer)
            except OSError:   # not sent: its record out of the block (Endpoint.send_bytes)
                ep.send_errors += 1
                tap.cut(int(io[F_TX_START]), int(io[F_TX_END]), ep.link, TX)
            node.answered(int(io[F_LAST_US]), float(s.row[0]), float(s.row[13]))
            if tap.st[wire.T_POS] >= FLUSH_BYTES:
                tap.flush()


def register(sub) -> None:
    p = sub.add_parser("controller", help="run a controller process (one law)",
                       description="One attitude law behind the sim link to 'quadftc vehicle'.")
    from ..cliargs import add_laws, add_preset, add_scenario
    add_scenario(p, "scenario2; the controller takes its reference, dt and vehicle file")
    add_laws(p, default=None, one=True)
    add_preset(p)
    p.add_argument("--sim", default="udpout:127.0.0.1:4560",
                   help="link to the vehicle (default udpout:127.0.0.1:4560)")
    import argparse
    p.add_argument("--spin-us", type=float, default=200.0,
                   help="busy-poll the sim link this long before blocking (default 200 us; "
                        "0 = always block)")
    # what goes to the recorder (quadftc run --record): frames are counted either way
    add_record_args(p)
    p.add_argument("--no-record-internals", dest="record_internals", action="store_false",
                   help=argparse.SUPPRESS)
    p.add_argument("--quiet", action="store_true")
    from ..cliargs import add_fdi
    add_fdi(p, "the scenario's [fdi] mode (off if it has none)")
    p.add_argument("--px4", default=None, metavar="tcp:HOST:PORT",
                   help="be a PX4-style autopilot instead: connect to a PX4-style simulator "
                        "(quadftc vehicle --px4, jMAVSim, Gazebo) and answer each HIL_SENSOR "
                        "(see quadftc_sitl/link/px4_autopilot.py)")
    p.add_argument("--state", default="estimate", choices=("estimate", "truth"),
                   help="--px4: what the law sees: the estimator's attitude (default) or "
                        "HIL_STATE_QUATERNION ground truth")
    p.add_argument("--alt-source", default="auto", choices=("auto", "baro", "gps", "truth"),
                   help="--px4: altitude from the best source the simulator sends (auto, "
                        "default: barometer, GPS, ground truth; with --state truth the ground "
                        "truth first), or only from the one named")
    p.add_argument("--climb-source", default="auto", choices=("auto", "fused"),
                   help="--px4: the climb rate from the altitude source (auto, default: the GPS "
                        "velocity at its rate, held between fixes) or fused: the accelerometer "
                        "at the sensor rate, corrected at each GPS fix (as PX4's estimator)")
    p.add_argument("--rate-hz", type=float, default=None,
                   help="--px4: the simulator's sensor rate = the law's rate (default: the "
                        "vehicle file's [sensors] imu_rate_hz)")
    add_controller_link_args(p)
    p.set_defaults(func=main)


def main(args) -> int:
    from ..cliargs import check_laws, check_preset, fdi_of, scenario_of
    check_laws([args.law])
    fdi_of(args, "off")   # a bad --fdi is refused before anything starts
    check_preset(args.preset)
    args.scenario = scenario_of(args)
    if args.px4:
        from .px4_autopilot import main as px4_main
        return px4_main(args)
    scenario = load_scenario(resolve_scenario(args.scenario))
    fdi = fdi_of(args, scenario.fdi)
    tap = tap_from_args(args, "quadftc controller")
    node = ControllerNode(scenario, args.law, args.preset, args.sim, tap, quiet=args.quiet,
                          fdi=fdi)
    try:
        node.setup_links(key_from_args(args), impair_from_args(args),
                         timeout_s(args.vehicle_timeout_s, "--vehicle-timeout-s"))
    except OptionError as e:
        print(f"quadftc controller: {e}", file=sys.stderr)
        return 2
    node.sim.spin_s = max(0.0, args.spin_us) * 1e-6
    node.record_internals = args.record_internals
    tap.record(K_HELLO, 0, json.dumps({"process": "controller",
                                       "urls": {"sim": node.sim.url},
                                       "bound": "%s:%d" % node.sim.sock.getsockname()}).encode())
    tap.flush()
    print(f"READY sim={node.sim.url}", flush=True)
    return exit_now(run_loop(node, "controller"), args.record_fd is not None)
