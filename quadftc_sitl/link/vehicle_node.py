"""``quadftc vehicle``: the simulated quadcopter as a MAVLink system (sysid 1, compid 1).

Owns the plant (``sim.build_plant``: vehicle file, inertia mismatch, disturbance, initial
state; *not* the scenario's fault schedule) and its loops: lockstep (step when the answer to the
last state has come) or real time (step at wall-clock deadlines), pausing, and a housekeeping
pass every 5 ms that serves the ground stations. The jobs are split the way PX4 splits them:

* ``simlink.py``   the simulator link to the controller (HIL_STATE_QUATERNION out,
                   HIL_ACTUATOR_CONTROLS back);
* ``commands.py``  the command table (one handler per MAV_CMD) and the command protocol;
* ``params.py``    the parameter table (SIM_*);
* ``telemetry.py`` one builder per message, and the stream's schedule;
* ``failsafe.py``  controller lost / back, and the failsafe motor command;
* ``relay.py``     the vehicle as a router between the controller's MAVLink component and
                   the ground stations.

Ground-station links: ``--gcs`` (default ``udpout:127.0.0.1:14550``, with the telemetry stream)
and ``--cmd`` (without it, for scripts; ``quadftc run`` drives it). See ``docs/protocol.md`` for
the message and port tables and the design decisions.
"""
from __future__ import annotations

import contextlib
import math
import select
import sys
import time

from pymavlink.dialects.v20 import common as mavlink

from ..cliargs import add_scenario, scenario_of
from ..sim import build_plant, vehicle_step
from ..scenario import load_scenario, resolve_scenario
from . import guard as link_guard
from . import signing
from . import telemetry as tm
from .commands import CommandServer
from .failsafe import BACK, LOST, ControllerWatch
from .node import NodeBase, exit_now, run_loop
from .options import (OptionError, add_resend_timeout, add_vehicle_link_args, impair_from_args,
                      key_from_args, timeout_s)
from .params import ParamTable
from .relay import ControllerRelay
from .px4link import Px4SimLink
from .simlink import HIL_ACTUATOR_CONTROLS, SimLink
from .transport import (K_HELLO, Endpoint, ParentWatch, Tap, add_bound_arg, add_record_args,
                        param_name, statustext_messages, take_bound, tap_from_args)

M = mavlink
SYSID, COMPID = 1, 1
REAL32 = M.MAV_PARAM_TYPE_REAL32
HK_INTERVAL_S = 0.005


