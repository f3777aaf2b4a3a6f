"""The paper's baselines, conventional SMC and adaptive SMC, on the same attitude subsystem.

SMC after Sharifi et al. 2010 ("Fault tolerant control of a quadrotor UAV using sliding mode
control", SysTol): linear surface and equivalent control from the nominal model, plus switching:
    e = X1 - Xd,   s = e' + λ e
    u = (1/g)(-f + Xd'' - λ e' - K sat(s / φ))
ASMC after Nadda & Swarup 2018 (J. Vib. Control 24, 3219): the same surface and equivalent
control, with the switching gain adapted instead of fixed:
    u = (1/g)(-f + Xd'' - λ e' - K̂ sat(s / φ)),   K̂' = γ |s|  (only while |s| > φ: inside the
    boundary layer sat() is linear and |s| never reaches 0, so without this dead zone K̂ drifts
    up for ever; this is the usual remedy and is documented as our choice).

Compiled like the paper's laws (``nftsmc.py``): ``*_step`` over the state array, gains as a
named tuple, the classes are the shells.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..core.jit import njit
from ..core.laws import BUILTIN_TITLES
from ..core.wire import O_DPHI, O_PHI
from .base import AttitudeLaw, Gain, clip_torques, model_f, switch, wrap_pi
from .closedloop import closed_loop, controller_frame

S, K_HAT = 0, 3   # state array slices


class SMCGains(NamedTuple):
    lam: float          # λ (the gain named "lambda")
    K: float
    boundary: float


class ASMCGains(NamedTuple):
    lam: float
    gamma: float
    K_max: float
    boundary: float


@njit
def _smc_axis(g, model, f, k, obs, ref, gain):
    """Surface and torque of axis k with switching gain ``gain``: (s, torque)."""
    e = obs[O_PHI + k] - ref[k]
    if k == 2:
        e = wrap_pi(e)
    ed = obs[O_DPHI + k] - ref[3 + k]
    s = ed + g.lam * e
    u = model.inertia[k] * (-f[k] + ref[6 + k] - g.lam * ed - gain * switch(s, g.boundary))
    return s, u


@njit
def smc_step(g, model, dt, lim, st, obs, ref, tau):
    f = model_f(model, obs[O_DPHI], obs[O_DPHI + 1], obs[O_DPHI + 2])
    for k in range(3):
        s, tau[k] = _smc_axis(g, model, f, k, obs, ref, g.K)
        st[S + k] = s
    clip_torques(tau, lim)


@njit
def smc_internals(g, st, out):
    for k in range(3):
        out[0, k] = st[S + k]


@njit
def asmc_step(g, model, dt, lim, st, obs, ref, tau):
    f = model_f(model, obs[O_DPHI], obs[O_DPHI + 1], obs[O_DPHI + 2])
    for k in range(3):
        s, tau[k] = _smc_axis(g, model, f, k, obs, ref, st[K_HAT + k])
        a = abs(s)
        if a > g.boundary:   # K̂' = γ |s| outside the boundary layer, capped at K_max
            kh = st[K_HAT + k] + dt * g.gamma * a
            st[K_HAT + k] = min(kh, g.K_max)
        st[S + k] = s
    clip_torques(tau, lim)


@njit
def asmc_internals(g, st, out):
    for k in range(3):
        out[0, k] = st[S + k]
        out[1, k] = st[K_HAT + k]


@njit
def smc_fly(law, ctl, plant, events, k0, k1, out):
    return closed_loop(smc_step, smc_internals, law, ctl, plant, events, k0, k1, out)


@njit
def smc_frame(law, ctl, rx, n, tx, ids, s, block, tap, keep, wall_ns):
    return controller_frame(smc_step, smc_internals, law, ctl, rx, n, tx, ids, s, block, tap,
                            keep, wall_ns)


@njit
def asmc_fly(law, ctl, plant, events, k0, k1, out):
    return closed_loop(asmc_step, asmc_internals, law, ctl, plant, events, k0, k1, out)


@njit
def asmc_frame(law, ctl, rx, n, tx, ids, s, block, tap, keep, wall_ns):
    return controller_frame(asmc_step, asmc_internals, law, ctl, rx, n, tx, ids, s, block, tap,
                            keep, wall_ns)


class SMC(AttitudeLaw):
    name = "smc"
    title = BUILTIN_TITLES[name]
    param_prefix = "SMC"
    GAINS = {
        "lambda": Gain(5.0, 0.0, 1e3, "λ, surface slope s = e' + λ e (1/s)"),
        "K": Gain(10.0, 0.0, 1e6, "switching gain (rad/s²)"),
        "boundary": Gain(0.05, 0.0, 10.0, "φ, boundary layer of sat(s/φ) (rad/s); 0 = sign"),
    }
    INTERNALS = ("s",)
    step = staticmethod(smc_step)
    internals_into = staticmethod(smc_internals)
    fly = staticmethod(smc_fly)
    frame = staticmethod(smc_frame)

    def make_gains(self) -> SMCGains:
        g = self.gains
        return SMCGains(g["lambda"], g["K"], g["boundary"])

    def initial_state(self) -> np.ndarray:
        return np.zeros(3)

    @property
    def s(self) -> list[float]:
        return self.state[S:S + 3].tolist()


class ASMC(SMC):
    name = "asmc"
    title = BUILTIN_TITLES[name]
    param_prefix = "ASMC"
    GAINS = {
        "lambda": SMC.GAINS["lambda"],
        "K0": Gain(1.0, 0.0, 1e6, "initial switching gain K̂(0) (rad/s²)"),
        "gamma": Gain(100.0, 0.0, 1e9, "γ, adaptation rate of K̂"),
        "K_max": Gain(1e4, 0.0, 1e9, "upper bound of K̂ (projection)"),
        "boundary": SMC.GAINS["boundary"],
    }
    INTERNALS = ("s", "k_hat")
    step = staticmethod(asmc_step)
    internals_into = staticmethod(asmc_internals)
    fly = staticmethod(asmc_fly)
    frame = staticmethod(asmc_frame)

    def make_gains(self) -> ASMCGains:
        g = self.gains
        return ASMCGains(g["lambda"], g["gamma"], g["K_max"], g["boundary"])

    def initial_state(self) -> np.ndarray:
        st = np.zeros(6)
        st[K_HAT:K_HAT + 3] = self.gains["K0"]
        return st

    @property
    def k_hat(self) -> list[float]:
        return self.state[K_HAT:K_HAT + 3].tolist()
