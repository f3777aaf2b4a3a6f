"""The paper's laws: ANFTSMC (Section 3.1, Eqs. 18-21) and NN-ANFTSMC (Section 3.2, Eqs. 24-27).

Per axis (READING.md restores the signs):
    z1 = X1 - Xd,  z2 = X2 - Xd' + c1 z1,  z1' = z2 - c1 z1                 (Eqs. 11-13)
    s  = z1 + λ1 sig(z1)^α + λ2 sig(z2)^(p/l)                               (Eq. 14)
    M  = z1' + λ1 α |z1|^(α-1) z1',   H = λ2 (p/l) |z2|^(p/l-1)             (Eq. 16)

Singularity (READING.md): M/H holds |z2|^(1 - p/l), unbounded as z2 -> 0 with z1 != 0. We divide
by H evaluated at max(|z2|, z2_floor) instead of |z2| (``z2_floor`` is a gain, default 1e-3
rad/s), so |M/H| <= |M| / (λ2 (p/l) z2_floor^(p/l-1)); the torque is then clipped to what the
rotors can make. The adaptive laws use the true H, so they freeze at z2 = 0, as the law says.

sign(s) is used as written unless ``boundary`` > 0, which replaces it with sat(s / boundary).
"""
from __future__ import annotations

import math
from operator import mul

from .base import AttitudeLaw, Gain, sig, switch, wrap_pi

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


class _NFTSMBase(AttitudeLaw):
    """Shared surface, M and H of Eqs. 11-16."""

    def _gains_changed(self) -> None:
        g = self.gains
        r = g["p"] / g["l"]
        if not 1.0 < r < 2.0 or not g["alpha"] > r:
            raise ValueError(f"{self.name}: need 1 < p/l < 2 and α > p/l "
                             f"(p/l = {r:g}, α = {g['alpha']:g})")
        self._r = r
        self._c1, self._l1, self._l2 = g["c1"], g["lambda1"], g["lambda2"]
        self._alpha, self._z2_floor = g["alpha"], g["z2_floor"]

    def _surface(self, k, x1, x2, xd, xd_dot):
        # gains are read from attributes bound in _gains_changed: this runs 3x per step
        c1, l1, l2, a, r = self._c1, self._l1, self._l2, self._alpha, self._r
        e = x1 - xd
        z1 = wrap_pi(e) if k == 2 else e
        z2 = x2 - xd_dot + c1 * z1
        z1d = z2 - c1 * z1
        az1, az2 = abs(z1), abs(z2)
        s = z1 + l1 * sig(z1, a) + l2 * sig(z2, r)
        m = z1d + l1 * a * (az1 ** (a - 1)) * z1d
        h = l2 * r * az2 ** (r - 1)
        h_div = l2 * r * (az2 if az2 > self._z2_floor else self._z2_floor) ** (r - 1)
        return z1, z2, z1d, s, m, h, m / h_div


class ANFTSMC(_NFTSMBase):
    """Adaptive NFTSMC, Section 3.1 (assumes γ = 1):
        u = -(1/g)(M/H + f - Xd'' + c1 z1' + η̂ sign(s)),   η̂' = ϑ H |s|   (Eqs. 18, 21)
    """
    name = "anftsmc"
    title = "ANFTSMC"
    GAINS = dict(_SURFACE_GAINS)
    INTERNALS = ("s", "eta_hat")

    def reset(self) -> None:
        self.eta = [self.gains["eta0"]] * 3
        self.s = [0.0] * 3

    def update(self, t, x1, x2, xd, xd_dot, xd_ddot):
        g = self.gains
        f = self.model.f(x2)
        inertia = self.model.inertia
        c1, th, bl, dt = g["c1"], g["theta"], g["boundary"], self.dt
        u = [0.0, 0.0, 0.0]
        for k in range(3):
            z1, z2, z1d, s, m, h, mh = self._surface(k, x1[k], x2[k], xd[k], xd_dot[k])
            eta = self.eta[k]
            u[k] = -inertia[k] * (mh + f[k] - xd_ddot[k] + c1 * z1d + eta * switch(s, bl))
            self.eta[k] = eta + dt * th * h * abs(s)
            self.s[k] = s
        return self._clip(u)

    def internals(self):
        return {"s": tuple(self.s), "eta_hat": tuple(self.eta)}


