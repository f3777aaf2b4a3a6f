"""Faults and uncertainty in the plant, never shown to the controller (passive FTC).

Per-motor loss of effectiveness ``loss_i`` in [0, 1] (0 healthy, 1 motor off): the rotor produces
``(1 - loss_i) u_i`` of what it is commanded (docs/derivations.md, "Plant and frames").
Disturbances are the angular accelerations d_k of Eq. 10 (Eq. 8's ζ4..ζ6), constant or
sinusoidal. This module is the data (it loads without numba: ``quadftc report`` rebuilds a
scenario from it); the per-step parts (``apply_loss_into``, ``set_loss``, ``zeta_into``) and
the plant's :class:`FaultState` are compiled, in ``faults_jit.py``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np


class FaultValueError(ValueError):
    """A fault request outside what the model allows (unknown motor, loss outside [0, 1])."""


N_MOTORS = 4


def check_fault(motor: int, loss: float) -> None:
    """Refuse a fault before it touches anything. ``motor`` is 1..4, or 0 for all motors."""
    if isinstance(motor, bool) or not isinstance(motor, int) or not 0 <= motor <= N_MOTORS:
        raise FaultValueError(f"motor must be 1..{N_MOTORS} (or 0 for all), got {motor!r}")
    if not isinstance(loss, (int, float)) or not math.isfinite(loss) or not 0.0 <= loss <= 1.0:
        raise FaultValueError(f"loss must be a number in [0, 1], got {loss!r}")


# MAV_CMD_INJECT_FAILURE's numbers (MAVLink common.xml FAILURE_UNIT / FAILURE_TYPE), kept here as
# plain ints so the core needs no MAVLink library.
FAILURE_UNIT_SYSTEM_MOTOR = 101
FAILURE_TYPE_OK, FAILURE_TYPE_OFF, FAILURE_TYPE_SLOW = 0, 1, 5
FAILURE_TYPE_NAMES = {FAILURE_TYPE_OK: "OK", FAILURE_TYPE_OFF: "OFF", FAILURE_TYPE_SLOW: "SLOW"}


class FaultRequest(NamedTuple):
    """A fault asked for by MAV_CMD_INJECT_FAILURE: set ``motor`` (0 = all) to ``loss``."""
    motor: int
    loss: float
    kind: str          # "OK", "OFF" or "SLOW"


def parse_inject_failure(unit: float, failure_type: float, instance: float, loss: float,
                         to_decimal=lambda x: x) -> FaultRequest:
    """MAV_CMD_INJECT_FAILURE param1..param4 -> the fault, or FaultValueError saying why not.

    param1 unit: only FAILURE_UNIT_SYSTEM_MOTOR (101); param2 type: OK (0) clears, OFF (1) loss 1,
    SLOW (5) loss = param4 (MAVLink has no loss-of-effectiveness type; "slower than commanded"
    is the closest); param3 = motor 1..4, 0 = all. A parameter is checked only when the type
    uses it: param4 is read for SLOW only, so OK/OFF accept anything there (MAVSDK sends NaN,
    as the command protocol allows for unused parameters); param5..7 are never read.
    ``to_decimal`` maps the float32 loss to the decimal it was written as (``wire.f32_decimal``).
    """
    for i, v in ((1, unit), (2, failure_type), (3, instance)):
        if not math.isfinite(v):
            raise FaultValueError(f"param{i} must be finite, got {v!r}")
    if unit != FAILURE_UNIT_SYSTEM_MOTOR:
        raise FaultValueError(f"unit {unit:g} unsupported (only {FAILURE_UNIT_SYSTEM_MOTOR} = "
                              "FAILURE_UNIT_SYSTEM_MOTOR)")
    if failure_type not in FAILURE_TYPE_NAMES:
        raise FaultValueError(f"failure type {failure_type:g} unsupported (0 OK, 1 OFF, 5 SLOW "
                              "with param4 = loss)")
    if instance != int(instance):
        raise FaultValueError(f"motor must be 1..{N_MOTORS} (or 0 for all), got {instance:g}")
    ftype = int(failure_type)
    if ftype == FAILURE_TYPE_OK:
        value = 0.0
    elif ftype == FAILURE_TYPE_OFF:
        value = 1.0
    else:
        value = float(to_decimal(loss))
    check_fault(int(instance), value)
    return FaultRequest(int(instance), value, FAILURE_TYPE_NAMES[ftype])


@dataclass(frozen=True)
class FaultEvent:
    """At simulated time ``t_s``, set ``motor`` (1..4, 0 = all) to ``loss``."""
    t_s: float
    motor: int
    loss: float


@dataclass(frozen=True)
class FaultSchedule:
    """A time-ordered list of fault events (a scenario's ``[[fault]]`` tables, expanded).

    An event takes effect on the first step whose start time is at or after ``t_s``.
    """
    events: tuple[FaultEvent, ...] = ()

    def __post_init__(self):
        for e in self.events:
            check_fault(e.motor, e.loss)
        object.__setattr__(self, "events", tuple(sorted(self.events, key=lambda e: e.t_s)))

    def losses_at(self, t_s: float, n: int = N_MOTORS) -> tuple[float, ...]:
        """The per-motor loss in force at ``t_s`` (for checks and plots)."""
        loss = [0.0] * n
        for e in self.events:   # (no FaultState here: this module loads without numba)
            if e.t_s <= t_s + 1e-12:
                for i in range(n) if e.motor == 0 else (e.motor - 1,):
                    loss[i] = float(e.loss)
        return tuple(loss)

    def onsets(self) -> list[float]:
        """Times at which some motor's loss changes (fault on or off): the comparison's marks."""
        out, prev = [], None
        for e in self.events:
            cur = self.losses_at(e.t_s)
            if cur != prev and (prev is not None or any(cur)):
                if not out or out[-1] != e.t_s:
                    out.append(e.t_s)
            prev = cur
        return out


class DisturbanceConst(NamedTuple):
    """:class:`Disturbance` as the compiled :func:`zeta_into` reads it."""
    offset_rad_s2: tuple[float, float, float]
    amplitude_rad_s2: tuple[float, float, float]
    frequency_hz: float
    phase_rad: tuple[float, float, float]


@dataclass(frozen=True)
class Disturbance:
    """d_k(t) = offset_k + amplitude_k sin(2π f t + phase_k), in rad/s² on roll, pitch, yaw."""
    offset_rad_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    amplitude_rad_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    frequency_hz: float = 0.0
    phase_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def const(self) -> DisturbanceConst:
        f3 = lambda v: tuple(float(x) for x in v)  # noqa: E731
        return DisturbanceConst(f3(self.offset_rad_s2), f3(self.amplitude_rad_s2),
                                float(self.frequency_hz), f3(self.phase_rad))

    def zeta(self, t_s: float) -> tuple[float, ...]:
        """ζ1..ζ6 of Eq. 8 (translational terms zero)."""
        from .faults_jit import zeta_into
        out = np.empty(6)
        zeta_into(self.const(), float(t_s), out)
        return tuple(out.tolist())
