"""One interface for every attitude control law.

A law sees the attitude subsystem of Eq. 10 per axis k (roll, pitch, yaw):
    X1k' = X2k,   X2k' = f_k(x) + g_k γ_k u_k + d_k
through the controller's *model* (nominal inertia and drag; the plant may differ), and returns
the three torques (U_φ, U_θ, U_ψ). Everything adaptive lives inside the object; ``reset`` puts it
back to its initial estimates; ``internals`` exposes it for logging. Gains are named floats with
ranges, so a ground station can read and set them (MAVLink parameter protocol).

Laws are stepped at a fixed ``dt``; adaptive laws integrate with forward Euler over that step.

Two kinds of law behind the one interface:
  * **compiled** (the built-in four): the class is a thin Python shell holding the law's state in
    a float64 array and its gains as a named tuple (``make_gains``); ``update`` calls the law's
    compiled ``step(g, model, dt, torque_limit, state, obs, ref, tau)``, which the SITL
    controller process and the in-process flight loop (``fly``) call too;
  * **plain Python** (bring your own, ``docs/own_law.md``): subclass :class:`AttitudeLaw`, set
    ``name``/``title``/``param_prefix``/``GAINS``/``INTERNALS`` and write ``reset``, ``update``
    and ``internals`` in Python. It flies through the same plant, wire and mixer code.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from ..core.jit import entry, njit
from ..core.wire import N_OBS


@dataclass(frozen=True)
class Gain:
    default: float
    lo: float
    hi: float
    doc: str


class AxisModel(NamedTuple):
    """The controller's model of Eq. 10: nominal inertia I_k and drag K4..K6."""
    inertia: tuple[float, float, float]
    drag: tuple[float, float, float]

    @classmethod
    def of(cls, inertia, drag) -> "AxisModel":
        return cls(tuple(float(v) for v in inertia), tuple(float(v) for v in drag))

    def f(self, rates) -> tuple[float, float, float]:
        """f(x) of Eq. 10 (gyroscopic coupling and drag), from the rates φ', θ', ψ'."""
        return model_f(self, float(rates[0]), float(rates[1]), float(rates[2]))


@njit
def model_f(model, p, q, r):
    """f(x) of Eq. 10: ((I2 - I3) q r - K4 p) / I1, and cyclically."""
    i1, i2, i3 = model.inertia
    k4, k5, k6 = model.drag
    return (((i2 - i3) * q * r - k4 * p) / i1,
            ((i3 - i1) * p * r - k5 * q) / i2,
            ((i1 - i2) * p * q - k6 * r) / i3)


@njit
def sig(x, a):
    """sig(x)^a = |x|^a sign(x)."""
    return math.copysign(abs(x) ** a, x) if x != 0.0 else 0.0


@njit
def switch(s, width):
    """sign(s), or sat(s / width) when a boundary layer of that width is set (documented option;
    docs/derivations.md, "Boundary layer in discrete time")."""
    if width <= 0:
        return 1.0 if s > 0 else -1.0 if s < 0 else 0.0
    v = s / width
    return 1.0 if v > 1 else -1.0 if v < -1 else v


@njit
def wrap_pi(a):
    return (a + math.pi) % (2 * math.pi) - math.pi


@njit
def clip_torques(tau, lim):
    """Last line of defence: a finite torque inside what the rotors can make."""
    for k in range(3):
        v = tau[k]
        if not math.isfinite(v):
            v = 0.0   # cannot happen with finite inputs; never pass a NaN on to a motor
        tau[k] = -lim[k] if v < -lim[k] else lim[k] if v > lim[k] else v


