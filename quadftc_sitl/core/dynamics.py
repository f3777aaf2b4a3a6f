"""Six-degree-of-freedom dynamics of Eq. 8, integrated with fixed-step RK4 (compiled).

State (12 floats, paper frame, z up; named indices below):
    [x, y, z, φ, θ, ψ, x', y', z', φ', θ', ψ']
As in the paper, the attitude equations are written in Euler-angle rates (φ', θ', ψ' stand in
for the body rates p, q, r; the paper's small-angle model; docs/derivations.md, "Plant and
frames"). Inputs are the wrench actually produced by the rotors, w = (U_T, U_φ, U_θ, U_ψ), after
faults and saturation, and the disturbance accelerations ζ1..ζ6 of Eq. 8 (ζ4..ζ6 are the paper's
d_k of Eq. 10). Both are held constant over a step (zero-order hold), as a digital controller and
a sampled disturbance would be.
"""
from __future__ import annotations

from math import cos, sin
from typing import NamedTuple

import numpy as np

from .jit import njit

N_STATE = 12
X, Y, Z, PHI, THETA, PSI, VX, VY, VZ, DPHI, DTHETA, DPSI = range(N_STATE)


class PlantParams(NamedTuple):
    """What Eq. 8 needs: the *plant's* mass, inertia and drag (which may differ from the model)."""
    mass_kg: float
    gravity_m_s2: float
    inertia_kg_m2: tuple[float, float, float]
    drag: tuple[float, float, float, float, float, float]

    @classmethod
    def from_vehicle(cls, v) -> "PlantParams":
        return cls(float(v.mass_kg), float(v.gravity_m_s2),
                   tuple(float(i) for i in v.inertia_kg_m2), tuple(float(k) for k in v.drag))


@njit
def derivative_into(s, w, zeta, p, out):
    """Right-hand side of Eq. 8 into ``out``: ``s`` state, ``w`` = (U_T, U_φ, U_θ, U_ψ),
    ``zeta`` = ζ1..ζ6, ``p`` :class:`PlantParams`."""
    m, g = p.mass_kg, p.gravity_m_s2
    i1, i2, i3 = p.inertia_kg_m2
    k1, k2, k3, k4, k5, k6 = p.drag
    phi, th, psi = s[PHI], s[THETA], s[PSI]
    vx, vy, vz = s[VX], s[VY], s[VZ]
    dphi, dth, dpsi = s[DPHI], s[DTHETA], s[DPSI]
    ut = w[0]
    cphi, sphi, cth, sth, cpsi, spsi = cos(phi), sin(phi), cos(th), sin(th), cos(psi), sin(psi)
    out[X], out[Y], out[Z] = vx, vy, vz
    out[PHI], out[THETA], out[PSI] = dphi, dth, dpsi
    out[VX] = (ut * (cphi * sth * cpsi + sphi * spsi) - k1 * vx) / m + zeta[0]
    out[VY] = (ut * (cphi * sth * spsi - sphi * cpsi) - k2 * vy) / m + zeta[1]
    out[VZ] = -g + (ut * cphi * cth - k3 * vz) / m + zeta[2]
    out[DPHI] = (w[1] + (i2 - i3) * dth * dpsi - k4 * dphi) / i1 + zeta[3]
    out[DTHETA] = (w[2] + (i3 - i1) * dphi * dpsi - k5 * dth) / i2 + zeta[4]
    out[DPSI] = (w[3] + (i1 - i2) * dphi * dth - k6 * dpsi) / i3 + zeta[5]


@njit
def rk4_into(s, w, zeta, p, dt, work):
    """One classical Runge-Kutta step of Eq. 8 on ``s`` in place, ``w`` and ``zeta`` held over
    the step. ``work`` is (5, 12) scratch: the four stage slopes and the stage state."""
    k1, k2, k3, k4, st = work[0], work[1], work[2], work[3], work[4]
    h2 = dt / 2.0
    derivative_into(s, w, zeta, p, k1)
    for i in range(N_STATE):
        st[i] = s[i] + h2 * k1[i]
    derivative_into(st, w, zeta, p, k2)
    for i in range(N_STATE):
        st[i] = s[i] + h2 * k2[i]
    derivative_into(st, w, zeta, p, k3)
    for i in range(N_STATE):
        st[i] = s[i] + dt * k3[i]
    derivative_into(st, w, zeta, p, k4)
    h6 = dt / 6.0
    for i in range(N_STATE):
        s[i] = s[i] + h6 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])


def _f64(v, n: int, what: str) -> np.ndarray:
    a = np.ascontiguousarray(v, dtype=np.float64)
    if a.shape != (n,):
        raise ValueError(f"{what}: need {n} numbers, got shape {a.shape}")
    return a


def derivative(s, w, zeta, p: PlantParams) -> np.ndarray:
    """Eq. 8's 12 derivatives for state ``s``, wrench ``w`` and disturbance ``zeta``."""
    out = np.empty(N_STATE)
    derivative_into(_f64(s, N_STATE, "state"), _f64(w, 4, "wrench"), _f64(zeta, 6, "zeta"),
                    p, out)
    return out


def rk4_step(s, w, zeta, p: PlantParams, dt: float) -> np.ndarray:
    """One RK4 step of Eq. 8 (a new state; ``s`` is not changed)."""
    x = _f64(s, N_STATE, "state").copy()
    rk4_into(x, _f64(w, 4, "wrench"), _f64(zeta, 6, "zeta"), p, float(dt),
             np.empty((5, N_STATE)))
    return x
