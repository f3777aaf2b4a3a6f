"""The desired attitude X_d(t) with its first two derivatives (needed by every law: X_d', X_d'').

Each axis is a sum of sines, ``offset + Σ A sin(2π f t + phase)``, so the derivatives are exact.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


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
        x, dx, ddx = self.offset_rad, 0.0, 0.0
        for s in self.sines:
            w = 2 * math.pi * s.frequency_hz
            a = w * t + s.phase_rad
            sa, ca = math.sin(a), math.cos(a)
            x += s.amplitude_rad * sa
            dx += s.amplitude_rad * w * ca
            ddx -= s.amplitude_rad * w * w * sa
        return x, dx, ddx


@dataclass(frozen=True)
class AttitudeReference:
    """Roll, pitch, yaw references (paper frame) and the altitude the thrust loop holds."""
    roll: AxisReference
    pitch: AxisReference
    yaw: AxisReference
    altitude_m: float = 0.0

    def at(self, t: float):
        """((φd, θd, ψd), (φd', θd', ψd'), (φd'', θd'', ψd''))."""
        r, p, y = self.roll.at(t), self.pitch.at(t), self.yaw.at(t)
        return (r[0], p[0], y[0]), (r[1], p[1], y[1]), (r[2], p[2], y[2])


class HoldReference:
    """A constant attitude (from SET_ATTITUDE_TARGET): zero derivatives."""

    def __init__(self, attitude, altitude_m: float):
        self.attitude = tuple(float(a) for a in attitude)
        self.altitude_m = altitude_m

    def at(self, t: float):
        return self.attitude, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
