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
    return make_stepper(p, dt)(s, w, zeta)


def make_stepper(p: PlantParams, dt: float):
    """A fast RK4 stepper ``step(state, w, zeta) -> state`` for fixed plant and step.

    The same arithmetic as :func:`derivative`, with the constants bound once and the four
    stages unrolled: this is the plant's hot loop. ``tests/test_core.py`` checks it against
    scipy's DOP853 integrating :func:`derivative`.
    """
    inv_m, g = 1.0 / p.mass_kg, p.gravity_m_s2
    i1, i2, i3 = p.inertia_kg_m2
    k1, k2, k3, k4, k5, k6 = p.drag
    a23, a31, a12 = (i2 - i3) / i1, (i3 - i1) / i2, (i1 - i2) / i3
    b1, b2, b3 = 1.0 / i1, 1.0 / i2, 1.0 / i3
    c4, c5, c6 = k4 / i1, k5 / i2, k6 / i3
    h2, h6 = dt / 2.0, dt / 6.0

    def acc(phi, th, psi, vx, vy, vz, dphi, dth, dpsi, ut, tx, ty, tz, z):
        cphi, sphi, cth, sth = cos(phi), sin(phi), cos(th), sin(th)
        cpsi, spsi = cos(psi), sin(psi)
        return ((ut * (cphi * sth * cpsi + sphi * spsi) - k1 * vx) * inv_m + z[0],
                (ut * (cphi * sth * spsi - sphi * cpsi) - k2 * vy) * inv_m + z[1],
                -g + (ut * cphi * cth - k3 * vz) * inv_m + z[2],
                tx * b1 + a23 * dth * dpsi - c4 * dphi + z[3],
                ty * b2 + a31 * dphi * dpsi - c5 * dth + z[4],
                tz * b3 + a12 * dphi * dth - c6 * dpsi + z[5])

    def step(s, w, z):
        x, y, zz, phi, th, psi, vx, vy, vz, dphi, dth, dpsi = s
        ut, tx, ty, tz = w
        # stage 1
        a1 = acc(phi, th, psi, vx, vy, vz, dphi, dth, dpsi, ut, tx, ty, tz, z)
        # stage 2: state + h/2 k1
        v2 = (vx + h2 * a1[0], vy + h2 * a1[1], vz + h2 * a1[2],
              dphi + h2 * a1[3], dth + h2 * a1[4], dpsi + h2 * a1[5])
        a2 = acc(phi + h2 * dphi, th + h2 * dth, psi + h2 * dpsi, *v2, ut, tx, ty, tz, z)
        v3 = (vx + h2 * a2[0], vy + h2 * a2[1], vz + h2 * a2[2],
              dphi + h2 * a2[3], dth + h2 * a2[4], dpsi + h2 * a2[5])
        a3 = acc(phi + h2 * v2[3], th + h2 * v2[4], psi + h2 * v2[5], *v3, ut, tx, ty, tz, z)
        v4 = (vx + dt * a3[0], vy + dt * a3[1], vz + dt * a3[2],
              dphi + dt * a3[3], dth + dt * a3[4], dpsi + dt * a3[5])
        a4 = acc(phi + dt * v3[3], th + dt * v3[4], psi + dt * v3[5], *v4, ut, tx, ty, tz, z)
        v1 = (vx, vy, vz, dphi, dth, dpsi)
        pos = (x, y, zz, phi, th, psi)
        # positions' derivatives are the velocities of each stage
        new_pos = [pos[i] + h6 * (v1[i] + 2.0 * v2[i] + 2.0 * v3[i] + v4[i]) for i in range(6)]
        new_vel = [v1[i] + h6 * (a1[i] + 2.0 * a2[i] + 2.0 * a3[i] + a4[i]) for i in range(6)]
        return new_pos + new_vel

    return step
