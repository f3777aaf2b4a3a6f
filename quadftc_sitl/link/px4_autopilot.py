"""``quadftc controller --px4 tcp:HOST:4560``: a law as a PX4-style autopilot.

The other side of PX4's simulator protocol (what PX4 SITL's ``simulator_mavlink`` does): a TCP
client that retries until a simulator listens (and again after it goes), sends HEARTBEAT first
(MAV_AUTOPILOT_PX4, armed) and MAV_CMD_SET_MESSAGE_INTERVAL(HIL_STATE_QUATERNION, 5000 µs) as
PX4 does, then answers every HIL_SENSOR (``id`` 0) with exactly one HIL_ACTUATOR_CONTROLS:
``time_usec`` = the frame's (lockstep: the simulator's clock is ours), ``controls[0..n)`` the
motor commands in the vehicle file's motor order mapped linearly to [0, 1]
(``core.wire.encode_motors``), ``mode`` = SAFETY_ARMED | CUSTOM_MODE_ENABLED, ``flags`` =
LOCKSTEP. The law runs once per frame, with dt = 1 / ``--rate-hz`` (the simulator's sensor
rate: the vehicle file's ``[sensors] imu_rate_hz``, or ``--rate-hz``; a frame spacing that
disagrees is said once).

What the autopilot trusts: only what a message says it carries, as PX4's
``simulator_mavlink`` does. HIL_SENSOR's ``fields_updated`` (MAVLink's HIL_SENSOR_UPDATED_FLAGS,
PX4's ``SensorSource`` groups): accelerometer bits 0-2, gyro 3-5, magnetometer 6-8, a group
counts only with all three bits; barometer ``pressure_alt`` (bit 11), else ``abs_pressure``
(bit 9, hPa, ISA altitude). A sensor not flagged in a frame is not read in it (a simulator may
send its magnetometer or barometer slower than its IMU: the last sample holds); one never
flagged is absent. HIL_GPS counts with a 3D fix (``fix_type`` >= 3); HIL_STATE_QUATERNION (the
simulator's ground truth) with a finite, non-zero quaternion.

What the law sees (``--state``):

* ``estimate`` (default): attitude from ``controllers.estimator`` (complementary filter on the
  gyro, the accelerometer corrected with the GPS velocity's derivative when there is a GPS,
  and the magnetometer when there is one, declination from the vehicle file's ``[sensors]
  mag_field_ned_gauss``; without a magnetometer the yaw is the gyro's alone);
* ``truth``: attitude from HIL_STATE_QUATERNION as the simulator sends it (asked for every
  frame; in ``estimate`` mode 5000 µs, as PX4 asks).

Body rates for the law are the gyro's in both, as PX4's rate loop uses them: a simulator's
ground truth is for attitude and position, and some fill its rate fields in another frame.
Altitude (``--alt-source``, default ``auto``): the best source present when the autopilot
arms, kept for the flight: ``estimate`` barometer, then GPS, then ground truth; ``truth``
ground truth, then barometer, then GPS; or the one named. Each is taken relative to its first
sample plus the scenario's start altitude (a foreign simulator's home is its own). Climb rate:
GPS ``vd`` / ground truth ``vz`` (in the same order of preference), else the barometer's
altitude differentiated and low-passed (``CLIMB_TAU_S``). ``--climb-source fused``: the
accelerometer's vertical specific force integrated at the sensor rate and pulled toward the
GPS climb rate at each fix (``controllers.estimator.ClimbFilter``, τ 0.5 s: PX4's EKF2 fuses
the IMU into its velocity the same way, in full), so the climb rate the altitude hold and the
FDI see is as fresh as the IMU, not held 0.1 s between GPS fixes; until the first fix the
climb rate of ``auto``.

Arming (preflight): the autopilot arms at the first frame that has a gyro, an attitude source
(accelerometer and gyro; ``truth``: ground truth) and an altitude source. Until then it says
what is missing at the first frame (STATUSTEXT CRITICAL "Preflight Fail: ..." to the
simulator, which relays it to its ground stations, and stderr), answers each frame disarmed as
PX4 does (controls 0, ``mode`` without SAFETY_ARMED, HEARTBEAT STANDBY) and does not step the
law; a source that appears later arms it then (said too).

A frame with a non-finite or missing value is not answered with a NaN: the law is not
stepped and the last command goes out again (counted).

``--fdi watch|supervise`` (or the scenario's ``[fdi] mode``): the motor FDI and the supervisor
of the UDP controller (``fdi_shell.py``, one shell) on what the autopilot sees: the attitude the
law flies on, the gyro's body rates, the altitude and climb rate above, at the frame rate; its
STATUSTEXT and NAMED_VALUE_FLOAT ``fdi_m1..4`` go to the simulator, and the HEARTBEAT says
MAV_STATE_EMERGENCY while a motor is declared failed.

Recorded (``--record-fd``, as ``quadftc run --px4`` starts it): the same per-step row to
``/controller/internals`` as the UDP controller's (``logrow.row_schema``), with
``attitude`` and ``error`` the *true* attitude (HIL_STATE_QUATERNION, asked for every frame when
recording) and its error against the reference, so a report measures the vehicle, not the
filter; what the law flew on is the row's extra field ``estimate`` (equal to ``attitude`` with
``--state truth``); with the FDI the rows' ``logrow.FDI_FIELDS`` too, their ``altitude_m`` the
truth's.
"""
from __future__ import annotations

