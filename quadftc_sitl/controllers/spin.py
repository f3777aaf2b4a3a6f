"""Degraded-mode control after a motor loss: allocation around a weak motor, or a relaxed hover.

Two pieces a supervisor switches between on the FDI's decision (controllers/fdi.py):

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
  lost motor gets a small probe command (10 % of its range), so that the FDI can see it return.

Why this law (docs/relaxed_hover.md, "Reconfiguration"): it is the cascade the PX4 prototype
documents beside its LQR, the smallest one that uses the same equilibrium our analysis computes;
Sun et al.'s INDI replaces the model terms of the inner loop by the measured angular
acceleration, which this repository's observers could supply next. Plain Python, per step.
"""
from __future__ import annotations

import math

import numpy as np

from ..core.feasibility import roles
from ..core.vehicle import Vehicle


def reallocate(v: Vehicle, wrench, motor: int, loss: float) -> np.ndarray:
    """u = (A diag(1 - s))⁻¹ wrench with the loss ``s`` on ``motor`` alone, saturated."""
    a = v.mixer_matrix()
    u = np.linalg.solve(a, np.asarray(wrench, dtype=float))
    u[motor - 1] /= max(1.0 - loss, 0.05)
    return np.clip(u, v.u_min, v.u_max)


class SpinHover:
    """The relaxed-hover law for a vehicle with ``motor`` lost (1-based)."""

    def __init__(self, v: Vehicle, motor: int, share: float = 0.5, k_att: float = 4.0,
                 k_rate: float = 12.0, kp: float = 4.0, kd: float = 4.0,
                 max_tilt_rad: float = math.radians(25.0), probe: float = 0.1):
        self.v, self.motor, self.share = v, int(motor), float(share)
        # the lost motor's command: a small probe, so that the FDI sees it if it comes back
        self.probe_u = v.u_min + probe * (v.u_max - v.u_min)
        self.k_att, self.k_rate, self.kp, self.kd = k_att, k_rate, kp, kd
        self.max_tilt = max_tilt_rad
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
        u3 = np.linalg.solve(self.A3, [thrust, tau[0], tau[1]])
        u = np.full(4, self.probe_u)
        u[self.live] = u3
        return np.clip(u, v.u_min, v.u_max)


class Supervisor:
    """The FDI (controllers/fdi.py) and the degraded modes around one flight controller.

    Each step, after the nominal law answered: the FDI is fed the commands sent the step before,
    the body rates, vertical speed and attitude; if ``act`` and a motor is declared failed, the
    commands are replaced (reallocation below that motor's full-attitude bound, the relaxed
    hover past it, the nominal law again once the motor is cleared). ``mode``: 0 nominal,
    1 reallocated, 2 relaxed hover."""

    def __init__(self, v: Vehicle, dt: float, act: bool = True, spin_settings=None,
                 **fdi_settings):
        from ..core.feasibility import full_attitude_bound
        from .fdi import MotorFdi
        self.v, self.act = v, bool(act)
        self.fdi = MotorFdi(v, dt, **fdi_settings)
        self.bounds = {m.id: full_attitude_bound(v, m.id) for m in v.motors}
        self.spin_settings = dict(spin_settings or {})
        self.spin: SpinHover | None = None
        self.mode = 0

    def step(self, t: float, u_prev, body_rates, attitude, z: float, vz: float, z_ref: float,
             nominal_wrench) -> tuple[np.ndarray | None, int]:
        """(replacement commands or None, FDI event: +m detected, -m cleared, 0)."""
        phi, theta, psi = attitude
        ev = self.fdi.step(t, u_prev, body_rates, vz, math.cos(phi) * math.cos(theta))
        m = self.fdi.motor
        if m == 0:
            self.spin, self.mode = None, 0
            return None, ev
        if not self.act:
            return None, ev
        if self.spin is not None or self.fdi.loss > self.bounds[m]:
            if self.spin is None or self.spin.motor != m:
                self.spin = SpinHover(self.v, m, **{"share": spin_share(self.v, m),
                                                    **self.spin_settings})
            self.mode = 2
            return self.spin.commands(rotation(phi, theta, psi), body_rates, z, vz, z_ref), ev
        self.mode = 1
        return reallocate(self.v, nominal_wrench, m, self.fdi.loss), ev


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
