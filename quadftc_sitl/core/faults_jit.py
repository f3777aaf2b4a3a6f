"""The compiled per-step parts of the fault model (``faults.py`` holds its data): what the
rotors make of their commands under a loss of effectiveness, a motor's loss set, and ζ of Eq. 8.
"""
from __future__ import annotations

import math

import numpy as np

from .faults import N_MOTORS, check_fault
from .jit import njit


@njit
def apply_loss_into(u, loss, out):
    """What the rotors really make of the (already saturated) commands: (1 - loss_i) u_i."""
    for i in range(u.shape[0]):
        out[i] = u[i] * (1.0 - loss[i])


@njit
def set_loss(loss, motor, value):
    """Motor ``motor`` (1-based; 0 = every motor) to ``value`` (checked by the caller)."""
    if motor == 0:
        for i in range(loss.shape[0]):
            loss[i] = value
    else:
        loss[motor - 1] = value


class FaultState:
    """The current loss of effectiveness of each motor (``loss``: a float64 array the plant's
    compiled step reads)."""

    def __init__(self, n: int = N_MOTORS):
        self.loss = np.zeros(n)

    def set(self, motor: int, loss: float) -> None:
        """Set motor ``motor`` (1-based; 0 = every motor) to ``loss``; 0 clears it."""
        check_fault(motor, loss)
        set_loss(self.loss, motor, float(loss))

    def clear(self, motor: int = 0) -> None:
        self.set(motor, 0.0)

    def apply(self, u) -> list[float]:
        """What the rotors really make of the (already saturated) commands ``u``."""
        out = np.empty(len(self.loss))
        apply_loss_into(np.asarray(u, dtype=np.float64), self.loss, out)
        return out.tolist()

    def snapshot(self) -> tuple[float, ...]:
        return tuple(self.loss.tolist())


@njit
def zeta_into(d, t_s, out):
    """ζ1..ζ6 of Eq. 8 at ``t_s``: translational terms zero, ζ4..ζ6 = d_k(t) of Eq. 10."""
    w = 2 * math.pi * d.frequency_hz * t_s
    out[0] = out[1] = out[2] = 0.0
    for k in range(3):
        out[3 + k] = d.offset_rad_s2[k] + d.amplitude_rad_s2[k] * math.sin(w + d.phase_rad[k])
