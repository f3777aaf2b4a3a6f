"""The whole flight controller: one attitude law, the shared altitude hold, and the mixer.

Attitude is the paper's subject, but the vehicle must not fall: every law gets the same thrust
loop, so a comparison differs only in attitude control. Altitude hold (our addition, not the
paper's):
    U_T = m (g + k_p (z_d - z) - k_d z') / (cos φ cos θ)
with the tilt compensation clamped at cos φ cos θ >= 0.5. The torques and U_T go through the
inverse mixer of Eq. 7 (from the controller's vehicle model) and are saturated to the motor range.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from ..core.vehicle import Mixer, Vehicle
from ..core.wire import Observation
from .base import AttitudeLaw, wrap_pi


@dataclass
class AltitudeHold:
    kp: float = 4.0     # 1/s², natural frequency 2 rad/s
    kd: float = 4.0     # 1/s, critically damped

    def thrust(self, mass: float, g: float, z_ref: float, z: float, vz: float,
               phi: float, theta: float) -> float:
        tilt = max(math.cos(phi) * math.cos(theta), 0.5)
        return mass * (g + self.kp * (z_ref - z) - self.kd * vz) / tilt


@dataclass
class Step:
    """One controller step: what it commanded and why (for logs and figures)."""
    motors: tuple[float, float, float, float]
    torques: tuple[float, float, float]
    thrust: float
    reference: tuple[float, float, float]
    error: tuple[float, float, float]


class FlightController:
    """Observation -> motor commands. Pure: no clock, no socket; the time comes with the state."""

    def __init__(self, law: AttitudeLaw, vehicle: Vehicle, reference,
                 altitude: AltitudeHold | None = None):
        self.law = law
        self.vehicle = vehicle
        self.mixer = Mixer(vehicle)
        self.reference = reference
        self.altitude = altitude or AltitudeHold()
        self.last: Step | None = None

    def reset(self) -> None:
        self.law.reset()
        self.last = None

    def update(self, obs: Observation) -> tuple[float, float, float, float]:
        xd, xd_dot, xd_ddot = self.reference.at(obs.t_s)
        tau = self.law.update(obs.t_s, obs.attitude, obs.rates, xd, xd_dot, xd_ddot)
        v = self.vehicle
        ut = self.altitude.thrust(v.mass_kg, v.gravity_m_s2, self.reference.altitude_m,
                                  obs.altitude_m, obs.climb_m_s, obs.attitude[0], obs.attitude[1])
        u = self.mixer.saturate(self.mixer.inverse((ut, *tau)))
        att = obs.attitude
        err = (att[0] - xd[0], att[1] - xd[1], wrap_pi(att[2] - xd[2]))  # yaw wraps at ±π
        self.last = Step(u, tau, ut, xd, err)
        return u
