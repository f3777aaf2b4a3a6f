"""The vehicle as a PX4-style simulator (jMAVSim / Gazebo's side of PX4's simulator protocol).

``quadftc vehicle --px4 [tcpin:127.0.0.1:4560]``: the vehicle listens on TCP; the autopilot
(PX4 SITL's ``simulator_mavlink``, or ``quadftc controller --px4``) connects and sends its
HEARTBEAT first; nothing is simulated before it. Then, per sensor frame (every
``1 / (imu_rate_hz dt)``-th plant step, ``[sensors] imu_rate_hz`` of the vehicle file: 250 Hz
as PX4 = every 4th step at 1 kHz; none given: every step, the rate the laws' gains were chosen
for), of simulated time:

* HIL_SENSOR, ``id`` 0, ``time_usec`` = simulated time (PX4 sets its lockstep clock from it),
  ``fields_updated`` = accel | gyro | mag | baro groups (0x1BFF: bits 0-8, 9 abs_pressure,
  11 pressure_alt, 12 temperature), body FRD, m/s², rad/s, gauss, hPa (``core.sensors``);
* HIL_GPS at ``gps_rate_hz`` (10 Hz): fix 3D, 10 satellites, eph/epv 0.3 m/0.4 m;
* HIL_STATE_QUATERNION (ground truth, ``core.wire.encode_state``) at the interval the
  autopilot asks with MAV_CMD_SET_MESSAGE_INTERVAL (PX4 asks 5000 µs; default: every frame),
  answered COMMAND_ACK;
* the frame's answer is the autopilot's HIL_ACTUATOR_CONTROLS: the first one with
  ``time_usec`` >= the frame's (PX4 stamps it with its clock, which lockstep set to the
  frame's time); its ``controls[0..n)`` drive the plant for the frame's steps, held.

On a link without a key the frames are built, framed and recorded by compiled code
(:class:`FastFrames`; docs/protocol.md, "On the wire"), byte for byte what the pymavlink
messages above would be.

The link has one peer at a time (a second connection waits in the backlog); a peer that
disconnects is lost (failsafe, as on UDP) and a new connection resumes the flight. The noise
draws come from one generator seeded by the vehicle file's ``[sensors] seed``: over TCP in
lockstep a flight is deterministic for a seed.
"""
from __future__ import annotations

import math
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ..core import plant as core_plant
from ..core import sensors as sn
from ..core import wire
from ..core.jit import entry
from ..core.wire import finite_f32
from ..sim import vehicle_observation
from ..vehicle_file import sensor_model
from . import guard as link_guard
from . import signing
from .fastmav import FAST
from .transport import FLUSH_BYTES, TX, Endpoint, Tap, prepare_stream_reader

M = mavlink
HEARTBEAT_S = 1.0


