"""The desired attitude X_d(t) with its first two derivatives (needed by every law: X_d', X_d'').

Each axis is a sum of sines, ``offset + Σ A sin(2π f t + phase)``, so the derivatives are exact.
For the compiled steps a reference is two arrays (:meth:`arrays`): the three offsets, and one row
(axis, amplitude, frequency, phase) per sine; ``reference_jit.reference_into`` (compiled)
evaluates them. This module loads without numba (``quadftc report`` rebuilds a scenario).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _at(ref, t: float):
    from .reference_jit import reference_into
    out = np.empty(9)
    offsets, sines = ref.arrays()
    reference_into(offsets, sines, float(t), out)
    o = out.tolist()
    return tuple(o[0:3]), tuple(o[3:6]), tuple(o[6:9])


@dataclass(frozen=True)
class Sine:
    amplitude_rad: float
    frequency_hz: float
    phase_rad: float = 0.0


@dataclass(frozen=True)
class AxisReference:
    offset_rad: float = 0.0
    sines: tuple[Sine, ...] = ()

    def at(self, t: float) -> tuple[float, float, float]:
        r = AttitudeReference(self, AxisReference(), AxisReference())
        x, dx, ddx = _at(r, t)
        return x[0], dx[0], ddx[0]


@dataclass(frozen=True)
class AttitudeReference:
    """Roll, pitch, yaw references (paper frame) and the altitude the thrust loop holds."""
    roll: AxisReference
    pitch: AxisReference
    yaw: AxisReference
    altitude_m: float = 0.0

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        axes = (self.roll, self.pitch, self.yaw)
        offsets = np.array([float(a.offset_rad) for a in axes])
        rows = [(k, s.amplitude_rad, s.frequency_hz, s.phase_rad)
                for k, a in enumerate(axes) for s in a.sines]
        sines = np.array(rows, dtype=np.float64).reshape(len(rows), 4)
        return offsets, sines

    def at(self, t: float):
        """((φd, θd, ψd), (φd', θd', ψd'), (φd'', θd'', ψd''))."""
        return _at(self, t)


class HoldReference:
    """A constant attitude (from SET_ATTITUDE_TARGET): zero derivatives."""

    def __init__(self, attitude, altitude_m: float):
        self.attitude = tuple(float(a) for a in attitude)
        self.altitude_m = altitude_m

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.attitude), np.zeros((0, 4))

    def at(self, t: float):
        return _at(self, t)
