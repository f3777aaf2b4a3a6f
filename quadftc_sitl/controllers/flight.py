"""The whole flight controller: one attitude law, the shared altitude hold, and the mixer.

Attitude is the paper's subject, but the vehicle must not fall: every law gets the same thrust
loop, so a comparison differs only in attitude control. Altitude hold (our addition, not the
paper's):
    U_T = m (g + k_p (z_d - z) - k_d z') / (cos φ cos θ)
with the tilt compensation clamped at cos φ cos θ >= 0.5. The torques and U_T go through the
inverse mixer of Eq. 7 (from the controller's vehicle model) and are saturated to the motor range.

One step is three compiled calls, in this order, both here (the SITL controller process) and in
the in-process flight loop (``closedloop.py``): ``reference_into``, the law's ``step``,
:func:`flight_output`; on a vehicle whose rotors lag (``[rotor] time_constant_s`` > 0) the
law's torques pass through :func:`lag_compensate_into` before the mixer (the same for every law;
off, and bit-identical to before, without lag).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..core.jit import entry, njit
from ..core.reference_jit import reference_into
from ..core.vehicle import Mixer, Vehicle
from ..core.vehicle_jit import mix_into, saturate_into
from ..core.wire import N_OBS, O_PHI, O_PSI, O_THETA, O_VZ, O_Z, Observation
from .base import AttitudeLaw, wrap_pi


@dataclass
class AltitudeHold:
    kp: float = 4.0     # 1/s², natural frequency 2 rad/s
    kd: float = 4.0     # 1/s, critically damped

    def thrust(self, mass: float, g: float, z_ref: float, z: float, vz: float,
               phi: float, theta: float) -> float:
        return altitude_thrust(float(mass), float(g), self.kp, self.kd, float(z_ref), float(z),
                               float(vz), float(phi), float(theta))


@njit
def altitude_thrust(mass, g, kp, kd, z_ref, z, vz, phi, theta):
    """U_T of the altitude hold, tilt-compensated (clamped at cos φ cos θ >= 0.5)."""
    tilt = max(math.cos(phi) * math.cos(theta), 0.5)
    return mass * (g + kp * (z_ref - z) - kd * vz) / tilt


class ControllerConst(NamedTuple):
    """The controller's vehicle model and altitude hold, as :func:`flight_output` reads them,
    and its model of the rotors' lag (:func:`lag_compensate_into`)."""
    A_inv: np.ndarray
    u_min: float
    u_max: float
    mass_kg: float
    gravity_m_s2: float
    kp: float
    kd: float
    z_ref: float
    # the vehicle's rates are body rates (the rigid-body plant): the observation gets the
    # paper's Euler-angle rates from them (core.wire.euler_rates_into) before the law sees it
    body_rates: bool
    lead: "LeadLag"
    # the vehicle's motor channels carry rotor speed, not thrust (``command = "speed"``)
    speed: bool


class LeadLag(NamedTuple):
    """The actuator-lag compensator's constants: the rotors' first-order lag τ (the vehicle
    file's ``time_constant_s``; the mean of spin-up and spin-down for a rigid body that has
    both) as the law's step sees it, and the faster lag a τ the
    compensator makes of it (a = ``lag_lead_ratio``). ``decay`` = 0: off (no lag, or a = 1),
    the torques pass untouched."""
    decay: float                # exp(-dt / τ): the rotors over one law step, command held
    target: float               # exp(-dt / (a τ)): what the compensator makes of them
    torque_limit: tuple         # (3,) what the rotors can make (the laws' clip)

    @classmethod
    def of(cls, tau_s: float, ratio: float, dt: float, torque_limit) -> "LeadLag":
        lim = tuple(float(v) for v in torque_limit)
        if tau_s <= 0.0 or ratio >= 1.0:
            return cls(0.0, 0.0, lim)
        return cls(math.exp(-dt / tau_s), math.exp(-dt / (ratio * tau_s)), lim)


@njit
def lag_compensate_into(c, tau, st):
    """The law's torques through the rotors' inverse: the controller keeps its model of the
    torque the lagged rotors make, r̂ (``st[0:3]``; exact over a step with the command held,
    r̂ <- d r̂ + (1 - d) u, d = e^(-dt/τ), as core.plant.rotor_lag_into), and commands the u
    that moves r̂ to where a first-order lag a times faster would take it towards the law's
    torque v: r* = d_a r̂ + (1 - d_a) v, u = (r* - d r̂) / (1 - d) (docs/gains.md, "Rotor lag").
    In continuous time this is C(s) = (τ s + 1) / (a τ s + 1), high-frequency gain ~ 1/a. u is
    clipped to what the rotors can make and r̂ follows the clipped u (it stays the rotors'
    model). ``st[3]`` = 0 until the first step, which starts r̂ at that torque (no kick at
    t = 0). Off (``c.decay`` = 0): ``tau`` untouched, bit-identical to no compensator."""
    if c.decay == 0.0:
        return
    if st[3] == 0.0:
        for k in range(3):
            st[k] = tau[k]
        st[3] = 1.0
    d, da = c.decay, c.target
    for k in range(3):
        r = st[k]
        want = da * r + (1.0 - da) * tau[k]
        u = (want - d * r) / (1.0 - d)
        lim = c.torque_limit[k]
        u = -lim if u < -lim else lim if u > lim else u
        st[k] = d * r + (1.0 - d) * u
        tau[k] = u