class Px4SimLink:
    def __init__(self, url: str, tap: Tap, sysid: int, compid: int, key: bytes | None,
                 plant, dt: float):
        self.ep = Endpoint(url, "sim", tap, sysid, compid)
        if self.ep.kind != "tcpin":
            raise ValueError(f"--px4 wants a tcpin: URL (the simulator listens), got {url!r}")
        link_guard.install(self.ep, link_guard.Guard(
            signing.Verifier(key) if key is not None else None, require_all=key is not None),
            key)
        self.plant = plant
        self.model = sensor_model(plant.vehicle)
        self.rng = np.random.default_rng(self.model.seed)
        self.dt = dt
        self.sensors = sn.SensorFrames(self.model, dt)
        self.every = max(1, int(round(1.0 / (self.model.rate_hz(dt) * dt))))
        self.gps_every_us = int(round(1e6 / self.model.gps_rate_hz))
        self.next_gps_us = 0
        self.gt_interval_us = 0          # 0: with every frame; -1: off
        self.next_gt_us = 0
        self.next_heartbeat = 0.0
        self.ever_connected = False
        self.frames = 0
        self.last_frame: list = []       # the frames (bytes) of the frame being waited for
        self.frame_sock = None           # the connection it went out on
        self.n_imu, self.n_gps = np.zeros(sn.N_IMU_DRAWS), np.zeros(sn.N_GPS_DRAWS)
        # the frame built, framed and recorded in one compiled call where the link is plain
        # (no key: signing is pymavlink's; QUADFTC_SIM_CODEC=pymavlink: all pymavlink)
        self.fast = FastFrames(self, plant) if FAST and key is None and tap.fast else None
        if self.fast is not None:
            prepare_stream_reader()

    @property
    def url(self) -> str:
        return self.ep.url

    @property
    def connected(self) -> bool:
        """A peer has connected at least once (lost afterwards = failsafe, as on UDP)."""
        if self.ep.sock is not None:
            self.ever_connected = True
        return self.ever_connected

    def frame_due(self, step_index: int) -> bool:
        return step_index % self.every == 0

    def send_state(self, plant):
        """HIL_SENSOR (+ HIL_GPS, HIL_STATE_QUATERNION when due) for the current step."""
        t_us = plant.time_usec
        rng = self.rng
        rng.standard_normal(out=self.n_imu)
        gps_due = t_us >= self.next_gps_us
        if gps_due:
            self.next_gps_us = t_us + self.gps_every_us
            rng.standard_normal(out=self.n_gps)
        truth_due = self.gt_interval_us >= 0 and t_us >= self.next_gt_us
        if truth_due:
            self.next_gt_us = t_us + self.gt_interval_us
        if self.fast is None or not self.fast.send(plant, t_us, gps_due, truth_due):
            self._send_messages(plant, t_us, gps_due, truth_due)
        self.frames += 1
        return t_us

    def _send_messages(self, plant, t_us: int, gps_due: bool, truth_due: bool) -> None:
        """The frame as pymavlink messages (a signed link, ``QUADFTC_SIM_CODEC=pymavlink``, a
        state the compiled frame declines): the same fields, the same draws."""
        thrust = plant.mixer.forward(plant.applied_u)[0]
        imu = self.sensors.imu_frame(plant.arrays.x, thrust, plant.params.mass_kg,
                                     plant.params.drag, self.n_imu)
        # finite float32 whatever the vehicle does (a tumbling vehicle's gyro included)
        f = [finite_f32(v) for v in (*imu.acc, *imu.gyro, *imu.mag, imu.abs_pressure_hpa, 0.0,
                                     imu.pressure_alt_m, imu.temperature_c)]
        out = [M.MAVLink_hil_sensor_message(t_us, *f, sn.ALL_BITS, 0)]
        if gps_due:
            g = self.sensors.gps_frame(plant.arrays.x, self.n_gps)
            out.append(M.MAVLink_hil_gps_message(
                t_us, sn.GPS_FIX_TYPE, g.lat, g.lon, g.alt, sn.GPS_EPH_CM, sn.GPS_EPV_CM, g.vel,
                g.vn, g.ve, g.vd, g.cog, sn.GPS_SATELLITES, 0, 0))
        if truth_due:
            out.append(M.MAVLink_hil_state_quaternion_message(
                *vehicle_observation(plant).fields()))
        # GPS and ground truth first: the sensor frame is what the autopilot answers
        self.last_frame = [self.ep.pack(m) for m in out[1:] + out[:1]]
        self._send_frame(t_us)

    def _send_frame(self, t_us: int) -> None:
        self.frame_sock = self.ep.sock
        self.ep.send_frames(self.last_frame, t_us * 1000)

    def resend(self, t_us) -> None:
        """TCP loses nothing on a connection; a frame sent to a peer that has since gone is
        sent again, the same bytes, to the one that replaced it (no new noise draws: the
        flight stays what it would have been)."""
        if self.ep.sock is not None and self.ep.sock is not self.frame_sock:
            if self.last_frame is None:
                self.last_frame = self.fast.frames()
            self._send_frame(t_us)

    def answers(self, m, awaited_us: int) -> bool:
        return m.time_usec >= awaited_us

    def handle(self, m, node) -> bool:
        """The autopilot's commands on the sim link (SET_MESSAGE_INTERVAL of the ground truth);
        True if handled here."""
        if m.get_type() != "COMMAND_LONG":
            return False
        ok = M.MAV_RESULT_UNSUPPORTED
        if m.command == M.MAV_CMD_SET_MESSAGE_INTERVAL and \
                m.param1 == M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION and math.isfinite(m.param2):
            us = m.param2   # µs; 0 the default (every frame), -1 off
            self.gt_interval_us = 0 if us == 0 else (-1 if us < 0 else int(us))
            self.next_gt_us = 0
            ok = M.MAV_RESULT_ACCEPTED
        self.ep.send(M.MAVLink_command_ack_message(m.command, ok, 0, 0, m.get_srcSystem(),
                                                   m.get_srcComponent()), node.sim_ns)
        return True

    def heartbeat(self, now: float, msg, sim_ns: int) -> None:
        if now >= self.next_heartbeat and self.ep.sock is not None:
            self.next_heartbeat = now + HEARTBEAT_S
            self.ep.send(msg, sim_ns)

    def silent_s(self, now: float) -> float | None:
        if not self.ever_connected:
            return None
        return now - self.ep.last_rx

    def close(self) -> None:
        self.ep.close()


_U64 = (1 << 64) - 1
HIL_ACTUATOR_CONTROLS = wire.HIL_ACTUATOR_CONTROLS_ID


