"""The simulated vehicle: Eq. 8 plus saturation, faults and disturbances. No I/O, no clock.

``Plant.step(u)`` takes the four motor commands as the controller sent them, refuses them if
any is not finite (the last good command is held instead, and counted), then the compiled
:func:`plant_step` saturates them to the motor range, applies each motor's loss of
effectiveness, mixes them into (U_T, U_φ, U_θ, U_ψ) with the *plant's* geometry (Eq. 7) and
integrates one RK4 step of Eq. 8. ``Plant`` is the Python shell; the in-process flight loop calls
the same compiled function on the same arrays.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .dynamics import N_STATE, PlantParams, rk4_into
from .faults import Disturbance, DisturbanceConst, FaultState, apply_loss_into, zeta_into
from .jit import entry, njit
from .vehicle import Mixer, Vehicle, mix_into, saturate_into


class PlantConst(NamedTuple):
    """Everything fixed about the plant, as the compiled step reads it."""
    params: PlantParams
    A: np.ndarray               # Eq. 7 of the plant's own geometry
    u_min: float
    u_max: float
    dt: float
    disturbance: DisturbanceConst


class PlantArrays(NamedTuple):
    """The plant's mutable state and scratch (float64 arrays, changed in place)."""
    x: np.ndarray               # (12,) Eq. 8 state
    last_u: np.ndarray          # (4,) the command in force (last accepted)
    applied: np.ndarray         # (4,) what the rotors made of it after saturation and faults
    loss: np.ndarray            # (4,) per-motor loss of effectiveness
    rk: np.ndarray              # (5, 12) RK4 scratch
    wrench: np.ndarray          # (4,)
    zeta: np.ndarray            # (6,)


@njit
def plant_step(c, a, step_index):
    """Step ``step_index`` -> ``step_index + 1`` with the command ``a.last_u``: saturate, faults,
    Eq. 7, ζ(t) of Eq. 8, RK4."""
    saturate_into(a.last_u, c.u_min, c.u_max, a.applied)
    apply_loss_into(a.applied, a.loss, a.applied)
    mix_into(c.A, a.applied, a.wrench)
    zeta_into(c.disturbance, step_index * c.dt, a.zeta)
    rk4_into(a.x, a.wrench, a.zeta, c.params, c.dt, a.rk)


@njit
def specific_force_z(c, applied):
    """Thrust per unit mass along body z (m/s²), for HIL_STATE_QUATERNION's zacc."""
    ut = c.A[0, 0] * applied[0]
    for j in range(1, 4):
        ut += c.A[0, j] * applied[j]
    return ut / c.params.mass_kg


@njit
def time_usec_of(step_index, dt):
    """Simulated time of step ``step_index`` in whole µs (round half to even, as Python)."""
    return round(step_index * dt * 1e6)


class Plant:
    def __init__(self, vehicle: Vehicle, dt: float, disturbance: Disturbance | None = None,
                 initial_attitude=(0.0, 0.0, 0.0), altitude_m: float = 0.0):
        self.vehicle = vehicle
        self.params = PlantParams.from_vehicle(vehicle)
        self.mixer = Mixer(vehicle)
        self.dt = float(dt)
        self.disturbance = disturbance or Disturbance()
        self.const = PlantConst(self.params, self.mixer.A, self.mixer.u_min, self.mixer.u_max,
                                self.dt, self.disturbance.const())
        self.faults = FaultState(len(vehicle.motors))
        n = len(vehicle.motors)
        x = np.zeros(N_STATE)
        x[2] = float(altitude_m)
        x[3:6] = [float(a) for a in initial_attitude]
        hover = np.full(n, vehicle.hover_u)
        self.arrays = PlantArrays(x, hover, hover.copy(), self.faults.loss,
                                  np.zeros((5, N_STATE)), np.zeros(4), np.zeros(6))
        self.step_index = 0
        self.rejected_commands = 0
        # the argument types are the same for every Plant: one lookup per process
        self._step = entry(plant_step, self.const, self.arrays, 0, key=Plant)
        self._sfz = entry(specific_force_z, self.const, self.arrays.applied, key=Plant)

    @property
    def state(self) -> list[float]:
        return self.arrays.x.tolist()

    @property
    def last_u(self) -> tuple[float, ...]:
        return tuple(self.arrays.last_u.tolist())

    @property
    def applied_u(self) -> tuple[float, ...]:
        return tuple(self.arrays.applied.tolist())

    @property
    def t(self) -> float:
        return self.step_index * self.dt

    @property
    def time_usec(self) -> int:
        return int(round(self.step_index * self.dt * 1e6))

    def accept(self, u) -> bool:
        """Take a motor command for the next step; a non-finite one is refused and counted."""
        last = self.arrays.last_u
        try:
            ok = u is not None and len(u) == len(last) and all(math.isfinite(v) for v in u)
        except TypeError:
            ok = False
        if not ok:
            self.rejected_commands += 1
            return False
        last[:] = [float(v) for v in u]
        return True

    def step(self, u=None) -> list[float]:
        """Advance one step with command ``u`` (or the last accepted one if ``u`` is None)."""
        if u is not None:
            self.accept(u)
        self._step(self.const, self.arrays, self.step_index)
        self.step_index += 1
        return self.state

    def specific_force_z(self) -> float:
        """Thrust per unit mass along body z (m/s²), for HIL_STATE_QUATERNION's zacc."""
        return self._sfz(self.const, self.arrays.applied)
