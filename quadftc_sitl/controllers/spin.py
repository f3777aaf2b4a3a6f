"""Degraded-mode control after a motor loss: allocation around a weak motor, or a relaxed hover.

What a supervisor switches between on the FDI's decision (controllers/fdi.py):

* **below the full-attitude bound** (core/feasibility.py): the nominal law's wrench, the
  weak motor's command divided by its estimated effectiveness (the exact inverse of
  ``A diag(1 - ŝ)``, :func:`reallocate`);
* **past it**, :class:`SpinHover`: the reduced-attitude law of the relaxed hover (Mueller &
  D'Andrea 2014), yaw free. Outer loop: turn the body-fixed equilibrium spin axis ``n`` towards
  the desired thrust direction ``h`` (world up, in body axes), with the commanded rate's z
  component left at the measured spin rate (yaw is not controlled). Inner loop: nonlinear
  dynamic inversion of Euler's equation on roll and pitch (``τ = I k_ω (ω_sp - ω) + ω × Iω +
  K ω``). Thrust: the altitude hold, divided by the thrust axis' vertical share. Allocation:
  thrust, roll and pitch solved exactly on the three live motors (the yaw row dropped); the
  lost motor gets a small probe command (10 % of its range), so that the FDI can see it return;
* **the hand-back** when the FDI clears the motor: the yaw reference restarted at the vehicle's
  heading and de-spun at a bounded rate (:class:`YawHandback`), the de-spin flown first
  (:meth:`Supervisor.despin_wrench`), then the nominal law on every axis.

Why this law (docs/relaxed_hover.md, "Reconfiguration"): it is the cascade the PX4 prototype
documents beside its LQR, the smallest one that uses the same equilibrium our analysis computes;
Sun et al.'s INDI replaces the model terms of the inner loop by the measured angular
acceleration, which this repository's observers could supply next. Plain Python, per step.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.feasibility import full_attitude_bound, roles
from ..core.vehicle import Vehicle


def reallocate(v: Vehicle, wrench, motor: int, loss: float, yaw_last: bool = False) -> np.ndarray:
    """u = (A diag(1 - s))⁻¹ wrench with the loss ``s`` on ``motor`` alone, saturated.

    ``yaw_last`` (the de-spin after a hand-back): where the exact solution leaves the motors'
    range, the yaw torque is scaled down (to zero at most) until thrust, roll and pitch fit,
    as PX4's mixer desaturates (ControlAllocationSequentialDesaturation: roll, pitch and
    thrust first, yaw last); what still does not fit is clipped. Not for the nominal law's
    wrench: on a complete loss at hover (the ~30 ms of reallocation before the relaxed hover)
    it cost up to 0.5 m more altitude (docs/relaxed_hover.md)."""
    a = v.mixer_matrix()
    w = np.asarray(wrench, dtype=float)
    if not yaw_last:
        u = np.linalg.solve(a, w)
        u[motor - 1] /= max(1.0 - loss, 0.05)
        return np.clip(u, v.u_min, v.u_max)
    u0 = np.linalg.solve(a, np.array([w[0], w[1], w[2], 0.0]))
    dz = np.linalg.solve(a, np.array([0.0, 0.0, 0.0, w[3]]))
    eff = max(1.0 - loss, 0.05)
    u0[motor - 1] /= eff
    dz[motor - 1] /= eff
    k = 1.0
    if (u0 >= v.u_min).all() and (u0 <= v.u_max).all():
        for ui, di in zip(u0, dz):     # the largest k in [0, 1] that keeps u0 + k dz in range
            if ui + di > v.u_max:
                k = min(k, (v.u_max - ui) / di)
            elif ui + di < v.u_min:
                k = min(k, (v.u_min - ui) / di)
    else:
        k = 0.0
    return np.clip(u0 + k * dz, v.u_min, v.u_max)


class SpinHover:
    """The relaxed-hover law for a vehicle with ``motor`` lost (1-based)."""

    def __init__(self, v: Vehicle, motor: int, share: float = 0.5, k_att: float = 4.0,
                 k_rate: float = 12.0, kp: float = 4.0, kd: float = 4.0,
                 max_tilt_rad: float = math.radians(25.0), probe: float = 0.1,
                 torque_first: bool = False):
        self.v, self.motor, self.share = v, int(motor), float(share)
        # the lost motor's command: a small probe, so that the FDI sees it if it comes back
        self.probe_u = v.u_min + probe * (v.u_max - v.u_min)
        self.k_att, self.k_rate, self.kp, self.kd = k_att, k_rate, kp, kd
        self.max_tilt = max_tilt_rad
        self.torque_first = bool(torque_first)
        j, o, (n1, n2) = roles(v, self.motor)
        self.j, self.o, self.n = j, o, (n1, n2)
        a = v.mixer_matrix()
        self.A = a
        self.live = [i for i in range(4) if i != j]
        self.A3 = a[0:3][:, self.live]                # thrust, roll, pitch of the live motors
        self.I = np.array(v.inertia_kg_m2)
        self.K = np.array(v.drag[3:6])

    def spin_axis(self, r: float, thrust: float) -> np.ndarray:
        """The body axis that, spinning at ``r``, balances the roll/pitch torque the opposite
        motor makes at its share of ``thrust`` (the equilibrium's (p, q) for that r), the tilt
        capped at ``max_tilt`` (while r is small the opposite motor then runs lower)."""
        v = self.v
        x = thrust / ((2.0 + self.share) * v.thrust_coefficient)
        u = np.zeros(4)
        u[self.o], u[self.n[0]], u[self.n[1]] = self.share * x, x, x
        tx, ty = (self.A @ u)[1:3]
        i1, i2, i3 = v.inertia_kg_m2
        k4, k5 = self.K[0], self.K[1]
        m = np.array([[k4, (i3 - i2) * r], [(i1 - i3) * r, k5]])
        pq = np.linalg.solve(m, [tx, ty])
        lim = abs(r) * math.tan(self.max_tilt)
        nrm = float(np.hypot(*pq))
        if nrm > lim:
            pq *= lim / max(nrm, 1e-12)
        n = np.array([pq[0], pq[1], r if abs(r) > 1e-3 else 1e-3])
        n /= np.linalg.norm(n)
        return n if n[2] > 0 else -n

    def commands(self, rot: np.ndarray, rates, z: float, vz: float, z_ref: float) -> np.ndarray:
        """Motor commands from the body -> world rotation ``rot``, body rates FLU, height."""
        v = self.v
        w = np.asarray(rates, dtype=float)
        h = rot.T @ np.array([0.0, 0.0, 1.0])        # world up in body axes
        weight = v.mass_kg * (v.gravity_m_s2 + self.kp * (z_ref - z) - self.kd * vz)
        thrust = max(weight, 0.0) / max(h[2], 0.5)
        n = self.spin_axis(w[2], v.mass_kg * v.gravity_m_s2)
        e = np.cross(n, h)
        lam = (w[2] - self.k_att * e[2]) / h[2] if abs(h[2]) > 0.2 else 0.0
        w_sp = lam * h + self.k_att * e
        tau = self.I * self.k_rate * (w_sp - w) + np.cross(w, self.I * w) + self.K * w
        u = np.full(4, self.probe_u)
        u[self.live] = self.allocate(thrust, tau[0], tau[1]) if self.torque_first else \
            np.linalg.solve(self.A3, [thrust, tau[0], tau[1]])
        return np.clip(u, v.u_min, v.u_max)

    def allocate(self, thrust: float, tx: float, ty: float) -> np.ndarray:
        """The three live motors' commands for (thrust, roll, pitch), roll and pitch first
        (``torque_first``; off by default, docs/relaxed_hover.md section 6 has why): when the
        exact solution leaves the motors' range, the thrust is moved to the nearest value at
        which the torques fit (PX4's ControlAllocationSequentialDesaturation: the collective
        gives way before roll and pitch), never below the weight; if none, the exact solution
        (clipped by the caller)."""
        v = self.v
        u_t = np.linalg.solve(self.A3, [0.0, tx, ty])
        d = np.linalg.solve(self.A3, [1.0, 0.0, 0.0])
        lo, hi = -np.inf, np.inf
        for ui, di in zip(u_t, d):       # u_min <= ui + T di <= u_max, per motor
            if abs(di) < 1e-12:          # a motor the thrust does not move
                if not v.u_min <= ui <= v.u_max:
                    lo, hi = np.inf, -np.inf
                continue
            a, b = (v.u_min - ui) / di, (v.u_max - ui) / di
            lo, hi = max(lo, min(a, b)), min(hi, max(a, b))
        floor = min(thrust, v.mass_kg * v.gravity_m_s2)   # never below the weight for torque
        if lo > hi or hi < floor:
            return u_t + thrust * d
        return u_t + min(max(thrust, lo), hi) * d


class YawHandback:
    """The yaw reference the nominal law is handed back after the relaxed hover.

    The spin has left the heading anywhere, many turns from the reference, and the body turning
    at the spin rate. As PX4's yaw stick handling (``StickYaw``: the yaw-rate setpoint through a
    slew-rate limit, the heading setpoint taken from the current yaw when the rotation stops):
    the reference starts at the vehicle's heading and yaw rate at hand-back, its yaw rate
    slewed to the reference's own at ``accel_rad_s2`` (the de-spin), then the heading held where
    the de-spin ends. Returned as an offset to the scenario's yaw reference, ``t -> (Δψ, Δψ',
    Δψ'')``, so that a yaw reference that moves keeps moving (FlightController.yaw_shift)."""

    def __init__(self, t0: float, yaw: float, yaw_rate: float, ref_yaw: float,
                 ref_yaw_rate: float, accel_rad_s2: float):
        self.t0 = float(t0)
        d = yaw - ref_yaw
        self.d0 = math.atan2(math.sin(d), math.cos(d))    # the heading, to within whole turns
        self.v0 = float(yaw_rate - ref_yaw_rate)
        self.a = math.copysign(max(float(accel_rad_s2), 1e-6), self.v0)
        self.t_stop = abs(self.v0) / abs(self.a)

    def __call__(self, t: float) -> tuple[float, float, float]:
        tau = min(max(t - self.t0, 0.0), self.t_stop)
        d = self.d0 + self.v0 * tau - 0.5 * self.a * tau * tau
        if tau >= self.t_stop:
            return d, 0.0, 0.0
        return d, self.v0 - self.a * tau, -self.a


def despin_accel(v: Vehicle, fraction: float = 0.5) -> float:
    """``fraction`` of the yaw acceleration the vehicle can make at hover thrust with no roll
    or pitch torque (the pure yaw direction of Eq. 7's inverse, scaled until a motor reaches a
    limit): the de-spin's slew rate, leaving the rest to the law's own corrections."""
    a_inv = np.linalg.inv(v.mixer_matrix())
    u_h = a_inv @ np.array([v.mass_kg * v.gravity_m_s2, 0.0, 0.0, 0.0])
    d = a_inv[:, 3]
    room = np.minimum(u_h - v.u_min, v.u_max - u_h)
    tau_z = float(np.min(room / np.maximum(np.abs(d), 1e-12)))
    return fraction * tau_z / float(v.inertia_kg_m2[2])


class Supervisor:
    """The FDI (controllers/fdi.py) and the degraded modes around one flight controller.

    Each step, after the nominal law answered: the FDI is fed the commands sent the step before,
    the body rates, vertical speed and attitude; if ``act`` and a motor is declared failed, the
    commands are replaced (reallocation below that motor's full-attitude bound, the relaxed
    hover past it, the nominal law again once the motor is cleared). ``mode``: 0 nominal,
    1 reallocated, 2 relaxed hover, 3 the de-spin after a hand-back.

    ``controller``: the FlightController whose commands are replaced; when the motor is
    cleared during the relaxed hover, its yaw reference restarts at the heading the spin left
    and de-spins at a bounded rate (:class:`YawHandback`), its law is restarted and the de-spin
    is flown first (:meth:`hand_back`; docs/relaxed_hover.md section 6). Without it the
    nominal law takes over on the scenario's reference, as before.

    The relaxed hover is entered when the loss estimate passes the motor's full-attitude bound.
    ``enter_excess`` > 0 (loss x seconds) holds the entry back until a one-sided CUSUM of the
    excess, ``g <- max(0, g + (ŝ - s*) dt)``, reaches it; measured to cost the complete loss at
    hover 0.2-0.6 m of altitude at 0.001-0.003 (section 6), so off by default."""

    def __init__(self, v: Vehicle, dt: float, act: bool = True, spin_settings=None,
                 controller=None, enter_excess: float = 0.0, despin_fraction: float = 0.5,
                 reset_law: bool = True, k_yaw: float = 4.0, lock_rate: float = 0.5,
                 **fdi_settings):
        from .fdi import MotorFdi
        self.v, self.act, self.dt = v, bool(act), float(dt)
        self.fdi = MotorFdi(v, dt, **fdi_settings)
        self.bounds = {m.id: full_attitude_bound(v, m.id) for m in v.motors}
        self.spin_settings = dict(spin_settings or {})
        self.spin: SpinHover | None = None
        self.mode = 0
        self.controller = controller
        self.enter_excess = float(enter_excess)
        self.excess = 0.0
        self.despin_accel = despin_accel(v, despin_fraction)
        self.reset_law = reset_law
        self.k_yaw, self.lock_rate = float(k_yaw), float(lock_rate)
        self.despin: YawHandback | None = None

    def step(self, t: float, u_prev, body_rates, attitude, z: float, vz: float, z_ref: float,
             nominal_wrench) -> tuple[np.ndarray | None, int]:
        """(replacement commands or None, FDI event: +m detected, -m cleared, 0)."""
        phi, theta, psi = attitude
        ev = self.fdi.step(t, u_prev, body_rates, vz, math.cos(phi) * math.cos(theta))
        m = self.fdi.motor
        if m == 0:
            if self.spin is not None and self.act:
                self.hand_back(t, body_rates, attitude)
            self.spin, self.excess = None, 0.0
            w = None if self.despin is None else self.despin_wrench(t, body_rates, attitude,
                                                                   nominal_wrench)
            self.mode = 0 if w is None else 3
            # every motor healthy: the exact inverse mixer (motor 1 at no loss), yaw last
            return (None if w is None else reallocate(self.v, w, 1, 0.0, yaw_last=True)), ev
        if not self.act:
            return None, ev
        if self.spin is None:
            self.excess = max(0.0, self.excess + (self.fdi.loss - self.bounds[m]) * self.dt)
        past = self.fdi.loss > self.bounds[m] and self.excess >= self.enter_excess
        if self.spin is not None or past:
            if self.spin is None or self.spin.motor != m:
                self.spin = SpinHover(self.v, m, **{"share": spin_share(self.v, m),
                                                    **self.spin_settings})
            self.mode = 2
            self.despin = None   # yaw given up again
            return self.spin.commands(rotation(phi, theta, psi), body_rates, z, vz, z_ref), ev
        self.mode = 1
        w = None if self.despin is None else self.despin_wrench(t, body_rates, attitude,
                                                               nominal_wrench)
        if w is None:
            return reallocate(self.v, nominal_wrench, m, self.fdi.loss), ev
        return reallocate(self.v, w, m, self.fdi.loss, yaw_last=True), ev

    def hand_back(self, t: float, body_rates, attitude) -> None:
        """The motor is cleared during the relaxed hover: the flight controller's yaw
        reference from the vehicle's heading and yaw rate now, de-spun at ``despin_accel``
        (:class:`YawHandback`), its law restarted (the states it integrated while it was not
        in command, e.g. adaptive gains against the yaw given up, are not a hover's), and the
        de-spin flown first (mode 3, or within the reallocation if the motor is declared again
        below its bound: :meth:`despin_wrench`)."""
        fc = self.controller
        if fc is None:
            return
        _phi, _theta, psi = attitude
        fc.yaw_shift = None
        if self.reset_law:
            fc.law.reset()
        (_, _, ref_yaw), (_, _, ref_rate), _ = fc.reference.at(t)
        fc.yaw_shift = YawHandback(t, psi, euler_yaw_rate(attitude, body_rates), ref_yaw,
                                   ref_rate, self.despin_accel)
        self.despin = fc.yaw_shift

    def despin_wrench(self, t: float, body_rates, attitude, nominal_wrench):
        """The de-spin after a hand-back (mode 3): the nominal law's thrust, roll and pitch, the
        yaw torque from the same model inversion as SpinHover's inner loop (``τz = I3 (ψ_d'' +
        k_d (ψ_d' - ψ') + k_p (ψ_d - ψ)) + k6 r``, on the reference the flight controller
        tracks, YawHandback's): the nominal law does not know the yaw damping (NN-ANFTSMC learns
        it from zero after its restart), which at 20 rad/s is as large as the de-spin torque.
        None once de-spun (the de-spin profile ended and the yaw rate within ``lock_rate`` of
        the reference's): the law is restarted again and flies all axes, the heading held where
        the de-spin ended (PX4's yaw lock once the rotation stops)."""
        fc, hb = self.controller, self.despin
        (_, _, yr), (_, _, yrd), (_, _, yrdd) = fc.reference.at(t)
        d, dd, ddd = hb(t)
        ref, ref_d, ref_dd = yr + d, yrd + dd, yrdd + ddd
        rate = euler_yaw_rate(attitude, body_rates)
        if t >= hb.t0 + hb.t_stop and abs(rate - ref_d) < self.lock_rate:
            self.despin = None
            if self.reset_law:
                fc.law.reset()
            return None
        e = ref - attitude[2]
        e = math.atan2(math.sin(e), math.cos(e))
        acc = ref_dd + 2.0 * self.k_yaw * (ref_d - rate) + self.k_yaw ** 2 * e
        i3, k6 = float(self.v.inertia_kg_m2[2]), float(self.v.drag[5])
        return (nominal_wrench[0], nominal_wrench[1], nominal_wrench[2],
                i3 * acc + k6 * float(body_rates[2]))


def euler_yaw_rate(attitude, body_rates) -> float:
    """ψ' from the body rates (FLU) and ZYX Euler angles: (q sin φ + r cos φ) / cos θ."""
    phi, theta, _psi = attitude
    _p, q, r = body_rates
    return (q * math.sin(phi) + r * math.cos(phi)) / max(math.cos(theta), 1e-3)


def spin_share(v: Vehicle, motor: int, preferred: float = 0.5) -> float:
    """The opposite motor's share the relaxed-hover law flies: the prototype's 0.5 where its
    equilibrium passes every limit of the analysis, else the analysis's pick."""
    from ..core.feasibility import assess, judge, relaxed_hover
    if not judge(v, relaxed_hover(v, motor, 1.0, preferred)).problems:
        return preferred
    best = assess(v, motor).best
    return preferred if best is None else best.share


def rotation(phi: float, theta: float, psi: float) -> np.ndarray:
    """Body -> world rotation of ZYX Euler angles (paper frame, FLU / z up)."""
    cf, sf, ct, stt, cp, sp = (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta),
                               math.cos(psi), math.sin(psi))
    return np.array([[cp * ct, cp * stt * sf - sp * cf, cp * stt * cf + sp * sf],
                     [sp * ct, sp * stt * sf + cp * cf, sp * stt * cf - cp * sf],
                     [-stt, ct * sf, ct * cf]])