@njit
def flight_output(c, obs, ref, tau, wrench, u, err):
    """Altitude hold, Eq. 7 inverse, saturation; the tracking error (yaw wrapped at ±π).
    Writes ``u`` (motor commands) and ``err``; returns U_T."""
    ut = altitude_thrust(c.mass_kg, c.gravity_m_s2, c.kp, c.kd, c.z_ref, obs[O_Z], obs[O_VZ],
                         obs[O_PHI], obs[O_THETA])
    wrench[0] = ut
    wrench[1], wrench[2], wrench[3] = tau[0], tau[1], tau[2]
    mix_into(c.A_inv, wrench, u)
    saturate_into(u, c.u_min, c.u_max, u)
    err[0] = obs[O_PHI] - ref[0]
    err[1] = obs[O_THETA] - ref[1]
    err[2] = wrap_pi(obs[O_PSI] - ref[2])
    return ut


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
        self.altitude = altitude or AltitudeHold()
        self.reference = reference
        self.last: Step | None = None
        self.obs = np.zeros(N_OBS)
        self._ref = np.zeros(9)
        self._tau = np.zeros(3)
        self._wrench = np.zeros(4)
        self.u = np.zeros(4)
        self._err = np.zeros(3)
        self.lead = np.zeros(4)          # lag_compensate_into's state
        # None, or t -> (Δψ, Δψ', Δψ''): added to the reference's yaw, set by a supervisor
        # handing back after the relaxed hover (controllers/spin.py, YawHandback); the error
        # (Step.error, what campaigns judge) is then against the shifted reference
        self.yaw_shift = None
        self._flight_output = entry(flight_output, self.const, self.obs, self._ref, self._tau,
                                    self._wrench, self.u, self._err, key=FlightController)

    @property
    def reference(self):
        return self._reference

    @reference.setter
    def reference(self, ref) -> None:
        self._reference = ref
        self.ref_offsets, self.ref_sines = ref.arrays()
        self._reference_into = entry(reference_into, self.ref_offsets, self.ref_sines, 0.0,
                                     np.zeros(9), key=FlightController)
        m, v, a = self.mixer, self.vehicle, self.altitude
        self.const = ControllerConst(m.A_inv, m.u_min, m.u_max, float(v.mass_kg),
                                     float(v.gravity_m_s2), float(a.kp), float(a.kd),
                                     float(ref.altitude_m), v.plant_model == "rigid_body",
                                     LeadLag.of(sum(v.rotor_time_constants_s()) / 2.0,
                                                v.lag_lead_ratio, self.law.dt,
                                                self.law.torque_limit),
                                     v.command_map == "speed")

    def reset(self) -> None:
        self.law.reset()
        self.lead[:] = 0.0
        self.last = None
        self.yaw_shift = None

    def update(self, obs: Observation) -> tuple[float, float, float, float]:
        o = self.obs
        o[0] = obs.t_s
        o[1:4] = obs.attitude
        o[4:7] = obs.rates
        o[7], o[8] = obs.altitude_m, obs.climb_m_s
        return self.update_array()

    def update_array(self) -> tuple[float, float, float, float]:
        """One step from ``self.obs`` (filled by the caller, core.wire O_* layout)."""
        obs, ref, tau = self.obs, self._ref, self._tau
        self._reference_into(self.ref_offsets, self.ref_sines, obs[0], ref)
        if self.yaw_shift is not None:
            d, dd, ddd = self.yaw_shift(obs[0])
            ref[2] += d
            ref[5] += dd
            ref[8] += ddd
        law = self.law
        if law.compiled:
            law.step_arrays(obs, ref, tau)
        else:   # a plain-Python law (bring your own): same inputs, torques checked here
            r = ref.tolist()
            o = obs.tolist()
            t = law.update(o[0], tuple(o[1:4]), tuple(o[4:7]), tuple(r[0:3]), tuple(r[3:6]),
                           tuple(r[6:9]))
            tau[:] = law._clip(t)
        if self.const.lead.decay != 0.0:
            lag_compensate_into(self.const.lead, tau, self.lead)
        ut = self._flight_output(self.const, obs, ref, tau, self._wrench, self.u, self._err)
        u = tuple(self.u.tolist())
        r = ref.tolist()
        self.last = Step(u, tuple(tau.tolist()), ut, tuple(r[0:3]), tuple(self._err.tolist()))
        return u
