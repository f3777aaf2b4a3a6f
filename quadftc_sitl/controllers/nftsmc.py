"""The paper's laws: ANFTSMC (Section 3.1, Eqs. 18-21) and NN-ANFTSMC (Section 3.2, Eqs. 24-27).

Per axis (signs restored in docs/derivations.md, "Signs of the laws"):
    z1 = X1 - Xd,  z2 = X2 - Xd' + c1 z1,  z1' = z2 - c1 z1                 (Eqs. 11-13)
    s  = z1 + λ1 sig(z1)^α + λ2 sig(z2)^(p/l)                               (Eq. 14)
    M  = z1' + λ1 α |z1|^(α-1) z1',   H = λ2 (p/l) |z2|^(p/l-1)             (Eq. 16)

Singularity (docs/derivations.md, "The singularity of M/H"): M/H holds |z2|^(1 - p/l), unbounded
as z2 -> 0 with z1 != 0. We divide by H evaluated at max(|z2|, z2_floor) instead of |z2|
(``z2_floor`` is a gain, default 1e-3 rad/s), so |M/H| <= |M| / (λ2 (p/l) z2_floor^(p/l-1)); the
torque is then clipped to what the rotors can make. The adaptive laws use the true H, so they
freeze at z2 = 0, as the law says.

sign(s) is used as written unless ``boundary`` > 0, which replaces it with sat(s / boundary).

Compiled: each law's ``*_step`` and ``*_internals`` are numba functions over the law's state
array (named slices below) and its gains named tuple; the classes are the Python shells.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..core.jit import njit
from ..core.laws import BUILTIN_TITLES
from ..core.wire import O_DPHI, O_PHI
from .base import AttitudeLaw, Gain, clip_torques, model_f, sig, switch, wrap_pi
from .closedloop import closed_loop, controller_frame

_SURFACE_GAINS = {
    "lambda1": Gain(1.0, 0.0, 1e3, "λ1, weight of sig(z1)^α in s (Eq. 14)"),
    "lambda2": Gain(0.2, 1e-6, 1e3, "λ2, weight of sig(z2)^(p/l) in s (Eq. 14)"),
    "alpha": Gain(2.0, 1.0, 10.0, "α > p/l (Eq. 14)"),
    "p": Gain(30.0, 1.0, 999.0, "p, odd (paper: 30)"),
    "l": Gain(20.0, 1.0, 999.0, "l, odd, 1 < p/l < 2 (paper: 20)"),
    "c1": Gain(5.0, 0.0, 1e3, "c1, virtual control β = -c1 z1 (Eq. 12)"),
    "z2_floor": Gain(1e-3, 1e-9, 1.0, "rad/s, |z2| floor in M/H (singularity bound)"),
    "boundary": Gain(0.0, 0.0, 10.0, "boundary layer of sign(s); 0 = sign as written"),
    "eta0": Gain(1.0, 0.0, 1e6, "initial η̂ (rad/s²)"),
    "theta": Gain(1e-4, 0.0, 1e9, "ϑ, adaptation gain of η̂ (paper: 0.0001)"),
}

# state array slices (per axis k: base + k)
S, ETA, H_HAT, W = 0, 3, 6, 9


class ANFTSMCGains(NamedTuple):
    lambda1: float
    lambda2: float
    alpha: float
    r: float            # p / l
    c1: float
    z2_floor: float
    boundary: float
    theta: float


class NNANFTSMCGains(NamedTuple):
    lambda1: float
    lambda2: float
    alpha: float
    r: float            # p / l
    c1: float
    z2_floor: float
    boundary: float
    theta: float
    mu1: float
    mu2: float
    inv2s2: float       # 1 / (2 σ²)
    centres: np.ndarray  # (nodes,) RBF centres c_j (the same in both inputs)
    h_min_ratio: float
    h_max_ratio: float


@njit
def surface(g, k, x1, x2, xd, xd_dot):
    """Eqs. 11-16 on axis k: (z1, z2, z1', s, M, H, M/H with the floored H)."""
    c1, l1, l2, a, r = g.c1, g.lambda1, g.lambda2, g.alpha, g.r
    e = x1 - xd
    z1 = wrap_pi(e) if k == 2 else e
    z2 = x2 - xd_dot + c1 * z1
    z1d = z2 - c1 * z1
    az1, az2 = abs(z1), abs(z2)
    s = z1 + l1 * sig(z1, a) + l2 * sig(z2, r)
    m = z1d + l1 * a * (az1 ** (a - 1)) * z1d
    h = l2 * r * az2 ** (r - 1)
    h_div = h if az2 > g.z2_floor else l2 * r * g.z2_floor ** (r - 1)
    return z1, z2, z1d, s, m, h, m / h_div


@njit
def anftsmc_step(g, model, dt, lim, st, obs, ref, tau):
    """Eqs. 18, 21 (γ = 1): u = -I (M/H + f - Xd'' + c1 z1' + η̂ sign(s)),  η̂' = ϑ H |s|."""
    f = model_f(model, obs[O_DPHI], obs[O_DPHI + 1], obs[O_DPHI + 2])
    for k in range(3):
        z1, z2, z1d, s, m, h, mh = surface(g, k, obs[O_PHI + k], obs[O_DPHI + k], ref[k],
                                           ref[3 + k])
        eta = st[ETA + k]
        tau[k] = -model.inertia[k] * (mh + f[k] - ref[6 + k] + g.c1 * z1d
                                      + eta * switch(s, g.boundary))
        st[ETA + k] = eta + dt * g.theta * h * abs(s)
        st[S + k] = s
    clip_torques(tau, lim)


@njit
def anftsmc_internals(g, st, out):
    for k in range(3):
        out[0, k] = st[S + k]
        out[1, k] = st[ETA + k]


@njit
def nn_anftsmc_step(g, model, dt, lim, st, obs, ref, tau):
    """Eqs. 24-27:
        Φ = M/H + ŴᵀV + η̂ sign(s) - Xd'' + c1 z1',   u = -ĥ Φ
        Ŵ' = μ1 H s V,   ĥ' = μ2 H s Φ (projected on [h_min, h_max]),   η̂' = ϑ H |s|
    V(x) of Eq. 3, v_j = exp(-|x - c_j|² / (2 σ²)), x = (z1_k, z2_k)."""
    n = g.centres.shape[0]
    for k in range(3):
        z1, z2, z1d, s, m, h, mh = surface(g, k, obs[O_PHI + k], obs[O_DPHI + k], ref[k],
                                           ref[3 + k])
        w0 = W + k * n
        eta = st[ETA + k]
        hs = h * s
        a = dt * g.mu1 * hs
        # one pass over the nodes: ŴᵀV with the weights before this step, then Ŵ += a V
        # (each v_j computed once; the same arithmetic as two passes, bit for bit)
        wv = 0.0
        for j in range(n):
            c = g.centres[j]
            v = math.exp(-((z1 - c) ** 2 + (z2 - c) ** 2) * g.inv2s2)
            wv += st[w0 + j] * v
            st[w0 + j] += a * v
        phi = mh + wv + eta * switch(s, g.boundary) - ref[6 + k] + g.c1 * z1d
        hh = st[H_HAT + k]
        tau[k] = -hh * phi
        hh += dt * g.mu2 * hs * phi
        # projection of ĥ (docs/derivations.md, "Projection of ĥ")
        lo, hi = g.h_min_ratio * model.inertia[k], g.h_max_ratio * model.inertia[k]
        st[H_HAT + k] = lo if hh < lo else hi if hh > hi else hh
        st[ETA + k] = eta + dt * g.theta * h * abs(s)
        st[S + k] = s
    clip_torques(tau, lim)


@njit
def nn_anftsmc_internals(g, st, out):
    n = g.centres.shape[0]
    for k in range(3):
        out[0, k] = st[S + k]
        out[1, k] = st[ETA + k]
        out[2, k] = st[H_HAT + k]
        acc = 0.0
        for j in range(n):
            w = st[W + k * n + j]
            acc += w * w
        out[3, k] = math.sqrt(acc)


# whole flights in one compiled loop (controllers/closedloop.py), one per law so numba caches it
@njit
def anftsmc_fly(law, ctl, plant, events, k0, k1, out):
    return closed_loop(anftsmc_step, anftsmc_internals, law, ctl, plant, events, k0, k1, out)


@njit
def nn_anftsmc_fly(law, ctl, plant, events, k0, k1, out):
    return closed_loop(nn_anftsmc_step, nn_anftsmc_internals, law, ctl, plant, events, k0, k1,
                       out)


# the controller process's step on a received frame (controllers/closedloop.py), one per law
@njit
def anftsmc_frame(law, ctl, rx, n, tx, ids, s, block, tap, keep, wall_ns):
    return controller_frame(anftsmc_step, anftsmc_internals, law, ctl, rx, n, tx, ids, s, block,
                            tap, keep, wall_ns)


@njit
def nn_anftsmc_frame(law, ctl, rx, n, tx, ids, s, block, tap, keep, wall_ns):
    return controller_frame(nn_anftsmc_step, nn_anftsmc_internals, law, ctl, rx, n, tx, ids, s,
                            block, tap, keep, wall_ns)


class _NFTSMBase(AttitudeLaw):
    """Shared surface gains and their constraint (1 < p/l < 2, α > p/l)."""

    def _gains_changed(self) -> None:
        g = self.gains
        r = g["p"] / g["l"]
        if not 1.0 < r < 2.0 or not g["alpha"] > r:
            raise ValueError(f"{self.name}: need 1 < p/l < 2 and α > p/l "
                             f"(p/l = {r:g}, α = {g['alpha']:g})")
        self._r = r
        super()._gains_changed()

    def _surface_gains(self) -> dict:
        g = self.gains
        return dict(lambda1=g["lambda1"], lambda2=g["lambda2"], alpha=g["alpha"], r=self._r,
                    c1=g["c1"], z2_floor=g["z2_floor"], boundary=g["boundary"],
                    theta=g["theta"])

    @property
    def s(self) -> list[float]:
        return self.state[S:S + 3].tolist()

    @property
    def eta(self) -> list[float]:
        return self.state[ETA:ETA + 3].tolist()


class ANFTSMC(_NFTSMBase):
    """Adaptive NFTSMC, Section 3.1 (assumes γ = 1):
        u = -(1/g)(M/H + f - Xd'' + c1 z1' + η̂ sign(s)),   η̂' = ϑ H |s|   (Eqs. 18, 21)
    """
    name = "anftsmc"
    title = BUILTIN_TITLES[name]
    param_prefix = "ANF"
    GAINS = dict(_SURFACE_GAINS)
    INTERNALS = ("s", "eta_hat")
    step = staticmethod(anftsmc_step)
    internals_into = staticmethod(anftsmc_internals)
    fly = staticmethod(anftsmc_fly)
    frame = staticmethod(anftsmc_frame)

    def make_gains(self) -> ANFTSMCGains:
        return ANFTSMCGains(**self._surface_gains())

    def initial_state(self) -> np.ndarray:
        st = np.zeros(6)
        st[ETA:ETA + 3] = self.gains["eta0"]
        return st


class NNANFTSMC(_NFTSMBase):
    """NN-ANFTSMC, Section 3.2, the paper's fault-tolerant law:
        Φ = M/H + ŴᵀV + η̂ sign(s) - Xd'' + c1 z1'                       (Eq. 24)
        u = -ĥ Φ;   Ŵ' = μ1 H s V;   ĥ' = μ2 H s Φ;   η̂' = ϑ H |s|       (Eqs. 24-27)
    ĥ estimates h = 1/(g γ) = I/γ and is kept in [h_min_ratio I, h_max_ratio I] by projection
    (docs/derivations.md, "Projection of ĥ": ĥ' is sign-indefinite). Ŵᵀ V(x) estimates f with
    Gaussian RBFs (Eq. 3), v_j = exp(-|x - c_j|² / (2 σ²)), input x = (z1_k, z2_k) of the axis,
    centres c_j spread evenly over [centre_lo, centre_hi] in every input (the paper: all
    c_j = 0.5, σ = 7.5).
    """
    name = "nn_anftsmc"
    title = BUILTIN_TITLES[name]
    param_prefix = "NN"
    GAINS = dict(_SURFACE_GAINS)
    GAINS.update({
        "mu1": Gain(0.01, 0.0, 1e9, "μ1, adaptation gain of Ŵ (paper: 0.01)"),
        "mu2": Gain(2.0, 0.0, 1e9, "μ2, adaptation gain of ĥ (paper: 2)"),
        "sigma": Gain(7.5, 1e-6, 1e6, "σ_j, RBF width (paper: 7.5)"),
        "centre_lo": Gain(0.5, -1e3, 1e3, "lowest RBF centre (paper: all 0.5)"),
        "centre_hi": Gain(0.5, -1e3, 1e3, "highest RBF centre (paper: all 0.5)"),
        "nodes": Gain(5.0, 1.0, 64.0, "number of hidden nodes"),
        "h_min_ratio": Gain(0.5, 1e-3, 1.0, "projection: ĥ >= this × I"),
        "h_max_ratio": Gain(20.0, 1.0, 1e4, "projection: ĥ <= this × I"),
    })
    INTERNALS = ("s", "eta_hat", "h_hat", "w_norm")
    step = staticmethod(nn_anftsmc_step)
    internals_into = staticmethod(nn_anftsmc_internals)
    fly = staticmethod(nn_anftsmc_fly)
    frame = staticmethod(nn_anftsmc_frame)

    def make_gains(self) -> NNANFTSMCGains:
        g = self.gains
        n = int(round(g["nodes"]))
        lo, hi = g["centre_lo"], g["centre_hi"]
        centres = [lo + (hi - lo) * j / (n - 1) for j in range(n)] if n > 1 else [lo]
        self._centres = centres
        return NNANFTSMCGains(**self._surface_gains(), mu1=g["mu1"], mu2=g["mu2"],
                              inv2s2=1.0 / (2.0 * g["sigma"] ** 2),
                              centres=np.array(centres, dtype=np.float64),
                              h_min_ratio=g["h_min_ratio"], h_max_ratio=g["h_max_ratio"])

    def _gains_changed(self) -> None:
        super()._gains_changed()
        if hasattr(self, "state") and len(self.state) != W + 3 * len(self._centres):
            self.reset()  # a new network size starts from zero weights

    def initial_state(self) -> np.ndarray:
        st = np.zeros(W + 3 * len(self._centres))
        st[H_HAT:H_HAT + 3] = self.model.inertia
        st[ETA:ETA + 3] = self.gains["eta0"]
        return st

    def basis(self, x) -> list[float]:
        """V(x) of Eq. 3 for input vector ``x``."""
        k = self.g.inv2s2
        return [math.exp(-sum((xi - c) ** 2 for xi in x) * k) for c in self._centres]

    @property
    def w(self) -> list[list[float]]:
        n = len(self._centres)
        return [self.state[W + k * n:W + (k + 1) * n].tolist() for k in range(3)]

    @property
    def h_hat(self) -> list[float]:
        return self.state[H_HAT:H_HAT + 3].tolist()
