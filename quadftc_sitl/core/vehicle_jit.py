"""The compiled mixer steps (``vehicle.py`` holds the vehicle and :class:`~.vehicle.Mixer`):
Eq. 7 as a 4×4 product, and the motor range."""
from __future__ import annotations

from .jit import njit


@njit
def mix_into(a, v, out):
    """out = a v for a 4×4 matrix: Eq. 7 forward (a = A, v = u) or inverse (a = A⁻¹, v = wrench)."""
    for i in range(4):
        acc = a[i, 0] * v[0]
        for j in range(1, 4):
            acc += a[i, j] * v[j]
        out[i] = acc


@njit
def saturate_into(u, lo, hi, out):
    """Each motor command clamped to the motor range [lo, hi]."""
    for i in range(u.shape[0]):
        v = u[i]
        out[i] = lo if v < lo else hi if v > hi else v