import dataclasses
import json
import math
import struct
import sys
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ..controllers import estimator as est
from ..core import sensors as sn
from ..core import wire
from ..core.jit import entry
from ..sim import build_controller
from ..core.wire import (Observation, decode_motors, encode_motors, euler_rates,
                         quaternion_to_euler)
from ..scenario import load_scenario, resolve_scenario
from ..logrow import row_schema
from .node import NodeBase, exit_now, run_loop
from .transport import (FLUSH_BYTES, K_HELLO, K_ROW, K_ROWSCHEMA, TX, Endpoint, ParentWatch, Tap,
                        parse_url, prepare_stream_reader, statustext_messages, tap_from_args)

M = mavlink
SYSID, COMPID = 1, 1                    # PX4's defaults (MAV_SYS_ID, MAV_COMP_ID)
MODE = M.MAV_MODE_FLAG_SAFETY_ARMED | M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
DISARMED = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
FLAGS = M.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
HIL_ACTUATOR_CONTROLS = M.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
NO_CONTROLS = (0.0,) * 16
ABS_PRESSURE, PRESSURE_ALT = 1 << 9, 1 << 11     # HIL_SENSOR_UPDATED_FLAGS
GPS_FIX_3D = 3
CLIMB_TAU_S = 0.1   # low-pass of the barometer's differentiated altitude (no GPS, no truth)
ALT_SOURCES = ("auto", "baro", "gps", "truth")
CLIMB_SOURCES = ("auto", "fused")   # auto: the altitude source's; fused: IMU + GPS (above)
CLIMB_FUSE_TAU_S = 0.5
# --alt-source auto: altitude, and climb rate, sources in order of preference per --state
ALT_ORDER = {"estimate": ("baro", "gps", "truth"), "truth": ("truth", "baro", "gps")}
CLIMB_ORDER = {"estimate": ("gps", "baro", "truth"), "truth": ("truth", "gps", "baro")}
SOURCE_NAMES = {"baro": "barometer", "gps": "GPS", "truth": "ground truth"}


