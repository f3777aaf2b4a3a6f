"""The vehicle's parameters (MAVLink parameter protocol, the vehicle component's side).

One table, :data:`SIM_PARAMS`: each parameter has its range, its documentation, how to read it
from the node and how to set it (``None``: read only). The list is fixed (ten SIM_* entries),
so its count and indices are what a ground station is told on its first request and never
change. A write is checked here (finite, in range, the setter's own rule) before anything
changes; the node answers PARAM_VALUE with the value in force either way.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

from ..core.faults import FaultValueError
from ..core.wire import f32_decimal


@dataclass(frozen=True)
class SimParam:
    name: str
    lo: float
    hi: float
    doc: str
    get: Callable[[object], float]
    set: Callable[[object, float], None] | None = None   # None: read only

    @property
    def readonly(self) -> bool:
        return self.set is None


def _motor(i: int) -> SimParam:
    def get(n):
        return n.plant.faults.loss[i - 1]

    def set_(n, v):
        n.set_fault(i, f32_decimal(v), f"SIM_MOT{i}_LOSS")
    doc = "loss of effectiveness of motor %d%s" % (i, " (0 healthy, 1 off)" if i == 1 else "")
    return SimParam(f"SIM_MOT{i}_LOSS", 0.0, 1.0, doc, get, set_)


def _set_lockstep(n, v: float) -> None:
    if v not in (0.0, 1.0):
        raise ValueError("must be 0 or 1")
    n.set_lockstep(v == 1.0)


SIM_PARAMS = (
    *(_motor(i) for i in range(1, 5)),
    SimParam("SIM_LOCKSTEP", 0.0, 1.0, "1 lockstep (deterministic), 0 real time",
             lambda n: 1.0 if n.lockstep else 0.0, _set_lockstep),
    SimParam("SIM_SPEED", 0.01, 1000.0, "real-time factor in real-time mode",
             lambda n: n.speed, lambda n, v: n.set_speed(v)),
    SimParam("SIM_PAUSE_AT", -1.0, 1e7, "pause before the step starting at this sim time "
             "(s, rounded to the step); < 0 off", lambda n: n.pause_at,
             lambda n, v: n.set_pause_at(v)),
    SimParam("SIM_TIMEOUT_MS", 1.0, 60000.0, "lockstep: re-send the state after this (wall ms)",
             lambda n: n.timeout_s * 1000.0, lambda n, v: setattr(n, "timeout_s", v / 1000.0)),
    SimParam("SIM_TIME", 0.0, math.inf, "simulated time (s), read only", lambda n: n.plant.t),
    SimParam("SIM_DT", 0.0, math.inf, "step (s), read only", lambda n: n.dt),
)
SIM_INDEX = {p.name: i for i, p in enumerate(SIM_PARAMS)}


class ParamTable:
    """The vehicle component's parameter list over a node (values read live from it)."""

    def __init__(self, node, table=SIM_PARAMS):
        self.node = node
        self.table = table
        self.index_of = {p.name: i for i, p in enumerate(table)}

    def count(self) -> int:
        return len(self.table)

    def by_index(self, i: int) -> tuple[str, float] | None:
        if 0 <= i < len(self.table):
            p = self.table[i]
            return p.name, float(p.get(self.node))
        return None

    def index(self, name: str) -> int | None:
        return self.index_of.get(name)

    def set(self, name: str, value: float) -> str | None:
        """Set ``name``; returns None when done, else why it was refused (nothing changed)."""
        p = self.table[self.index_of[name]]
        if p.readonly:
            return "is read only"
        if not math.isfinite(value) or not p.lo <= value <= p.hi:
            return f"must be in [{p.lo:g}, {p.hi:g}], got {value!r}"
        try:
            p.set(self.node, value)
        except (FaultValueError, ValueError) as e:
            return str(e)
        return None