class NNANFTSMC(_NFTSMBase):
    """NN-ANFTSMC, Section 3.2, the paper's fault-tolerant law:
        Φ = M/H + ŴᵀV + η̂ sign(s) - Xd'' + c1 z1'                       (Eq. 24)
        u = -ĥ Φ;   Ŵ' = μ1 H s V;   ĥ' = μ2 H s Φ;   η̂' = ϑ H |s|       (Eqs. 24-27)
    ĥ estimates h = 1/(g γ) = I/γ and is kept in [h_min_ratio I, h_max_ratio I] by projection
    (READING.md: ĥ' is sign-indefinite). Ŵᵀ V(x) estimates f with Gaussian RBFs (Eq. 3),
    v_j = exp(-|x - c_j|² / (2 σ²)), input x = (z1_k, z2_k) of the axis, centres c_j spread
    evenly over [centre_lo, centre_hi] in every input (the paper: all c_j = 0.5, σ = 7.5).
    """
    name = "nn_anftsmc"
    title = "NN-ANFTSMC"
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

    def _gains_changed(self) -> None:
        super()._gains_changed()
        n = int(round(self.gains["nodes"]))
        lo, hi = self.gains["centre_lo"], self.gains["centre_hi"]
        self._centres = [lo + (hi - lo) * j / (n - 1) for j in range(n)] if n > 1 else [lo]
        self._inv2s2 = 1.0 / (2.0 * self.gains["sigma"] ** 2)
        if hasattr(self, "w") and len(self.w[0]) != n:
            self.reset()  # a new network size starts from zero weights

    def reset(self) -> None:
        n = len(self._centres)
        self.w = [[0.0] * n for _ in range(3)]
        self.h_hat = list(self.model.inertia)
        self.eta = [self.gains["eta0"]] * 3
        self.s = [0.0] * 3

    def basis(self, x) -> list[float]:
        """V(x) of Eq. 3 for input vector ``x``."""
        k = self._inv2s2
        return [math.exp(-sum((xi - c) ** 2 for xi in x) * k) for c in self._centres]

    def update(self, t, x1, x2, xd, xd_dot, xd_ddot):
        g = self.gains
        c1, bl, dt = g["c1"], g["boundary"], self.dt
        mu1, mu2, th = g["mu1"], g["mu2"], g["theta"]
        lo_r, hi_r = g["h_min_ratio"], g["h_max_ratio"]
        inertia = self.model.inertia
        centres, inv2s2, exp = self._centres, self._inv2s2, math.exp
        u = [0.0, 0.0, 0.0]
        for k in range(3):
            z1, z2, z1d, s, m, h, mh = self._surface(k, x1[k], x2[k], xd[k], xd_dot[k])
            # V(x) of Eq. 3 with x = (z1, z2), written out: the same sums as basis()
            v = [exp(-((z1 - c) ** 2 + (z2 - c) ** 2) * inv2s2) for c in centres]
            w = self.w[k]
            eta = self.eta[k]
            phi = mh + sum(map(mul, w, v)) + eta * switch(s, bl) \
                - xd_ddot[k] + c1 * z1d
            hh = self.h_hat[k]
            u[k] = -hh * phi
            hs = h * s
            a = dt * mu1 * hs
            self.w[k] = [wi + a * vi for wi, vi in zip(w, v)]
            hh += dt * mu2 * hs * phi
            lo, hi = lo_r * inertia[k], hi_r * inertia[k]
            self.h_hat[k] = lo if hh < lo else hi if hh > hi else hh
            self.eta[k] = eta + dt * th * h * abs(s)
            self.s[k] = s
        return self._clip(u)

    def internals(self):
        return {"s": tuple(self.s), "eta_hat": tuple(self.eta), "h_hat": tuple(self.h_hat),
                "w_norm": tuple(math.sqrt(sum(x * x for x in w)) for w in self.w)}
