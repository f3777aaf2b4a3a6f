"""The simulated vehicle: Eq. 8 plus saturation, faults and disturbances. No I/O, no clock.

``Plant.step(u)`` takes the four motor commands as the controller sent them, refuses them if
any is not finite (the last good command is held instead, and counted), saturates them to the
motor range, applies each motor's loss of effectiveness, mixes them into (U_T, U_φ, U_θ, U_ψ)
with the *plant's* geometry and integrates one RK4 step.
"""
from __future__ import annotations

import math

from .dynamics import PlantParams, make_stepper
from .faults import Disturbance, FaultState
from .vehicle import Mixer, Vehicle


class Plant:
    def __init__(self, vehicle: Vehicle, dt: float, disturbance: Disturbance | None = None,
                 initial_attitude=(0.0, 0.0, 0.0), altitude_m: float = 0.0):
        self.vehicle = vehicle
        self.params = PlantParams.from_vehicle(vehicle)
        self.mixer = Mixer(vehicle)
        self.dt = float(dt)
        self._step = make_stepper(self.params, self.dt)
        self.disturbance = disturbance or Disturbance()
        self.faults = FaultState(len(vehicle.motors))
        self.step_index = 0
        self.rejected_commands = 0
        hover = vehicle.hover_u
        self.last_u = (hover,) * len(vehicle.motors)
        self.applied_u = self.last_u
        self.state = [0.0, 0.0, float(altitude_m), *map(float, initial_attitude),
                      0.0, 0.0, 0.0, 0.0, 0.0, 0.0]

    @property
    def t(self) -> float:
        return self.step_index * self.dt

    @property
    def time_usec(self) -> int:
        return int(round(self.step_index * self.dt * 1e6))

    def accept(self, u) -> bool:
        """Take a motor command for the next step; a non-finite one is refused and counted."""
        if u is None or len(u) != len(self.last_u) or not all(math.isfinite(v) for v in u):
            self.rejected_commands += 1
            return False
        self.last_u = tuple(float(v) for v in u)
        return True

    def step(self, u=None) -> list[float]:
        """Advance one step with command ``u`` (or the last accepted one if ``u`` is None)."""
        if u is not None:
            self.accept(u)
        sat = self.mixer.saturate(self.last_u)
        self.applied_u = tuple(self.faults.apply(sat))
        w = self.mixer.forward(self.applied_u)
        zeta = self.disturbance.zeta(self.t)
        self.state = self._step(self.state, w, zeta)
        self.step_index += 1
        return self.state

    def specific_force_z(self) -> float:
        """Thrust per unit mass along body z (m/s²), for HIL_STATE_QUATERNION's zacc."""
        return self.mixer.forward(self.applied_u)[0] / self.params.mass_kg