class VehicleNode(NodeBase):
    def __init__(self, scenario, sim_url: str, gcs_urls: list[tuple[str, str, bool]],
                 tap: Tap, lockstep: bool = True, speed: float = 1.0, start_paused: bool = False,
                 pause_at: float = -1.0, timeout_ms: float = 50.0, quiet: bool = False,
                 spin_us: float = 0.0, key: bytes | None = None, impair: dict | None = None,
                 ctl_timeout_s: float = 0.5, px4_url: str | None = None):
        self.sysid, self.compid = SYSID, COMPID
        self.scenario = scenario
        self.plant = build_plant(scenario)
        self.dt = scenario.dt_s
        self.tap = tap
        self.quiet = quiet
        self.spin_s = max(0.0, spin_us) * 1e-6   # lockstep only (real time waits for deadlines)
        self.lockstep = lockstep
        self.speed = float(speed)
        self.timeout_s = timeout_ms / 1000.0
        self.paused = start_paused
        self.pause_scripted = self.pause_logged = False   # (see pause)
        self.pause_at = float(pause_at)
        self.pause_step = self._pause_step(self.pause_at)
        self.stop = False
        self.parent = ParentWatch()
        # links, set up once: guards on every link (drop counters, peer policy, and with a key
        # signatures: all of the sim link, the protected messages of the ground-station links;
        # one Verifier, so a frame replayed onto another link is refused too), signing of
        # everything sent, ``impair`` on the sim link's sends (link/guard.py)
        self.signing_on = key is not None
        self.px4 = px4_url is not None
        if self.px4:   # PX4's simulator protocol over TCP (px4link.py); lockstep only
            self.simlink = Px4SimLink(px4_url, tap, SYSID, COMPID, key, self.plant, self.dt)
        else:
            self.simlink = SimLink(sim_url, tap, SYSID, COMPID, key, impair, ctl_timeout_s)
        self.sim = self.simlink.ep
        ver = self.simlink.ep.guard.verifier
        self.gcs = [Endpoint(u, link, tap, SYSID, COMPID, telemetry=tel)
                    for u, link, tel in gcs_urls]
        for ep in self.gcs:
            link_guard.install(ep, link_guard.Guard(ver, multi_peer=ep.kind == "udpin"), key)
        # the jobs
        self.params = ParamTable(self)
        self.commands = CommandServer()
        self.telemetry = tm.Telemetry()
        self.watch = ControllerWatch(self.plant.vehicle, ctl_timeout_s)
        self.relay = ControllerRelay(self)
        # counters
        self.resends = 0
        self.stale = 0
        self.late = 0
        self.overruns = 0
        self.handler_errors = 0
        self.refusals = 0          # commands not ACCEPTED, parameter writes refused
        self.steps_lockstep = 0
        self._deferred: list | None = None
        self._heard: set = set()   # ground-station links that have spoken
        # schedule
        self.next_hk = 0.0
        self.next_parent_check = 0.0
        self.next_pause_notice = 0.0
        self.next_sig_notice = 0.0
        self.rt_base: tuple[float, int] | None = None
        self.rt_last_cmd_time = -1
        self.rtf_mark = (time.monotonic(), 0)
        self.rtf = 0.0
        self.last_faults = self.plant.faults.snapshot()
        self._record_faults()
        if not self.px4:
            self.simlink.go_fast(self.plant)

    # -- helpers --------------------------------------------------------------------------
    def _pause_step(self, t: float) -> int | None:
        if not math.isfinite(t) or t < 0:
            return None
        return int(round(t / self.dt))

    @property
    def sim_ns(self) -> int:
        return self.plant.time_usec * 1000

    @property
    def ctl_lost(self) -> bool:
        return self.watch.lost

    def log(self, text: str) -> None:
        if not self.quiet:
            print(f"vehicle: {text}", file=sys.stderr, flush=True)

    @contextlib.contextmanager
    def deferred_statustext(self):
        """Inside a command: STATUSTEXTs are said after its COMMAND_ACK (``now=True`` ones, the
        command's own answer, in order as sent)."""
        self._deferred = []
        try:
            yield
        finally:
            deferred, self._deferred = self._deferred, None
            for sev, txt, eps, log in deferred:
                self.statustext(sev, txt, eps, log=log)

    def statustext(self, severity: int, text: str, eps=None, now: bool = False,
                   log: bool = True) -> None:
        """To the ground stations (``eps``: these only), and on stderr unless not ``log``."""
        if self._deferred is not None and not now:
            self._deferred.append((severity, text, eps, log))
            return
        for ep in (self.gcs if eps is None else eps):
            for m in statustext_messages(severity, text):
                ep.send(m, self.sim_ns)
        if log:
            self.log(text)

    def _broadcast(self, msg) -> None:
        ns = self.sim_ns
        for ep in self.gcs:
            ep.send(msg, ns)

    def _record_faults(self) -> None:
        self.tap.json("/vehicle/faults", {"t_s": self.plant.t, "step": self.plant.step_index,
                                          "loss": list(self.plant.faults.loss)}, self.sim_ns)

    # -- what commands and parameters change --------------------------------------------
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

    def set_lockstep(self, on: bool) -> None:
        if self.px4 and not on:
            raise ValueError("the PX4 simulator link runs in lockstep only")
        self.lockstep = on
        self.rt_base = None

    def set_speed(self, v: float) -> None:
        self.speed = v
        self.rt_base = None

    def set_pause_at(self, v: float) -> None:
        self.pause_at = v
        self.pause_step = self._pause_step(v)

    def pause(self, at_pause_step: bool = False) -> None:
        """Pause; ``at_pause_step``: at SIM_PAUSE_AT, where ``quadftc run``'s driver lands each
        scripted fault on its step (several a flight: said to the ground stations, as every
        pause, but not on stderr, where one "SIM paused" per pause by start or command is
        enough)."""
        self.paused = True
        self.pause_scripted = self.pause_logged = at_pause_step   # logged: said on stderr
        self.next_pause_notice = 0.0
        self.telemetry.soon(M.MAVLINK_MSG_ID_HEARTBEAT)

    def resume(self) -> None:
        k = self.plant.step_index
        if self.pause_step is not None and self.pause_step <= k:
            self.pause_step = None   # consumed: resuming must not pause again at once
        if self.paused:
            if not self.pause_scripted:
                self.log(f"resumed at t={self.plant.t:.6f}s (step {k})")
            self.telemetry.soon(M.MAVLINK_MSG_ID_HEARTBEAT)
        self.paused = False
        self.rt_base = None

    # -- parameters (the vehicle component's: SIM_*, a fixed list) -------------------------
    def send_param(self, i: int, eps) -> None:
        p = self.params.by_index(i)
        if p is None:
            return
        msg = M.MAVLink_param_value_message(p[0].encode(), p[1], REAL32, self.params.count(), i)
        for ep in eps:
            ep.send(msg, self.sim_ns)

    def announce_param(self, name: str) -> None:
        """A parameter changed: every ground station hears its new value."""
        self.send_param(self.params.index(name), self.gcs)

    def handle_param_set(self, ep, m) -> None:
        self.commands.forget((m.get_srcSystem(), m.get_srcComponent()))
        name = param_name(m)
        value = float(m.param_value)
        if self.params.index(name) is not None:
            why = self.params.set(name, value)
            if why:
                self.refusals += 1
                self.statustext(M.MAV_SEVERITY_ERROR, f"{name} not set: {why}", [ep])
            self.announce_param(name)
        else:
            self.refusals += 1
            self.statustext(M.MAV_SEVERITY_ERROR, f"PARAM_SET: unknown parameter {name!r}", [ep])

    # -- ground-station messages (a table, like the commands') ---------------------------
    @staticmethod
    def _for_us(m) -> bool:
        return getattr(m, "target_system", 0) in (0, SYSID) and \
            getattr(m, "target_component", 0) in (0, COMPID)

    def _param_request_list(self, ep, m) -> None:
        for i in range(self.params.count()):
            self.send_param(i, [ep])

    def _param_request_read(self, ep, m) -> None:
        i = m.param_index if m.param_index >= 0 else self.params.index(param_name(m))
        if i is not None:
            self.send_param(i, [ep])

    def _command(self, ep, m) -> None:
        self.commands.handle(self, ep, m)

    def _mission_request_list(self, ep, m) -> None:
        ep.send(M.MAVLink_mission_count_message(m.get_srcSystem(), m.get_srcComponent(), 0,
                                                m.mission_type), self.sim_ns)

    GCS_HANDLERS = {
        "PARAM_REQUEST_LIST": _param_request_list,
        "PARAM_REQUEST_READ": _param_request_read,
        "PARAM_SET": handle_param_set,
        "COMMAND_LONG": _command,
        "COMMAND_INT": _command,
        "MISSION_REQUEST_LIST": _mission_request_list,
    }

    def handle_gcs(self, ep, m) -> None:
        if self.relay.for_controller(m):   # as a router: on to the controller's component
            self.relay.forward(m)
        h = self.GCS_HANDLERS.get(m.get_type())
        if h is not None and self._for_us(m):
            h(self, ep, m)

    # -- telemetry ------------------------------------------------------------------------
    def can_send(self, mid: int) -> bool:
        return mid in tm.BUILDERS

    def send_message(self, mid: int, eps) -> None:
        b = tm.BUILDERS.get(mid)
        msg = b(self) if b is not None else None
        if msg is None:
            return
        ns = self.sim_ns
        for x in (msg if isinstance(msg, list) else (msg,)):
            for ep in eps:
                if isinstance(x, bytes):
                    ep.send_bytes(x, ns)
                else:
                    ep.send(x, ns)

    def send_telemetry(self, now: float) -> None:
        for mid in self.telemetry.due(now):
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
        # on stderr once per pause (the notice repeats every second while paused), never for
        # a pause at SIM_PAUSE_AT (see pause)
        self.statustext(M.MAV_SEVERITY_INFO, f"SIM paused at t={self.plant.t:.6f}s (step {k})",
                        log=not self.pause_logged)
        self.pause_logged = True
        self._broadcast(M.MAVLink_named_value_int_message(ms, b"paused", k))

    # -- robustness: link guards, signing, controller watch -------------------------------
    def guards(self):
        return [ep.guard for ep in (self.sim, *self.gcs) if ep.guard is not None]

    def rx_dropped(self) -> int:
        return sum(g.total() for g in self.guards())

    def watch_links(self, now: float) -> None:
        """Housekeeping: controller lost / back (failsafe), signing clock, signature notices."""
        if self.signing_on:
            for ep in (self.sim, *self.gcs):
                signing.refresh(ep.mav)
        self.simlink.heartbeat(now, tm.heartbeat(self), self.sim_ns)
        silent = self.simlink.silent_s(now)
        if silent is not None and self.relay.seen:
            ev = self.watch.update(silent)
            if ev == LOST:
                what = (f"lockstep holds at step {self.plant.step_index}, waiting"
                        if self.lockstep else "hover thrust, zero torque commanded")
                self.statustext(M.MAV_SEVERITY_CRITICAL,
                                f"Controller lost: no frame for {silent:.2f}s at "
                                f"t={self.plant.t:.3f}s; failsafe: {what}")
                self.telemetry.soon(M.MAVLINK_MSG_ID_HEARTBEAT)
            elif ev == BACK:
                self.statustext(M.MAV_SEVERITY_NOTICE, f"Controller reconnected at "
                                f"t={self.plant.t:.3f}s: flight resumes")
                self.telemetry.soon(M.MAVLINK_MSG_ID_HEARTBEAT)
        if now >= self.next_sig_notice:
            self.next_sig_notice = now + 1.0
            n = sum(x.sig_notice() for x in self.guards())
            if n:
                tot = sum(x.sig_drops() for x in self.guards())
                self.statustext(M.MAV_SEVERITY_WARNING, f"Signing: refused {n} unsigned, badly "
                                f"signed or replayed frames ({tot} in all)")

    def robust_stats(self) -> dict:
        return {"drops": {ep.name: ep.guard.stats() for ep in (self.sim, *self.gcs)
                          if ep.guard is not None},
                "refusals": self.refusals, **self.watch.stats(), "signing": self.signing_on,
                "impair": self.sim.impair.stats() if self.sim.impair is not None else None}

    # -- the loops ------------------------------------------------------------------------
    def housekeeping(self, now: float) -> None:
        self.next_hk = now + HK_INTERVAL_S
        ns = self.sim_ns
        for ep in self.gcs:
            try:
                msgs = ep.recv(ns)
            except Exception:
                self.handler_errors += 1
                continue
            if msgs and ep not in self._heard:
                # a ground station's first word: answer with a HEARTBEAT now, not at the next
                # 1 Hz tick (a udpin link could not send before; scripts wait for it)
                self._heard.add(ep)
                self.telemetry.soon(M.MAVLINK_MSG_ID_HEARTBEAT)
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
            self.send_telemetry(now)
        except Exception as e:
            self._handler_error(e)
        if now - self.rtf_mark[0] >= 1.0:
            k = self.plant.step_index
            self.rtf = (k - self.rtf_mark[1]) * self.dt / (now - self.rtf_mark[0])
            self.rtf_mark = (now, k)
        self.tap.maybe_flush(now)
        if now >= self.next_parent_check:
            self.next_parent_check = now + 0.5
            if self.parent.parent_gone():
                self.log("parent process gone: exiting")
                self.stop = True

    def _handle_sim_msgs(self, msgs) -> None:
        for m in msgs:
            try:
                if not self.simlink.handle(m, self):
                    self.relay.handle(m)
            except Exception as e:
                self._handler_error(e)

    def idle(self) -> None:
        """Paused or waiting for the controller: serve every link, step nothing."""
        timeout = max(0.0, min(0.02, self.next_hk - time.monotonic()))
        fds = [self.sim] + self.gcs
        try:
            select.select(fds, [], [], timeout)
        except (OSError, ValueError):
            time.sleep(timeout)
        self._handle_sim_msgs(self.sim.recv(self.sim_ns))

    def lockstep_step(self) -> None:
        plant, sim, link = self.plant, self.sim, self.simlink
        if not link.frame_due(plant.step_index):
            plant.step(None)   # between sensor frames (PX4 link): the frame's command, held
            self.steps_lockstep += 1
            return
        sim.spin_s = self.spin_s
        frame = link.send_state(plant)
        awaited = plant.time_usec
        ns = awaited * 1000
        mono = time.monotonic
        deadline = mono() + self.timeout_s
        controls = None
        fast = link.fast   # (simlink.HalfSteps, px4link.FastFrames)
        while controls is None:
            now = mono()
            if now >= self.next_hk:
                self.housekeeping(now)
                if self.paused or self.stop or not self.lockstep:
                    return   # state k is sent again on resume; the controller answers from cache
            if now >= deadline:
                self.resends += not self.px4   # (TCP: only a new peer gets the frame again)
                link.resend(frame)
                deadline = now + self.timeout_s
                continue
            if not sim.wait(min(deadline, self.next_hk) - now):
                continue
            if fast is not None:
                msgs = fast.receive(plant, awaited, ns)
                if msgs is True:   # the answer, flown in the compiled call
                    self.steps_lockstep += 1
                    return
            else:
                msgs = sim.recv(ns)
            for m in msgs:
                if m.get_msgId() == HIL_ACTUATOR_CONTROLS:   # not m.id: a field
                    if controls is None and link.answers(m, awaited):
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
        sim.spin_s = 0.0
        self.simlink.send_state(plant)
        awaited = plant.time_usec
        ns = awaited * 1000
        got_current = False
        newest = None
        last_t = self.rt_last_cmd_time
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
        self.rt_last_cmd_time = last_t
        if self.watch.lost:
            plant.step(self.watch.failsafe_command())   # controller lost: hover, no torque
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
                    self.pause(at_pause_step=True)
                    self.next_hk = 0.0
                    continue
                if self.paused or not self.relay.seen or not self.simlink.connected:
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
        self.log(f"stopped at t={self.plant.t:.3f}s, step {self.plant.step_index}; "
                 f"resends {self.resends}, stale {self.stale}, late {self.late}, "
                 f"refused {self.plant.rejected_commands}")
        self.tap.close(st)
        self.simlink.close()
        for ep in self.gcs:
            ep.close()


