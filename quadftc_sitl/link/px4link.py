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

The link has one peer at a time (a second connection waits in the backlog); a peer that
disconnects is lost (failsafe, as on UDP) and a new connection resumes the flight. The noise
draws come from one generator seeded by the vehicle file's ``[sensors] seed``: over TCP in
lockstep a flight is deterministic for a seed.
"""
from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ..core import sensors as sn
from ..core.wire import finite_f32
from ..sim import vehicle_observation
from ..vehicle_file import sensor_model
from . import guard as link_guard
from . import signing
from .transport import Endpoint, Tap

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
        self.last_frame: list = []       # the messages of the frame being waited for
        self.frame_sock = None           # the connection it went out on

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
        n = self.rng.standard_normal(sn.N_IMU_DRAWS)
        thrust = plant.mixer.forward(plant.applied_u)[0]
        imu = self.sensors.imu_frame(plant.arrays.x, thrust, plant.params.mass_kg,
                                     plant.params.drag, n)
        # finite float32 whatever the vehicle does (a tumbling vehicle's gyro included)
        f = [finite_f32(v) for v in (*imu.acc, *imu.gyro, *imu.mag, imu.abs_pressure_hpa, 0.0,
                                     imu.pressure_alt_m, imu.temperature_c)]
        out = [M.MAVLink_hil_sensor_message(t_us, *f, sn.ALL_BITS, 0)]
        if t_us >= self.next_gps_us:
            self.next_gps_us = t_us + self.gps_every_us
            g = self.sensors.gps_frame(plant.arrays.x,
                                       self.rng.standard_normal(sn.N_GPS_DRAWS))
            out.append(M.MAVLink_hil_gps_message(
                t_us, 3, g.lat, g.lon, g.alt, 30, 40, g.vel, g.vn, g.ve, g.vd, g.cog, 10, 0, 0))
        if self.gt_interval_us >= 0 and t_us >= self.next_gt_us:
            self.next_gt_us = t_us + self.gt_interval_us
            out.append(M.MAVLink_hil_state_quaternion_message(
                *vehicle_observation(plant).fields()))
        # GPS and ground truth first: the sensor frame is what the autopilot answers
        self.last_frame = out[1:] + out[:1]
        self._send_frame(t_us)
        self.frames += 1
        return t_us

    def _send_frame(self, t_us: int) -> None:
        self.frame_sock = self.ep.sock
        self.ep.send_together(self.last_frame, t_us * 1000)

    def resend(self, t_us) -> None:
        """TCP loses nothing on a connection; a frame sent to a peer that has since gone is
        sent again, the same bytes' content, to the one that replaced it (no new noise draws:
        the flight stays what it would have been)."""
        if self.ep.sock is not None and self.ep.sock is not self.frame_sock:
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
