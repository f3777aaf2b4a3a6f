"""The vehicle: Table 1 parameters, motor geometry, and the mixer of Eq. 7 derived from it.

The body frame is the paper's: x forward, y left, z up (FLU), Euler angles φ, θ, ψ (ZYX).
A rotor at (x_i, y_i) with thrust ``K_th u_i`` along +z gives roll torque ``y_i K_th u_i`` and
pitch torque ``-x_i K_th u_i`` (r × F); a rotor spinning clockwise seen from above pushes the
body counter-clockwise, so its yaw torque is ``+K_d u_i`` (and ``-K_d u_i`` for counter-clockwise).
The 4×4 mixer ``[U_T, U_φ, U_θ, U_ψ] = A u`` (Eq. 7) and its inverse both come from that one
description, never typed in twice.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..config import ConfigError, load_toml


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
        return replace(self, inertia_kg_m2=(i1 * scale, i2 * scale, i3 * scale))


class Mixer:
    """Eq. 7 and its inverse as plain-float code (this runs every step, at 1 kHz)."""

    def __init__(self, vehicle: Vehicle):
        a = vehicle.mixer_matrix()
        # singular or nearly: judged on the rows scaled to 1, not on det(A), whose size is
        # only that of the coefficients (Gazebo's are ~1e-6: det ~1e-22 for a sound geometry)
        rows = a / np.maximum(np.abs(a).max(axis=1, keepdims=True), 1e-300)
        if not np.isfinite(rows).all() or np.linalg.cond(rows) > 1e8:
            raise ConfigError(f"vehicle {vehicle.name}: motor geometry gives a singular mixer")
        self.A = tuple(tuple(float(v) for v in row) for row in a)
        self.A_inv = tuple(tuple(float(v) for v in row) for row in np.linalg.inv(a))
        self.u_min, self.u_max = vehicle.u_min, vehicle.u_max
        # Largest torque magnitude each axis can make inside the motor range: a bound on commands.
        span = self.u_max - self.u_min
        self.torque_limit = tuple(sum(abs(c) for c in self.A[k]) * span / 2 for k in (1, 2, 3))

    def forward(self, u) -> tuple[float, float, float, float]:
        """Motor commands u_1..u_4 -> (U_T, U_φ, U_θ, U_ψ)."""
        u1, u2, u3, u4 = u
        (a, b, c, d), (e, f, g, h), (i, j, k, l), (m, n, o, p) = self.A
        return (a * u1 + b * u2 + c * u3 + d * u4, e * u1 + f * u2 + g * u3 + h * u4,
                i * u1 + j * u2 + k * u3 + l * u4, m * u1 + n * u2 + o * u3 + p * u4)

    def inverse(self, wrench) -> tuple[float, float, float, float]:
        """(U_T, U_φ, U_θ, U_ψ) -> motor commands u_1..u_4, not yet saturated."""
        w1, w2, w3, w4 = wrench
        (a, b, c, d), (e, f, g, h), (i, j, k, l), (m, n, o, p) = self.A_inv
        return (a * w1 + b * w2 + c * w3 + d * w4, e * w1 + f * w2 + g * w3 + h * w4,
                i * w1 + j * w2 + k * w3 + l * w4, m * w1 + n * w2 + o * w3 + p * w4)

    def saturate(self, u) -> tuple[float, float, float, float]:
        lo, hi = self.u_min, self.u_max
        return tuple(lo if v < lo else hi if v > hi else v for v in u)


def load_vehicle(path: str | Path) -> Vehicle:
    """Read and validate a vehicle TOML file (see ``vehicles/nguyen2020.toml``)."""
    t, text = load_toml(path)
    name = t.string("name")
    mass = t.table("mass")
    inertia = t.table("inertia")
    rotor = t.table("rotor")
    drag = t.table("drag")
    v = dict(
        name=name,
        mass_kg=mass.number("mass_kg", lo=0, lo_open=True),
        gravity_m_s2=mass.number("gravity_m_s2", 9.81, lo=0, lo_open=True),
        inertia_kg_m2=(inertia.number("ixx_kg_m2", lo=0, lo_open=True),
                       inertia.number("iyy_kg_m2", lo=0, lo_open=True),
                       inertia.number("izz_kg_m2", lo=0, lo_open=True)),
        rotor_inertia_kg_m2=inertia.number("rotor_inertia_kg_m2", 0.0, lo=0),
        arm_length_m=rotor.number("arm_length_m", lo=0, lo_open=True),
        thrust_coefficient=rotor.number("thrust_coefficient", lo=0, lo_open=True),
        drag_coefficient=rotor.number("drag_coefficient", lo=0, lo_open=True),
        u_min=rotor.number("u_min", 0.0, lo=0),
        u_max=rotor.number("u_max", lo=0, lo_open=True),
        command_map=rotor.string("command", "thrust", choices=("thrust", "speed")),
        drag=tuple(drag.number(k, 0.0, lo=0) for k in
                   ("k1_N_s_m", "k2_N_s_m", "k3_N_s_m",
                    "k4_N_m_s_rad", "k5_N_m_s_rad", "k6_N_m_s_rad")),
    )
    for sub in (mass, inertia, rotor, drag):
        sub.done()
    motors = []
    for mt in t.tables("motor"):
        motors.append(Motor(id=mt.integer("id", lo=1, hi=4), x_m=mt.number("x_m"),
                            y_m=mt.number("y_m"), spin=mt.string("spin", choices=("cw", "ccw"))))
        mt.done()
    t.raw("sensors", None)   # the sensor model's table: read by core.sensors.sensor_model
    t.done()
    if sorted(m.id for m in motors) != [1, 2, 3, 4]:
        raise ConfigError(f"{path}: key 'motor': needs exactly four motors with ids 1, 2, 3, 4 "
                          f"(got {[m.id for m in motors]})")
    if v["u_max"] <= v["u_min"]:
        raise ConfigError(f"{path}: key 'rotor.u_max': must be greater than rotor.u_min")
    motors.sort(key=lambda m: m.id)
    veh = Vehicle(motors=tuple(motors), source=text, **v)
    Mixer(veh)  # refuse a singular geometry here, where the file is named
    return veh


DEFAULT_VEHICLE = Path(__file__).resolve().parents[2] / "vehicles" / "nguyen2020.toml"