class FastFrames:
    """The lockstep frames of the PX4 link, each way in one compiled call on buffers made
    once: the sensor frame out (``core.sensors.sensor_frame_into``: the sensors sampled from
    the plant with the draws the shell made, HIL_GPS / HIL_STATE_QUATERNION / HIL_SENSOR framed
    one after another, each counted and recorded in the tap's block) in one send, and the
    answer in (the stream read by ``core.wire.take_frames`` up to the first
    HIL_ACTUATOR_CONTROLS; the awaited one flown by ``core.plant.vehicle_apply``). Whatever else
    comes goes to the vehicle's general path as messages, as :meth:`Endpoint.recv` gives them."""

    def __init__(self, link: Px4SimLink, plant) -> None:
        self.link = link
        self.ep = link.ep
        self.u = np.zeros(4)
        self.tx = np.zeros(3 * wire.MAV_MAX_FRAME, np.uint8)
        self.txv = memoryview(self.tx)
        self.accel, self.imu = np.zeros(3), np.zeros(sn.N_IMU_OUT)
        self.fix = np.zeros(sn.N_GPS_OUT, np.int64)
        self.v, self.g = np.zeros(wire.N_SENSOR_FLOATS), np.zeros(wire.N_GPS_FIELDS, np.int64)
        self.f, self.i = np.zeros(7), np.zeros(wire.N_INTS, np.int64)
        self.one, self.pay = np.zeros(wire.MAV_MAX_FRAME, np.uint8), np.zeros(256, np.uint8)
        self.n = 0
        tap = self.ep.tap
        self._frame = entry(sn.sensor_frame_into, plant.const, plant.arrays,
                            link.sensors.const, link.n_imu, link.n_gps, True, True, 0, 0, 0, 0,
                            *self._arrays(), tap.block, tap.st, True, 0, 0, 0)
        self._apply = entry(core_plant.vehicle_apply, plant.const, plant.arrays, 0,
                            np.zeros((1, wire.N_ROW_FLOATS))[0], self.u)

    def _arrays(self):
        return (self.accel, self.imu, self.fix, self.v, self.g, self.f, self.i, self.one,
                self.pay, self.tx)

    def send(self, plant, t_us: int, gps_due: bool, truth_due: bool) -> bool:
        """The frame out; False (nothing done) for no connection or a state the compiled
        frame declines: the caller's pymavlink path then does as it always did."""
        ep, link = self.ep, self.link
        if ep.sock is None:
            return False
        tap, mav = ep.tap, ep.mav
        st = tap.st
        if st[wire.T_POS] >= FLUSH_BYTES:
            tap.flush()
        pos = int(st[wire.T_POS])
        ns = t_us * 1000
        n, nf = self._frame(plant.const, plant.arrays, link.sensors.const, link.n_imu,
                            link.n_gps, gps_due, truth_due, t_us, mav.seq, mav.srcSystem,
                            mav.srcComponent, *self._arrays(), tap.block, st, tap.keep, ep.link,
                            ns, time.time_ns())
        if not n:
            return False
        mav.seq = (mav.seq + nf) & 255
        self.n = n
        link.last_frame = None   # (in tx: :meth:`frames`)
        link.frame_sock = ep.sock
        if not ep.stream_send(self.txv[:n]):   # not sent: not recorded (Endpoint.send_frames)
            tap.cut(pos, int(st[wire.T_POS]), ep.link, TX)
            st[wire.T_COUNTS + 2 * ep.link + TX] -= nf - 1
        return True

    def frames(self) -> list[bytes]:
        """The last frame's MAVLink frames, as bytes (to send again to a new peer)."""
        out, pos = [], 0
        while pos < self.n:
            k = int(self.tx[pos + 1]) + wire.MAV_HEADER_LEN + 2
            out.append(self.tx[pos:pos + k].tobytes())
            pos += k
        return out

    def receive(self, plant, awaited_us: int, sim_ns: int):
        """Read the stream until the answer to ``awaited_us`` (the first HIL_ACTUATOR_CONTROLS
        with ``time_usec`` >= it, px4link's rule) comes first in what is there: flown, True;
        or until there are other messages before it (returned, a list: the caller's general
        path takes them, and the answer among them); [] if nothing (more) is there."""
        ep = self.ep
        if ep.sock is None:   # no connection: a new one is taken there (the frame resent)
            return ep.recv(sim_ns)
        reader = ep.stream_reader()
        tap = ep.tap
        out: list = []
        for _ in range(64):
            rows = reader.take(tap, ep.link, sim_ns, HIL_ACTUATOR_CONTROLS) \
                if reader.end > reader.start else 0
            if not rows:
                if out or ep.sock is None or not ep.stream_read(reader):
                    break
                continue
            if rows == 1 and not out and reader.kinds[0] == HIL_ACTUATOR_CONTROLS and \
                    int(reader.ints[0, wire.R_TIME]) & _U64 >= awaited_us:
                if not self._apply(plant.const, plant.arrays, plant.step_index, reader.vals[0],
                                   self.u):
                    plant.rejected_commands += 1   # outside [0, 1] or NaN: the last one held
                plant.step_index += 1
                return True
            msgs: list = []
            reader.row_messages(ep, sim_ns, rows, msgs)
            out.extend(ep.accepted(msgs))
        return out
