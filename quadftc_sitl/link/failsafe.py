"""The vehicle's failsafe: is the controller alive, and what the motors get when it is not.

No frame from the controller for ``timeout_s`` (``--ctl-timeout-ms``, 0.5 s wall): lost. In
lockstep the simulation then holds (nothing is integrated without an answer); in real time the
last command is held for those 0.5 s like any late answer, then every motor gets
:meth:`ControllerWatch.failsafe_command` (hover thrust m g / 4 K_th, zero commanded torque).
HEARTBEAT ``system_status`` says it: CRITICAL while holding in lockstep, EMERGENCY while flying
on the failsafe command in real time. A controller that talks again: back (ACTIVE).
"""
from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

M = mavlink
LOST, BACK = "lost", "back"


class ControllerWatch:
    def __init__(self, vehicle, timeout_s: float = 0.5):
        self.timeout_s = float(timeout_s)
        self.lost = False
        self.losses = 0
        self.reconnects = 0
        self.failsafe_u = (vehicle.hover_u,) * len(vehicle.motors)

    def update(self, silent_s: float) -> str | None:
        """``silent_s``: wall time since the controller's last frame. LOST / BACK on a change."""
        if not self.lost and silent_s > self.timeout_s:
            self.lost = True
            self.losses += 1
            return LOST
        if self.lost and silent_s <= self.timeout_s:
            self.lost = False
            self.reconnects += 1
            return BACK
        return None

    def failsafe_command(self) -> tuple[float, ...]:
        """Hover thrust on every motor: zero commanded torque (with a faulty motor the vehicle
        will still tilt and drift: a simulator failsafe, not a recovery)."""
        return self.failsafe_u

    def system_status(self, lockstep: bool) -> int:
        if self.lost:
            return M.MAV_STATE_CRITICAL if lockstep else M.MAV_STATE_EMERGENCY
        return M.MAV_STATE_ACTIVE

    def stats(self) -> dict:
        return {"ctl_losses": self.losses, "ctl_reconnects": self.reconnects}
