"""The motor FDI and the degraded-mode supervisor inside a controller process (docs/fdi.md).

One shell for both controllers: ``quadftc controller`` on the sim link (``controller_node.py``,
on HIL_STATE_QUATERNION) and the PX4-style autopilot (``px4_autopilot.py``, on what it sees: its
estimator's attitude, the gyro's rates, its altitude source). Per step, after the law answered:
the FDI is fed the commands sent the step before (saturated, as the plant got them), the body
rates, attitude, altitude and climb rate; with ``supervise`` a declared motor's degraded mode
replaces the law's commands (controllers/spin.py ``Supervisor``). What a ground station is told:
a STATUSTEXT CRITICAL at a detection, WARNING when the loss passes the motor's full-attitude
bound (relaxed hover), NOTICE at a clearing (through ``say``); each motor's estimate as
NAMED_VALUE_FLOAT ``fdi_m1`` .. ``fdi_m4`` (:meth:`estimate_messages`, the node sends them at
1 Hz wall); the node's HEARTBEAT says MAV_STATE_EMERGENCY while :attr:`degraded`. The row's
FDI fields (``logrow.FDI_FIELDS``) come from :meth:`row_values`.
"""
from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from ..core.wire import decode_motors, encode_motors
from ..logrow import fdi_values

M = mavlink
WHAT = {1: "reallocating around it", 2: "relaxed hover, yaw free"}


class FdiShell:
    def __init__(self, vehicle, dt: float, mode: str, say, controller=None):
        """``mode``: watch or supervise; ``say(severity, text)``: a STATUSTEXT out;
        ``controller``: the node's FlightController (its yaw reference is reset at a hand-back
        from the relaxed hover, controllers/spin.py)."""
        from ..controllers.spin import Supervisor
        self.v, self.say, self.dt, self.mode = vehicle, say, dt, mode
        self.controller = controller
        self.speed = vehicle.command_map == "speed"
        self.sup = Supervisor(vehicle, dt, act=mode == "supervise", controller=controller)
        self.u_prev = [vehicle.hover_u] * len(vehicle.motors)
        self.seen = ((0.0, 0.0, 0.0), 0.0)   # the FDI's last body rates and altitude
        self.last_mode = 0
        self.next_report = 0.0

    def reset(self) -> None:
        """A new flight: nothing declared, the observers from rest."""
        self.__init__(self.v, self.dt, self.mode, self.say, self.controller)

    @property
    def degraded(self) -> bool:
        return self.sup.fdi.motor != 0

    def step(self, t: float, rates_flu, attitude, altitude_m: float, climb_m_s: float,
             z_ref: float, wrench, controls):
        """The commands to send: the law's ``controls`` (encoded, as on the wire) or the
        degraded mode's in their place."""
        v, sup = self.v, self.sup
        self.seen = (tuple(rates_flu), altitude_m)
        u, ev = sup.step(t, self.u_prev, rates_flu, attitude, altitude_m, climb_m_s, z_ref,
                         wrench)
        if u is not None:
            controls = encode_motors(tuple(u), v.u_min, v.u_max, self.speed)
        self.u_prev = decode_motors(controls, v.u_min, v.u_max, speed=self.speed)
        f = sup.fdi
        if ev > 0:
            self.say(M.MAV_SEVERITY_CRITICAL,
                     f"FDI: motor {ev} failed, loss {f.loss:.2f} since t={f.onset_s:.3f}s; "
                     f"{WHAT.get(sup.mode, 'watching only')}")
        elif ev < 0:
            self.say(M.MAV_SEVERITY_NOTICE,
                     f"FDI: motor {-ev} recovered at t={t:.3f}s; "
                     + ("de-spinning, then nominal control" if sup.mode == 3
                        else "nominal control"))
        if sup.mode == 2 and self.last_mode != 2:
            m = f.motor
            self.say(M.MAV_SEVERITY_WARNING,
                     f"FDI: motor {m} loss {f.loss:.2f} past its full-attitude bound "
                     f"{sup.bounds[m]:.2f}: relaxed hover, yaw free")
        self.last_mode = sup.mode
        return controls

    def row_values(self, altitude_m: float | None = None) -> list[float]:
        """The row's FDI fields; ``altitude_m``: the row's altitude if not the FDI's (--px4
        records the truth)."""
        rates, z = self.seen
        return fdi_values(self.sup, rates, z if altitude_m is None else altitude_m)

    def estimate_messages(self, ms: int) -> list:
        """Each motor's single-motor loss estimate, NAMED_VALUE_FLOAT fdi_m1 .. fdi_m4."""
        return [M.MAVLink_named_value_float_message(ms & 0xFFFFFFFF, f"fdi_m{i + 1}".encode(),
                                                    float(e))
                for i, e in enumerate(self.sup.fdi.estimates())]
