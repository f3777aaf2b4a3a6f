"""Six-degree-of-freedom dynamics of Eq. 8, integrated with fixed-step RK4.

State (12 floats, paper frame, z up):
    [x, y, z, φ, θ, ψ, x', y', z', φ', θ', ψ']
As in the paper, the attitude equations are written in Euler-angle rates (φ', θ', ψ' stand in
for the body rates p, q, r; the paper's small-angle model). Inputs are the wrench actually produced
by the rotors, (U_T, U_φ, U_θ, U_ψ), after faults and saturation, and the disturbance
accelerations ζ1..ζ6 of Eq. 8 (ζ4..ζ6 are the paper's d_k of Eq. 10). Both are held constant over
a step (zero-order hold), as a digital controller and a sampled disturbance would be.

Plain floats and :mod:`math` on purpose: for 12 states, numpy's per-call overhead costs more
than the arithmetic, and this runs 4 times per step at 1 kHz.
"""
from __future__ import annotations

from dataclasses import dataclass
from math import cos, sin

from .vehicle import Vehicle


@dataclass(frozen=True)
class PlantParams:
    """What Eq. 8 needs: the *plant's* mass, inertia and drag (which may differ from the model)."""
    mass_kg: float
    gravity_m_s2: float
    inertia_kg_m2: tuple[float, float, float]
    drag: tuple[float, float, float, float, float, float]

    @classmethod
    def from_vehicle(cls, v: Vehicle) -> "PlantParams":
        return cls(v.mass_kg, v.gravity_m_s2, v.inertia_kg_m2, v.drag)


def derivative(s, w, zeta, p: PlantParams) -> list[float]:
    """Right-hand side of Eq. 8. ``s`` state, ``w`` = (U_T, U_φ, U_θ, U_ψ), ``zeta`` = ζ1..ζ6."""
    _, _, _, phi, th, psi, vx, vy, vz, dphi, dth, dpsi = s
    ut, uphi, uth, upsi = w
    m, g = p.mass_kg, p.gravity_m_s2
    i1, i2, i3 = p.inertia_kg_m2
    k1, k2, k3, k4, k5, k6 = p.drag
    cphi, sphi, cth, sth, cpsi, spsi = cos(phi), sin(phi), cos(th), sin(th), cos(psi), sin(psi)
    return [
        vx, vy, vz, dphi, dth, dpsi,
        (ut * (cphi * sth * cpsi + sphi * spsi) - k1 * vx) / m + zeta[0],
        (ut * (cphi * sth * spsi - sphi * cpsi) - k2 * vy) / m + zeta[1],
        -g + (ut * cphi * cth - k3 * vz) / m + zeta[2],
        (uphi + (i2 - i3) * dth * dpsi - k4 * dphi) / i1 + zeta[3],
        (uth + (i3 - i1) * dphi * dpsi - k5 * dth) / i2 + zeta[4],
        (upsi + (i1 - i2) * dphi * dth - k6 * dpsi) / i3 + zeta[5],
    ]


def rk4_step(s, w, zeta, p: PlantParams, dt: float) -> list[float]:
    """One classical Runge-Kutta step of Eq. 8 with ``w`` and ``zeta`` held over the step."""
    h2 = dt / 2
    k1 = derivative(s, w, zeta, p)
    k2 = derivative([a + h2 * b for a, b in zip(s, k1)], w, zeta, p)
    k3 = derivative([a + h2 * b for a, b in zip(s, k2)], w, zeta, p)
    k4 = derivative([a + dt * b for a, b in zip(s, k3)], w, zeta, p)
    h6 = dt / 6
    return [a + h6 * (b + 2 * c + 2 * d + e) for a, b, c, d, e in zip(s, k1, k2, k3, k4)]
