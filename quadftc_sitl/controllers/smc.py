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
"""
from __future__ import annotations

from .base import AttitudeLaw, Gain, switch, wrap_pi


class SMC(AttitudeLaw):
    name = "smc"
    title = "SMC"
    GAINS = {
        "lambda": Gain(5.0, 0.0, 1e3, "λ, surface slope s = e' + λ e (1/s)"),
        "K": Gain(10.0, 0.0, 1e6, "switching gain (rad/s²)"),
        "boundary": Gain(0.05, 0.0, 10.0, "φ, boundary layer of sat(s/φ) (rad/s); 0 = sign"),
    }
    INTERNALS = ("s",)

    def reset(self) -> None:
        self.s = [0.0] * 3

    def _gain(self, k: int) -> float:
        return self.gains["K"]

    def _adapt(self, k: int, s: float) -> None:
        pass

    def update(self, t, x1, x2, xd, xd_dot, xd_ddot):
        lam, bl = self.gains["lambda"], self.gains["boundary"]
        f = self.model.f(x2)
        inertia = self.model.inertia
        u = [0.0, 0.0, 0.0]
        for k in range(3):
            e = x1[k] - xd[k]
            if k == 2:
                e = wrap_pi(e)
            ed = x2[k] - xd_dot[k]
            s = ed + lam * e
            u[k] = inertia[k] * (-f[k] + xd_ddot[k] - lam * ed - self._gain(k) * switch(s, bl))
            self._adapt(k, s)
            self.s[k] = s
        return self._clip(u)

    def internals(self):
        return {"s": tuple(self.s)}


class ASMC(SMC):
    name = "asmc"
    title = "ASMC"
    GAINS = {
        "lambda": SMC.GAINS["lambda"],
        "K0": Gain(1.0, 0.0, 1e6, "initial switching gain K̂(0) (rad/s²)"),
        "gamma": Gain(100.0, 0.0, 1e9, "γ, adaptation rate of K̂"),
        "K_max": Gain(1e4, 0.0, 1e9, "upper bound of K̂ (projection)"),
        "boundary": SMC.GAINS["boundary"],
    }
    INTERNALS = ("s", "k_hat")

    def reset(self) -> None:
        super().reset()
        self.k_hat = [self.gains["K0"]] * 3

    def _gain(self, k: int) -> float:
        return self.k_hat[k]

    def _adapt(self, k: int, s: float) -> None:
        a = abs(s)
        if a > self.gains["boundary"]:
            kh = self.k_hat[k] + self.dt * self.gains["gamma"] * a
            self.k_hat[k] = min(kh, self.gains["K_max"])

    def internals(self):
        return {"s": tuple(self.s), "k_hat": tuple(self.k_hat)}