def register(sub) -> None:
    p = sub.add_parser("vehicle", help="run the simulated vehicle process",
                       description="The simulated vehicle (plant, faults) as MAVLink system 1, "
                                   "component 1. See docs/protocol.md for ports "
                                   "and messages.")
    add_vehicle_args(p)
    p.set_defaults(func=main)


def add_vehicle_args(p) -> None:
    add_scenario(p, "scenario2; the vehicle takes its plant part: vehicle file, mismatch, "
                    "disturbance, initial state")
    p.add_argument("--sim", default="udpin:127.0.0.1:4560",
                   help="link to the controller (default udpin:127.0.0.1:4560)")
    p.add_argument("--px4", nargs="?", const="tcpin:127.0.0.1:4560", default=None,
                   metavar="URL", help="be a PX4-style simulator instead: listen on TCP "
                   "(default tcpin:127.0.0.1:4560) for PX4 SITL or 'quadftc controller --px4', "
                   "stream HIL_SENSOR / HIL_GPS / HIL_STATE_QUATERNION, lockstep on "
                   "HIL_ACTUATOR_CONTROLS (see quadftc_sitl/link/px4link.py)")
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
    add_resend_timeout(p, 0.05)
    p.add_argument("--spin-us", type=float, default=200.0,
                   help="lockstep: busy-poll the sim link this long before blocking (default "
                        "200 us; 0 = always block, one busy core instead of two)")
    add_record_args(p)
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--live", nargs="?", const="127.0.0.1:8765", default=None,
                   metavar="HOST:PORT",
                   help="serve Foxglove's 3D and Log channels over its WebSocket protocol "
                        "(default 127.0.0.1:8765)")
    add_bound_arg(p)
    add_vehicle_link_args(p)