class AttitudeLaw:
    """Base class: gains, parameters, reset. Subclasses implement ``reset``/``update``/
    ``internals`` (plain Python) or set the compiled ``step``/``internals_into``/``fly``."""

    name = "base"
    title = "base"
    param_prefix = ""        # MAVLink parameter names: <prefix>_<GAIN> (default: NAME[:4])
    GAINS: dict[str, Gain] = {}
    INTERNALS: tuple[str, ...] = ()
    # compiled laws: step(g, model, dt, torque_limit, state, obs, ref, tau),
    # internals_into(g, state, out (len(INTERNALS), 3)), fly(law, ctl, plant, events, k0, k1, out),
    # frame(law, ctl, rx, n, tx, ids, scratch, block, tap, keep, wall_ns) (closedloop.py)
    step = None
    internals_into = None
    fly = None
    frame = None

    def __init__(self, model: AxisModel, dt: float, torque_limit=(math.inf,) * 3, **gains):
        self.model = AxisModel.of(*model)
        self.dt = float(dt)
        self.torque_limit = tuple(float(v) for v in torque_limit)
        if len(self.torque_limit) != 3 or any(not v > 0 for v in self.torque_limit):
            raise ValueError(f"{self.name}: torque_limit must be three positive numbers")
        self.gains = {k: g.default for k, g in self.GAINS.items()}
        for k, v in gains.items():
            self.gains[k] = self._checked(k, v)
        self._gains_changed()   # once, on the whole set: pairs like p, l are checked together
        self.reset()

    @classmethod
    def prefix(cls) -> str:
        return cls.param_prefix or cls.name.upper()[:4]

    @property
    def compiled(self) -> bool:
        return type(self).step is not None

    # -- parameters -------------------------------------------------------------------------
    def _checked(self, name: str, value: float) -> float:
        if name not in self.GAINS:
            raise KeyError(f"{self.name} has no gain '{name}' (has: {', '.join(self.GAINS)})")
        g = self.GAINS[name]
        if isinstance(value, bool):
            raise ValueError(f"{self.name}.{name} must be a number, got {value!r}")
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
        """Check constraints between gains and rebuild what the compiled step reads."""
        if self.compiled:
            self.g = self.make_gains()

    def make_gains(self):
        """The gains (and what is precomputed from them) as the named tuple ``step`` reads."""
        raise NotImplementedError

    # -- state ------------------------------------------------------------------------------
    def initial_state(self) -> np.ndarray:
        raise NotImplementedError

    def reset(self) -> None:
        if not self.compiled:
            raise NotImplementedError
        self.state = self.initial_state()
        self._obs = np.zeros(N_OBS)
        self._ref = np.zeros(9)
        self._tau = np.zeros(3)
        self._internals = np.zeros((len(self.INTERNALS), 3))
        # entry points for these argument types (core/jit.py): no per-call type dispatch
        cls = type(self)
        self._step = entry(cls.step, self.g, self.model, self.dt, self.torque_limit,
                           self.state, self._obs, self._ref, self._tau, key=cls)
        self._internals_into = entry(cls.internals_into, self.g, self.state, self._internals,
                                     key=cls)

    def step_arrays(self, obs, ref, tau) -> None:
        """One step on arrays: ``obs`` (core.wire O_*), ``ref`` = (Xd, Xd', Xd''), ``tau`` out."""
        self._step(self.g, self.model, self.dt, self.torque_limit, self.state, obs, ref, tau)

    def update(self, t: float, x1, x2, xd, xd_dot, xd_ddot) -> tuple[float, float, float]:
        """Torques (U_φ, U_θ, U_ψ) for attitude ``x1``, rates ``x2`` and reference derivatives."""
        if not self.compiled:
            raise NotImplementedError
        obs, ref = self._obs, self._ref
        obs[0] = t
        obs[1:4] = x1
        obs[4:7] = x2
        ref[0:3] = xd
        ref[3:6] = xd_dot
        ref[6:9] = xd_ddot
        if not (np.isfinite(obs).all() and np.isfinite(ref).all()):
            raise ValueError(f"{self.name}: non-finite state or reference")
        self.step_arrays(obs, ref, self._tau)
        return tuple(self._tau.tolist())

    def internals_array(self) -> np.ndarray:
        out = self._internals
        self._internals_into(self.g, self.state, out)
        return out.copy()

    def internals(self) -> dict[str, tuple[float, float, float]]:
        """Per-axis internal signals for logging: at least ``s``; adaptive estimates if any."""
        if not self.compiled:
            raise NotImplementedError
        out = self._internals
        self._internals_into(self.g, self.state, out)
        rows = out.tolist()
        return {k: tuple(r) for k, r in zip(self.INTERNALS, rows)}

    def _clip(self, u) -> tuple[float, float, float]:
        """For plain-Python laws: a finite torque inside what the rotors can make. ValueError
        for anything but three numbers (never handed on to compiled code)."""
        try:
            vals = [float(v) for v in u]
        except (TypeError, ValueError):
            raise ValueError(f"{self.name}: update() must return three torques, got {u!r}") \
                from None
        if len(vals) != 3:
            raise ValueError(f"{self.name}: update() must return three torques, got {u!r}")
        tau = np.array(vals, dtype=np.float64)
        clip_torques(tau, self.torque_limit)
        return tuple(tau.tolist())
