"""The vehicle: Table 1 parameters, motor geometry, and the mixer of Eq. 7 derived from it.

The body frame is the paper's: x forward, y left, z up (FLU), Euler angles φ, θ, ψ (ZYX).
A rotor at (x_i, y_i) with thrust ``K_th u_i`` along +z gives roll torque ``y_i K_th u_i`` and
pitch torque ``-x_i K_th u_i`` (r × F); a rotor spinning clockwise seen from above pushes the
body counter-clockwise, so its yaw torque is ``+K_d u_i`` (and ``-K_d u_i`` for counter-clockwise).
The 4×4 mixer ``[U_T, U_φ, U_θ, U_ψ] = A u`` (Eq. 7) and its inverse both come from that one
description, never typed in twice. Reading a vehicle file is not the core's business: see
``quadftc_sitl/vehicle_file.py``. This module loads without numba (``quadftc report``
rebuilds a scenario); the compiled mixing steps are in ``vehicle_jit.py``.
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


class SingularMixerError(ValueError):
    """A motor geometry whose mixer (Eq. 7) cannot be inverted."""


@dataclass(frozen=True)
class Motor:
    id: int
    x_m: float
    y_m: float
    spin: str  # "cw" or "ccw", seen from above


@dataclass(frozen=True)
class Vehicle:
    name: str
    mass_kg: float
    gravity_m_s2: float
    inertia_kg_m2: tuple[float, float, float]      # I1, I2, I3
    rotor_inertia_kg_m2: float
    arm_length_m: float
    thrust_coefficient: float                      # K_th
    drag_coefficient: float                        # K_d
    u_min: float
    u_max: float
    drag: tuple[float, float, float, float, float, float]  # K1..K6
    motors: tuple[Motor, ...]
    source: str = ""                               # file text, kept for the flight record
    # How a HIL_ACTUATOR_CONTROLS value c in [0, 1] maps to u: "thrust" (u linear in c: the
    # paper's vehicle, PX4's SIH) or "speed" (the rotor speed sqrt(u) linear in c, u ~ ω²:
    # Gazebo's motor model). core.wire.encode_motors / decode_motors.
    command_map: str = "thrust"
    # The rotors' first-order lag on u (τ u̇_rotor = u - u_rotor); 0 = none, the paper's vehicle.
    # core.plant.rotor_lag_into
    rotor_time_constant_s: float = 0.0
    # The controller's lag compensator (controllers/flight.py, lag_compensate_into): lead-lag
    # (τ s + 1)/(a τ s + 1) with a = this; 1 = none. Used only when rotor_time_constant_s > 0.
    lag_lead_ratio: float = 0.1
    # Which plant flies this vehicle: "paper" (Eq. 8, core/dynamics.py) or "rigid_body"
    # (core/rigid_body.py). Vehicle file or scenario ``[plant] model``.
    plant_model: str = "paper"
    # Products of inertia I_xy, I_xz, I_yz (I = [[Ixx, -Ixy, -Ixz], ...]); rigid body only
    inertia_products_kg_m2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    # The rigid body's rotor lag on the rotor speed, spinning up and down (None: the symmetric
    # rotor_time_constant_s for both)
    rotor_time_constant_up_s: float | None = None
    rotor_time_constant_down_s: float | None = None

    def rotor_time_constants_s(self) -> tuple[float, float]:
        """(τ_up, τ_down) of the rigid body's rotors."""
        up, down = self.rotor_time_constant_up_s, self.rotor_time_constant_down_s
        tau = self.rotor_time_constant_s
        return (tau if up is None else up), (tau if down is None else down)

    # -- Eq. 7 ---------------------------------------------------------------------------
    def mixer_matrix(self) -> np.ndarray:
        """A with [U_T, U_φ, U_θ, U_ψ]ᵀ = A u (Eq. 7), derived from motor positions and spins."""
        kth, kd = self.thrust_coefficient, self.drag_coefficient
        cols = []
        for m in self.motors:
            yaw = kd if m.spin == "cw" else -kd
            cols.append([kth, m.y_m * kth, -m.x_m * kth, yaw])
        return np.array(cols, dtype=float).T

    @property
    def hover_u(self) -> float:
        return self.mass_kg * self.gravity_m_s2 / (len(self.motors) * self.thrust_coefficient)

    def with_inertia_scale(self, scale: float) -> "Vehicle":
        """The same vehicle with every moment of inertia multiplied by ``scale`` (model mismatch)."""
        i1, i2, i3 = self.inertia_kg_m2
        p1, p2, p3 = self.inertia_products_kg_m2
        return replace(self, inertia_kg_m2=(i1 * scale, i2 * scale, i3 * scale),
                       inertia_products_kg_m2=(p1 * scale, p2 * scale, p3 * scale))


class Mixer:
    """Eq. 7 and its inverse (``A``, ``A_inv`` as float64 arrays for the compiled steps)."""

    def __init__(self, vehicle: Vehicle):
        a = vehicle.mixer_matrix()
        # singular or nearly: judged on the rows scaled to 1, not on det(A), whose size is
        # only that of the coefficients (Gazebo's are ~1e-6: det ~1e-22 for a sound geometry)
        rows = a / np.maximum(np.abs(a).max(axis=1, keepdims=True), 1e-300)
        if not np.isfinite(rows).all() or np.linalg.cond(rows) > 1e8:
            raise SingularMixerError(
                f"vehicle {vehicle.name}: motor geometry gives a singular mixer")
        self.A = np.ascontiguousarray(a, dtype=np.float64)
        self.A_inv = np.ascontiguousarray(np.linalg.inv(a), dtype=np.float64)
        self.u_min, self.u_max = float(vehicle.u_min), float(vehicle.u_max)
        # Largest torque magnitude each axis can make inside the motor range: a bound on commands.
        span = self.u_max - self.u_min
        self.torque_limit = tuple(float(np.abs(self.A[k]).sum()) * span / 2 for k in (1, 2, 3))

    def _mix(self, a, v) -> tuple[float, float, float, float]:
        from .vehicle_jit import mix_into
        out = np.empty(4)
        mix_into(a, np.asarray(v, dtype=np.float64), out)
        return tuple(out.tolist())

    def forward(self, u) -> tuple[float, float, float, float]:
        """Motor commands u_1..u_4 -> (U_T, U_φ, U_θ, U_ψ)."""
        return self._mix(self.A, u)

    def inverse(self, wrench) -> tuple[float, float, float, float]:
        """(U_T, U_φ, U_θ, U_ψ) -> motor commands u_1..u_4, not yet saturated."""
        return self._mix(self.A_inv, wrench)

    def saturate(self, u) -> tuple[float, ...]:
        from .vehicle_jit import saturate_into
        out = np.empty(len(u))
        saturate_into(np.asarray(u, dtype=np.float64), self.u_min, self.u_max, out)
        return tuple(out.tolist())