def main(args, live=None) -> int:
    """``quadftc vehicle``. ``live(tap, address, motors)``: the tap that also serves ``--live``
    (given by ``app.vehicle``, which sits above recording/: the node never imports it)."""
    take_bound(args.bound)
    scenario = load_scenario(resolve_scenario(scenario_of(args)))
    if not (math.isfinite(args.speed) and 0.01 <= args.speed <= 1000):
        print("quadftc vehicle: --speed must be in [0.01, 1000]", file=sys.stderr)
        return 2
    tap = tap_from_args(args, "quadftc vehicle")
    if args.live is not None and live is None:
        print("quadftc vehicle: --live is served by 'quadftc vehicle' (quadftc_sitl.app.vehicle)",
              file=sys.stderr)
        return 2
    if args.live is not None:   # the only hook: the recording side watches the tap's frames
        try:
            tap = live(tap, args.live, [(m.x_m, m.y_m) for m in scenario.vehicle.motors])
        except Exception as e:   # a bad address, a port in use
            print(f"quadftc vehicle: --live {args.live}: {e}", file=sys.stderr)
            return 2
    gcs = []
    if args.gcs and args.gcs != "none":
        gcs.append((args.gcs, "gcs", True))
    if args.cmd and args.cmd != "none":
        gcs.append((args.cmd, "cmd", False))
    if args.px4 and args.realtime:
        print("quadftc vehicle: --px4 runs in lockstep only (no --realtime)", file=sys.stderr)
        return 2
    try:
        key, impair = key_from_args(args), impair_from_args(args)
        ctl_timeout = timeout_s(args.ctl_timeout_s, "--ctl-timeout-s")
        resend_ms = timeout_s(args.resend_timeout_s, "--resend-timeout-s") * 1000
    except OptionError as e:
        print(f"quadftc vehicle: {e}", file=sys.stderr)
        return 2
    node = VehicleNode(scenario, args.sim, gcs, tap, lockstep=not args.realtime,
                       speed=args.speed, start_paused=args.start_paused, pause_at=args.pause_at,
                       timeout_ms=resend_ms, quiet=args.quiet, spin_us=args.spin_us,
                       key=key, impair=impair, ctl_timeout_s=ctl_timeout, px4_url=args.px4)
    urls = {"sim": node.sim.url, **{ep.name: ep.url for ep in node.gcs}}
    import json
    tap.record(K_HELLO, 0, json.dumps({"process": "vehicle", "urls": urls}).encode())
    tap.flush()
    print("READY " + " ".join(f"{k}={v}" for k, v in urls.items()), flush=True)
    return exit_now(run_loop(node, "vehicle"), args.record_fd is not None)

