"""One interface for every attitude control law.

A law sees the attitude subsystem of Eq. 10 per axis k (roll, pitch, yaw):
    X1k' = X2k,   X2k' = f_k(x) + g_k γ_k u_k + d_k
through the controller's *model* (nominal inertia and drag; the plant may differ), and returns
the three torques (U_φ, U_θ, U_ψ). Everything adaptive lives inside the object; ``reset`` puts it
back to its initial estimates; ``internals`` exposes it for logging. Gains are named floats with
ranges, so a ground station can read and set them (MAVLink parameter protocol).

Laws are stepped at a fixed ``dt``; adaptive laws integrate with forward Euler over that step.
"""
from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Gain:
    default: float
    lo: float
    hi: float
    doc: str


@dataclass(frozen=True)
class AxisModel:
    """The controller's model of Eq. 10: nominal inertia I_k and drag K4..K6."""
    inertia: tuple[float, float, float]
    drag: tuple[float, float, float]

    def f(self, rates) -> tuple[float, float, float]:
        """f(x) of Eq. 10 (gyroscopic coupling and drag), from the rates φ', θ', ψ'."""
        i1, i2, i3 = self.inertia
        k4, k5, k6 = self.drag
        p, q, r = rates
        return (((i2 - i3) * q * r - k4 * p) / i1,
                ((i3 - i1) * p * r - k5 * q) / i2,
                ((i1 - i2) * p * q - k6 * r) / i3)


def sig(x: float, a: float) -> float:
    """sig(x)^a = |x|^a sign(x)."""
    return math.copysign(abs(x) ** a, x) if x else 0.0


def switch(s: float, width: float) -> float:
    """sign(s), or sat(s / width) when a boundary layer of that width is set (documented option)."""
    if width <= 0:
        return 1.0 if s > 0 else -1.0 if s < 0 else 0.0
    v = s / width
    return 1.0 if v > 1 else -1.0 if v < -1 else v


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


class AttitudeLaw:
    """Base class: gains, parameters, reset. Subclasses implement ``update`` and ``internals``."""

    name = "base"
    title = "base"
    GAINS: dict[str, Gain] = {}
    INTERNALS: tuple[str, ...] = ()

    def __init__(self, model: AxisModel, dt: float, torque_limit=(math.inf,) * 3, **gains):
        self.model = model
        self.dt = float(dt)
        self.torque_limit = tuple(torque_limit)
        self.gains = {k: g.default for k, g in self.GAINS.items()}
        for k, v in gains.items():
            self.gains[k] = self._checked(k, v)
        self._gains_changed()   # once, on the whole set: pairs like p, l are checked together
        self.reset()

    # -- parameters -------------------------------------------------------------------------
    def _checked(self, name: str, value: float) -> float:
        if name not in self.GAINS:
            raise KeyError(f"{self.name} has no gain '{name}' (has: {', '.join(self.GAINS)})")
        g = self.GAINS[name]
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{self.name}.{name} must be a number, got {value!r}") from None
        if not math.isfinite(v) or not g.lo <= v <= g.hi:
            raise ValueError(f"{self.name}.{name} must be in [{g.lo:g}, {g.hi:g}], got {value!r}")
        return v

    def set_param(self, name: str, value: float) -> None:
        """Set one gain; refuses unknown names, values outside the gain's range, and values
        that break a constraint between gains (the gain then keeps its old value)."""
        v = self._checked(name, value)
        old = self.gains[name]
        self.gains[name] = v
        try:
            self._gains_changed()
        except ValueError:
            self.gains[name] = old
            self._gains_changed()
            raise

    def _gains_changed(self) -> None:
        """Hook for laws that precompute from gains."""

    def reset(self) -> None:
        raise NotImplementedError

    def update(self, t: float, x1, x2, xd, xd_dot, xd_ddot) -> tuple[float, float, float]:
        """Torques (U_φ, U_θ, U_ψ) for attitude ``x1``, rates ``x2`` and reference derivatives."""
        raise NotImplementedError

    def internals(self) -> dict[str, tuple[float, float, float]]:
        """Per-axis internal signals for logging: at least ``s``; adaptive estimates if any."""
        raise NotImplementedError

    def _clip(self, u: list[float]) -> tuple[float, float, float]:
        """Last line of defence: a finite torque inside what the rotors can make."""
        out = []
        for v, lim in zip(u, self.torque_limit):
            if not math.isfinite(v):
                v = 0.0  # cannot happen with finite inputs; never pass a NaN on to a motor
            out.append(-lim if v < -lim else lim if v > lim else v)
        return tuple(out)