class Px4Autopilot(NodeBase):
    spin_s = 0.0   # lockstep busy-poll before blocking in each wait (controller --spin-us)

    def __init__(self, scenario, law: str, preset: str, url: str, state: str = "estimate",
                 alt_source: str = "auto", rate_hz: float | None = None, tau_s: float = 5.0,
                 quiet: bool = False, tap: Tap | None = None, record_internals: bool = True,
                 fdi: str = "off", climb_source: str = "auto"):
        kind, self.host, self.port = parse_url(url)
        if kind != "tcp":
            raise ValueError(f"--px4 wants tcp:HOST:PORT (the autopilot connects), got {url!r}")
        self.url = url
        from ..vehicle_file import sensor_model
        model = sensor_model(scenario.vehicle)
        if rate_hz is None:   # the vehicle file's sensor rate, as the simulator reads it too
            rate_hz = model.rate_hz(scenario.dt_s)
        # the magnetic model (PX4 looks the declination up in its world model from the GPS
        # position; ours is the vehicle file's field, which the simulator reads too)
        mn, me, _ = model.mag_field_ned_gauss
        self.declination = math.atan2(me, mn)
        self.dt = 1.0 / rate_hz
        self.dt_us = int(round(self.dt * 1e6))
        self.last_frame_us: int | None = None
        self.rate_warned = False
        sc = dataclasses.replace(scenario, dt_s=self.dt)
        self.fc = build_controller(sc, law, preset)
        self.law_name = law
        self.vehicle = self.fc.vehicle
        self.z0 = scenario.reference.altitude_m
        if alt_source not in ALT_SOURCES:
            raise ValueError(f"--alt-source must be one of {', '.join(ALT_SOURCES)}")
        self.state_source, self.alt_source, self.tau_s = state, alt_source, tau_s
        if climb_source not in CLIMB_SOURCES:
            raise ValueError(f"--climb-source must be one of {', '.join(CLIMB_SOURCES)}")
        self.climb_source = climb_source
        self.climb_filter = est.ClimbFilter(CLIMB_FUSE_TAU_S) if climb_source == "fused" \
            else None
        self.gps_fix = None          # (t_s, climb m/s up) of a fix not yet fused
        self.quiet = quiet
        self.tap = tap if tap is not None else Tap(None)
        # a row per answered frame when recording (the truth asked every frame for it)
        self.recording = self.tap.recording and record_internals
        # the motor FDI and supervisor on what the autopilot sees (link/fdi_shell.py, the UDP
        # controller's): the filter's attitude, the gyro's rates, the altitude source, at dt
        self.fdi = None
        if fdi != "off":
            from .fdi_shell import FdiShell
            self.fdi = FdiShell(self.vehicle, self.dt, fdi, self._say_now, controller=self.fc)
        self.schema = row_schema(self.fc.law.internals(), fdi=self.fdi is not None) + \
            [("estimate", 3)]
        self.row = struct.Struct("<%dd" % sum(n for _, n in self.schema))
        if self.tap.recording:
            self.tap.record(K_ROWSCHEMA, 0, json.dumps({"law": law, "preset": preset,
                                                        "fields": self.schema}).encode())
        self.ep: Endpoint | None = None
        self.stop = False
        self.watch = ParentWatch()   # exit with the parent (quadftc run), as the UDP controller
        self.handler_errors = 0
        self.filter = est.Filter()
        # per altitude source: its latest and first sample (m), its climb rate (m/s, up)
        self.alt: dict[str, float] = {}
        self.alt0: dict[str, float] = {}
        self.climb_of: dict[str, float] = {}
        self.baro_t: float | None = None
        self.seen: set[str] = set()   # "accel", "gyro", "mag", "baro", "gps", "truth"
        self.armed = False
        self.preflight_said = False
        self.alt_from: str | None = None     # the altitude source, chosen at arming
        self.gps_vel = None          # (vn, ve, vd) m/s, last fix
        self.gps_t = None
        self.a_ned = (0.0, 0.0, 0.0)
        self.truth = None
        self.truth_att = None
        self.frame_est = None        # the filter's state after this frame's update
        self.speed_map = self.vehicle.command_map == "speed"
        self.last_controls = encode_motors((self.vehicle.hover_u,) * len(self.vehicle.motors),
                                           self.vehicle.u_min, self.vehicle.u_max, self.speed_map)
        self.frames = self.steps = self.held = self.disarmed_frames = self.connections = 0
        self.out = AnswerBuffers(self.tap)
        prepare_stream_reader()
        self.next_hb = 0.0

    def log(self, text: str) -> None:
        if not self.quiet:
            print(f"autopilot[{self.law_name}]: {text}", file=sys.stderr, flush=True)

    def say(self, severity: int, text: str, ns: int) -> None:
        """STATUSTEXT to the simulator (which relays it to its ground stations) and stderr
        (even with --quiet: a refusal to arm is never silent)."""
        print(f"autopilot[{self.law_name}]: {text}", file=sys.stderr, flush=True)
        for m in statustext_messages(severity, text):
            self.ep.send(m, ns)

    def _say_now(self, severity: int, text: str) -> None:
        self.say(severity, text, self.frame_ns)

    frame_ns = 0   # sim time of the frame being answered (ns)

    # -- link -----------------------------------------------------------------------------
    def connect(self) -> bool:
        try:   # one try (the loop retries, and stays responsive to SIGTERM)
            self.ep = Endpoint(self.url, "sim_ctl", self.tap, SYSID, COMPID,
                               connect_timeout_s=0.0)
        except OSError:
            return False
        self.ep.spin_s = self.spin_s   # busy-poll before blocking, as the UDP controller
        self.connections += 1
        self.heartbeat()
        # ground truth: 5000 us as PX4 asks (it only logs it); every frame when the law flies
        # on it
        interval = self.dt_us if self.state_source == "truth" or self.recording else 5000
        self.ep.send(M.MAVLink_command_long_message(
            0, 0, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0, M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,
            interval, 0, 0, 0, 0, 0), 0)
        self.log(f"connected to the simulator at {self.host}:{self.port}")
        return True

    def heartbeat(self) -> None:
        self.next_hb = time.monotonic() + 1.0
        self.ep.send(M.MAVLink_heartbeat_message(
            M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4, MODE if self.armed else DISARMED, 0,
            M.MAV_STATE_STANDBY if not self.armed else M.MAV_STATE_EMERGENCY
            if self.fdi is not None and self.fdi.degraded else M.MAV_STATE_ACTIVE, 3), 0)
        if self.fdi is not None and self.armed:   # each motor's estimate, at 1 Hz wall
            for m in self.fdi.estimate_messages(self.frame_ns // 1_000_000):
                self.ep.send(m, self.frame_ns)

    # -- what the simulator sends --------------------------------------------------------
    def _alt_sample(self, src: str, alt_m: float) -> None:
        if src not in self.alt0:
            self.alt0[src] = alt_m
        self.alt[src] = alt_m
        self.seen.add(src)

    def on_gps(self, m) -> None:
        if m.fix_type < GPS_FIX_3D:
            return   # no 3D fix: no position, no velocity
        v = (m.vn / 100.0, m.ve / 100.0, m.vd / 100.0)
        t = m.time_usec * 1e-6
        if self.gps_vel is not None and t > self.gps_t:
            self.a_ned = tuple((a - b) / (t - self.gps_t) for a, b in zip(v, self.gps_vel))
        self.gps_vel, self.gps_t = v, t
        self.climb_of["gps"] = -v[2]
        self.gps_fix = (t, -v[2])
        self._alt_sample("gps", m.alt / 1000.0)

    def on_truth(self, m) -> None:
        q = m.attitude_quaternion
        if not (all(map(math.isfinite, q)) and any(q)):
            return   # not a usable attitude: no ground truth in this message
        self.truth = m
        self.truth_att = None   # (truth_attitude)
        self.climb_of["truth"] = -m.vz / 100.0
        self._alt_sample("truth", m.alt / 1000.0)

    def on_baro(self, m) -> None:
        """The barometer of a frame that flags it: pressure_alt, else abs_pressure (ISA)."""
        f = m.fields_updated
        if f & PRESSURE_ALT and math.isfinite(m.pressure_alt):
            alt = float(m.pressure_alt)
        elif f & ABS_PRESSURE and math.isfinite(m.abs_pressure) and m.abs_pressure > 0:
            alt = sn.pressure_altitude(m.abs_pressure)
        else:
            return
        t = m.time_usec * 1e-6
        if "baro" in self.alt and self.baro_t is not None and t > self.baro_t:
            v = (alt - self.alt["baro"]) / (t - self.baro_t)
            c = self.climb_of.get("baro", 0.0)
            self.climb_of["baro"] = c + min(1.0, (t - self.baro_t) / CLIMB_TAU_S) * (v - c)
        self.baro_t = t
        self._alt_sample("baro", alt)

    def estimate(self, m) -> None:
        """This frame's sensors into the sources and the filter (armed or not: the filter has
        converged by the time the autopilot arms)."""
        f = m.fields_updated
        self.frame_est = None
        acc = gyro = mag = None
        if f & sn.ACCEL_BITS == sn.ACCEL_BITS:
            acc = (m.xacc, m.yacc, m.zacc)
            self.seen.add("accel")
        if f & sn.GYRO_BITS == sn.GYRO_BITS:
            gyro = (m.xgyro, m.ygyro, m.zgyro)
            self.seen.add("gyro")
        if f & sn.MAG_BITS == sn.MAG_BITS:
            mag = (m.xmag, m.ymag, m.zmag)
            self.seen.add("mag")
        self.on_baro(m)
        if acc is None or gyro is None:
            return
        if not (all(map(math.isfinite, gyro)) and all(map(math.isfinite, acc))
                and (mag is None or all(map(math.isfinite, mag)))):
            return
        # the filter integrates Euler-angle rates: a rigid body's gyro reads body rates
        prop = euler_rates(self.filter.s[est.F_ROLL], self.filter.s[est.F_PITCH], *gyro) \
            if self.fc.const.body_rates else gyro
        self.frame_est = self.filter.update(prop, acc, mag, self.a_ned, self.dt, self.tau_s,
                                            self.declination)
        cf = self.climb_filter
        if cf is not None:
            f = self.frame_est
            c = cf.update(acc, f.roll, f.pitch, self.vehicle.gravity_m_s2, self.dt, self.gps_fix)
            self.gps_fix = None
            if cf.started:
                self.climb_of["fused"] = c

    # -- arming ---------------------------------------------------------------------------
    def altitude_choices(self) -> tuple[str, ...]:
        return ALT_ORDER[self.state_source] if self.alt_source == "auto" else (self.alt_source,)

    def missing(self) -> list[str]:
        """What keeps the autopilot from arming (empty: nothing)."""
        out = []
        if "gyro" not in self.seen:
            out.append("no gyro (body rates)")
        if self.state_source == "estimate" and "accel" not in self.seen:
            out.append("no accelerometer (attitude)")
        if self.state_source == "truth" and "truth" not in self.seen:
            out.append("no HIL_STATE_QUATERNION (attitude)")
        if not any(s in self.seen for s in self.altitude_choices()):
            out.append("no altitude source (" + ", ".join(
                {"baro": "no barometer flagged in HIL_SENSOR", "gps": "no HIL_GPS 3D fix",
                 "truth": "no HIL_STATE_QUATERNION"}[s] for s in self.altitude_choices()) + ")")
        return out

    def preflight(self, m) -> bool:
        """Armed (True), or not yet: said at the first frame, answered disarmed."""
        if self.armed:
            return True
        missing = self.missing()
        ns = m.time_usec * 1000
        if missing:
            if not self.preflight_said:
                self.preflight_said = True
                self.say(M.MAV_SEVERITY_CRITICAL, f"Preflight Fail: {'; '.join(missing)}: "
                         f"not arming (HIL_SENSOR fields_updated 0x{m.fields_updated:x})", ns)
            return False
        self.armed = True
        self.alt_from = next(s for s in self.altitude_choices() if s in self.seen)
        att = "ground truth" if self.state_source == "truth" else \
            "estimator, heading from " + ("magnetometer" if "mag" in self.seen
                                          else "gyro alone (no magnetometer)")
        text = f"armed at t={m.time_usec * 1e-6:.3f}s: attitude from {att}, altitude from " \
               f"{SOURCE_NAMES[self.alt_from]}, rates from gyro"
        if self.preflight_said:
            self.say(M.MAV_SEVERITY_NOTICE, text, ns)
        else:
            self.log(text)
        self.heartbeat()
        return True

    # -- what the law sees ----------------------------------------------------------------
    def climb(self) -> float:
        order = CLIMB_ORDER[self.state_source] if self.alt_source == "auto" else \
            (self.alt_from,)
        if self.climb_filter is not None:
            order = ("fused", *order)
        return next((self.climb_of[s] for s in order if s in self.climb_of), 0.0)

    def observation(self, m) -> Observation:
        t = m.time_usec * 1e-6
        if m.fields_updated & sn.GYRO_BITS != sn.GYRO_BITS:
            raise ValueError("a frame without gyro")
        gyro = (m.xgyro, m.ygyro, m.zgyro)
        if not all(map(math.isfinite, gyro)):
            raise ValueError("non-finite gyro")
        src = self.alt_from
        altitude = self.z0 + self.alt[src] - self.alt0[src]
        if self.state_source == "truth":
            att = self.truth_attitude()
        else:
            f = self.frame_est
            if f is None:
                raise ValueError("a frame without usable accelerometer and gyro")
            att = (f.roll, -f.pitch, -f.yaw)
        return Observation(t, att, self.law_rates(att[0], att[1], gyro[0], -gyro[1], -gyro[2]),
                           altitude, self.climb())

    def truth_attitude(self) -> tuple[float, float, float]:
        """The ground truth's attitude (paper frame), once per HIL_STATE_QUATERNION (the law's
        observation and the row both read it); ValueError for an unusable quaternion."""
        if self.truth_att is None:
            r, p, y = quaternion_to_euler(self.truth.attitude_quaternion)
            self.truth_att = (r, -p, -y)
        return self.truth_att

    def law_rates(self, phi, theta, p, q, r) -> tuple[float, float, float]:
        """Body rates (FLU) -> what the law takes: the paper's Euler-angle rates for the
        rigid-body plant (core.wire.euler_rates_), the rates as they are for Eq. 8's."""
        if self.fc.const.body_rates:
            return euler_rates(phi, theta, p, q, r)
        return (p, q, r)

    def on_sensor(self, m) -> None:
        if m.id != 0:
            return
        self.frames += 1
        if self.last_frame_us is not None and not self.rate_warned and \
                m.time_usec - self.last_frame_us not in (0, self.dt_us):
            self.rate_warned = True
            self.log(f"frames {m.time_usec - self.last_frame_us} us apart, the law runs with "
                     f"dt = {self.dt_us} us: give --rate-hz")
        self.last_frame_us = m.time_usec
        self.estimate(m)
        if not self.preflight(m):
            self.disarmed_frames += 1
            self.answer(m.time_usec, NO_CONTROLS, DISARMED)
            return
        self.frame_ns = m.time_usec * 1000
        try:
            obs = self.observation(m)
            u = self.fc.update(obs)
            controls = encode_motors(u, self.vehicle.u_min, self.vehicle.u_max, self.speed_map)
            if self.fdi is not None:
                st = self.fc.last
                controls = self.fdi.step(obs.t_s, (m.xgyro, -m.ygyro, -m.zgyro), obs.attitude,
                                         obs.altitude_m, obs.climb_m_s,
                                         self.fc.reference.altitude_m,
                                         (st.thrust, *st.torques), controls)   # FRD -> FLU
            if not all(map(math.isfinite, controls)):
                raise ValueError("non-finite command")
            self.last_controls = controls
            self.steps += 1
        except ValueError as e:
            self.held += 1
            if self.held <= 3:
                self.log(f"frame at t={m.time_usec * 1e-6:.3f}s: {e}; last command held")
            obs = None
        self.answer(m.time_usec, self.last_controls, MODE)
        if self.recording and obs is not None:
            v = self.vehicle
            self.record_row(m.time_usec, obs, decode_motors(self.last_controls, v.u_min,
                                                            v.u_max, speed=self.speed_map))

    def answer(self, time_usec: int, controls, mode: int) -> None:
        """The frame's HIL_ACTUATOR_CONTROLS out: framed, counted and recorded in one compiled
        call (``core.wire.controls_frame_into``) where the link reads its stream compiled too,
        else by pymavlink's path (``Endpoint.send_fields``)."""
        ep = self.ep
        ns = time_usec * 1000
        if ep.stream_reader() is None or time_usec >> 63:
            ep.send_fields(HIL_ACTUATOR_CONTROLS, (time_usec, controls, mode, FLAGS), ns)
            return
        tap, mav, out = ep.tap, ep.mav, self.out
        st = tap.st
        if st[wire.T_POS] >= FLUSH_BYTES:
            tap.flush()
        pos = int(st[wire.T_POS])
        out.c[:] = controls
        n = out.frame(out.tx, out.pay, mav.seq, mav.srcSystem, mav.srcComponent, time_usec,
                      out.c, mode, FLAGS, tap.block, st, tap.keep, ep.link, ns, time.time_ns())
        mav.seq = (mav.seq + 1) & 255
        if not ep.stream_send(out.txv[:n]):   # not sent: not recorded (Endpoint.send_bytes)
            tap.cut(pos, int(st[wire.T_POS]), ep.link, TX)

    def record_row(self, time_usec: int, obs: Observation, u) -> None:
        """The step's row (after the answer went out): the true attitude from this frame's
        HIL_STATE_QUATERNION (sent before the sensor frame), the estimate beside it."""
        h = self.truth
        if h is None or h.time_usec != time_usec:
            return   # no truth for this frame (a foreign simulator): no row
        att = self.truth_attitude()
        st = self.fc.last
        ref = st.reference
        err = [att[0] - ref[0], att[1] - ref[1], est.wrap(att[2] - ref[2])]   # as flight.py
        vals = [obs.t_s, *att, *ref, *err, *st.torques, st.thrust, *u]
        if self.fdi is not None:   # the altitude of the row: the truth, as its attitude
            vals.extend(self.fdi.row_values(self.z0 + h.alt / 1000.0 - self.alt0["truth"]))
        for vv in self.fc.law.internals().values():
            vals.extend(vv)
        vals.extend(obs.attitude)
        # binary: the recorder formats the JSON after the flight (controller_node.py's way)
        self.tap.record(K_ROW, time_usec * 1000, self.row.pack(*vals))

    def handle(self, m) -> None:
        t = m.get_type()
        if t == "HIL_SENSOR":
            self.on_sensor(m)
        elif t == "HIL_GPS":
            self.on_gps(m)
        elif t == "HIL_STATE_QUATERNION":
            self.on_truth(m)

    # -- the loop -------------------------------------------------------------------------
    def run(self) -> int:
        self.install_signals()
        try:
            while not self.stop and not self.watch.parent_gone():
                if self.ep is None or self.ep.sock is None:
                    if self.ep is not None:
                        self.log("simulator gone: reconnecting")
                        self.ep.close()
                        self.ep = None
                    if not self.connect():
                        time.sleep(0.05)
                    continue
                if time.monotonic() >= self.next_hb:
                    self.heartbeat()
                if not self.ep.wait(0.1):
                    continue
                for m in self.ep.recv(0):
                    try:
                        self.handle(m)
                    except Exception as e:   # never crash on input
                        self._handler_error(e)
                self.tap.maybe_flush(time.monotonic())
        finally:
            self.log(f"stopped: {self.frames} frames, {self.steps} law steps, {self.held} held, "
                     f"{self.disarmed_frames} disarmed")
            self.tap.close(self.stats())
            if self.ep is not None:
                self.ep.close()
        return 0

    def stats(self) -> dict:
        return {"process": "controller", "law": self.law_name, "mode": "px4",
                "state": self.state_source, "frames": self.frames, "steps": self.steps,
                "held": self.held, "disarmed": self.disarmed_frames,
                "armed": self.armed, "altitude_source": self.alt_from,
                "sensors": sorted(self.seen), "connections": self.connections,
                "handler_errors": self.handler_errors, "counts": self.tap.counts_by_name(),
                "gains": dict(self.fc.law.gains)}


class AnswerBuffers:
    """The answer's buffers, made once, and its compiled entry point."""

    def __init__(self, tap: Tap) -> None:
        self.tx, self.pay = np.zeros(wire.MAV_MAX_FRAME, np.uint8), np.zeros(256, np.uint8)
        self.txv = memoryview(self.tx)
        self.c = np.zeros(wire.N_CONTROLS)
        self.frame = entry(wire.controls_frame_into, self.tx, self.pay, 0, 0, 0, 0, self.c, 0, 0,
                           tap.block, tap.st, True, 0, 0, 0)


def main(args) -> int:
    from ..cliargs import fdi_of
    scenario = load_scenario(resolve_scenario(args.scenario))
    fdi = fdi_of(args, scenario.fdi)
    if args.rate_hz is not None and not (math.isfinite(args.rate_hz)
                                         and 1.0 <= args.rate_hz <= 10000.0):
        print("quadftc controller: --rate-hz must be in [1, 10000]", file=sys.stderr)
        return 2
    tap = tap_from_args(args, "quadftc controller --px4")
    try:
        node = Px4Autopilot(scenario, args.law, args.preset, args.px4, args.state,
                            args.alt_source, args.rate_hz, quiet=args.quiet, tap=tap,
                            record_internals=args.record_internals, fdi=fdi,
                            climb_source=args.climb_source)
    except ValueError as e:
        print(f"quadftc controller: {e}", file=sys.stderr)
        return 2
    node.spin_s = max(0.0, getattr(args, "spin_us", 0.0)) * 1e-6   # quadftc run's --spin-us
    tap.record(K_HELLO, 0, json.dumps({"process": "controller",
                                       "urls": {"sim": args.px4}}).encode())
    tap.flush()
    print(f"READY px4={args.px4}", flush=True)
    return exit_now(run_loop(node, "autopilot"), getattr(args, "record_fd", None) is not None)
