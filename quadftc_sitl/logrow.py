"""The per-step row of ``/controller/internals``: its fields, defined once, its JSON, and
:class:`FlightLog`, a flight as arrays of such rows.

Neutral ground (no heavy imports, nothing from ``link/`` or ``recording/``): the controller
process lays its rows out from :data:`STEP_FIELDS` (:func:`row_schema`) and formats them with
:class:`JsonRow`; ``quadftc run`` declares the channel with :func:`internals_schema`; the
flight-log reader (``recording.flightlog``) tells the fixed fields from the law's internals by
:data:`INTERNALS_FIXED`.  Adding a logged field: one entry in :data:`STEP_FIELDS`, and its
value where the controller builds the row (``link/controller_node.py``, in this order).  A
flight with the motor FDI (``--fdi watch|supervise``) has the :data:`FDI_FIELDS` after them,
each entry with the function that reads its value (:func:`fdi_values`): adding one is one entry.

Imports neither numpy nor numba (orjson only, a small compiled JSON writer): reading a flight
log (``quadftc report``) needs no compiler.
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field

from orjson import dumps as _dumps
from typing import TYPE_CHECKING

if TYPE_CHECKING:   # annotations only: reading a flight log imports no numpy from here
    import numpy as np

__all__ = ["DOC", "FDI_FIELDS", "FDI_KEYS", "FlightLog", "INTERNALS_FIXED", "INTERNALS_TOPIC", "JsonRow", "SCALARS",
           "STEP_FIELDS", "fdi_values", "internals_row", "internals_schema", "row_schema"]

INTERNALS_TOPIC = "/controller/internals"

# (name, size, scalar, description): the fields of every row, before the law's internals
STEP_FIELDS = (
    ("t_s", 1, True, "simulated time of the state this step answers (s)"),
    ("attitude", 3, False, "roll, pitch, yaw as the controller saw them (rad, paper frame)"),
    ("reference", 3, False, "desired roll, pitch, yaw (rad)"),
    ("error", 3, False, "attitude - reference, yaw wrapped (rad)"),
    ("torque", 3, False, "commanded U_phi, U_theta, U_psi (N m)"),
    ("thrust", 1, True, "commanded U_T (N)"),
    ("motors", 4, False, "motor commands u_1..u_4 as the plant receives them"),
)
# (name, size, scalar, description, value(supervisor, body_rates, altitude_m) -> tuple): the
# motor FDI and the degraded-mode supervisor (controllers/spin.py Supervisor, docs/fdi.md) in the
# rows of a flight that runs them, after STEP_FIELDS; the flight log keeps them apart from the
# law's internals (FlightLog.extra["fdi"])
FDI_FIELDS = (
    ("fdi_estimate", 4, False, "each motor's single-motor loss estimate (0 healthy, 1 lost)",
     lambda s, w, z: s.fdi.estimates()),
    ("fdi_motor", 1, True, "motor declared failed (0: none)", lambda s, w, z: (s.fdi.motor,)),
    ("fdi_loss", 1, True, "the declared motor's loss as estimated (0: none)",
     lambda s, w, z: (s.fdi.loss,)),
    ("fdi_onset_s", 1, True, "when the declared fault began, as estimated (s; 0: none)",
     lambda s, w, z: (s.fdi.onset_s if s.fdi.motor else 0.0,)),
    ("fdi_mode", 1, True, "supervisor: 0 nominal, 1 reallocated, 2 relaxed hover (yaw free), "
     "3 de-spin after a hand-back",
     lambda s, w, z: (s.mode,)),
    ("body_rates", 3, False, "body rates p, q, r the FDI saw (rad/s, FLU): the spin rate",
     lambda s, w, z: w),
    ("altitude_m", 1, True, "altitude (m; the row's attitude's source: --px4 the truth)",
     lambda s, w, z: (z,)),
)
FDI_KEYS = tuple(f[0] for f in FDI_FIELDS)
INTERNALS_FIXED = tuple(f[0] for f in STEP_FIELDS)
# these fields are JSON numbers, every other one a list (of 1 too)
SCALARS = tuple(f[0] for f in STEP_FIELDS + FDI_FIELDS if f[2])
DOC = {f[0]: f[3] for f in STEP_FIELDS + FDI_FIELDS}
DOC.update({
    "s": "sliding variable per axis", "eta_hat": "switching-gain estimate per axis",
    "h_hat": "estimate of h = I / gamma per axis", "w_norm": "|W| of the RBF weights per axis",
    "k_hat": "ASMC adaptive gain per axis",
    "estimate": "PX4 mode: roll, pitch, yaw the law flew on (the filter's, or the truth)",
})


@dataclass
class FlightLog:
    """A flight as arrays (one row per step): what the comparison, figures and tests read.
    Filled by ``sim.simulate`` (in process) and ``recording.flightlog.load_flight`` (from an
    MCAP)."""
    law: str
    scenario: str
    t: np.ndarray
    attitude: np.ndarray        # (n, 3) rad, paper frame
    reference: np.ndarray       # (n, 3)
    error: np.ndarray           # (n, 3) wrapped
    motors: np.ndarray          # (n, 4) commanded (as the plant received them)
    losses: np.ndarray          # (n, 4) in force
    internals: dict[str, np.ndarray] = field(default_factory=dict)   # name -> (n, 3)
    fault_times: list[float] = field(default_factory=list)
    extra: dict = field(default_factory=dict)


def row_schema(internals: dict, fdi: bool = False) -> list[tuple[str, int]]:
    """[(name, n)] of a row: :data:`STEP_FIELDS`, with ``fdi`` the :data:`FDI_FIELDS`, then
    the law's ``internals()`` in order."""
    return [(f[0], f[1]) for f in STEP_FIELDS + (FDI_FIELDS if fdi else ())] + \
        [(k, len(v)) for k, v in internals.items()]


def fdi_values(sup, body_rates, altitude_m: float) -> list[float]:
    """The :data:`FDI_FIELDS` of a row, flat, in order, from the supervisor after its step."""
    out: list[float] = []
    for f in FDI_FIELDS:
        out.extend(f[4](sup, body_rates, altitude_m))
    return out


class JsonRow:
    """JSON of a row of floats with a fixed layout, e.g. the controller's per-step internals.

    ``layout``: [(key, n)], n = None for a scalar, else a list of n values; ``values``: the
    flat tuple of floats.  :meth:`encode` gives the bytes of ``FlightRecorder.json(topic,
    as_dict(values))`` (``json`` with ``float.__repr__`` for every float) without building the
    dict or walking it: orjson writes the floats (Ryu's shortest round trip: the digits
    ``float.__repr__`` writes, ~10x faster than it, which was most of a row's cost after a
    flight), they go into a ``%``-template made once (``{"t_s":%s,"attitude":[%s,%s,%s],...}``),
    and the few written in another notation than Python's (an exponent: ``1e-7`` for
    ``1e-07``; 1e-5 <= |x| < 1e-4 written positionally) are written by ``float.__repr__``.
    ``tests/test_recording_jsonrow.py`` checks the bytes against ``json`` over every exponent.
    JSON has no NaN/inf: a row holding one gives None (the caller takes the slow path, which
    writes null as ``json()`` does).
    """

    def __init__(self, layout: list[tuple[str, int | None]]) -> None:
        self.layout = [(str(k), None if n is None else int(n)) for k, n in layout]
        parts = []
        for key, n in self.layout:
            item = "%s" if n is None else "[" + ",".join(["%s"] * n) + "]"
            parts.append(json.dumps(key) + ":" + item)
        self.template = ("{" + ",".join(parts) + "}").encode()
        self.size = sum(1 if n is None else n for _, n in self.layout)

    def encode(self, values: tuple) -> bytes | None:
        s = sum(values)
        if s - s:   # NaN: a NaN or an inf among the values (or an overflow: slow path, same result)
            return None
        try:
            raw = _dumps(values)   # "[v0,v1,...]" (a tuple of floats: a JSON array)
        except TypeError:          # not plain floats (numpy's): the caller's json() path
            return None
        if b"e-" in raw or b"0.0000" in raw:
            # 0 < |x| < 1e-4: float.__repr__ writes an exponent, padded (1e-07, 1.5e-05), orjson
            # none (0.000015) or unpadded (1e-7): those as float.__repr__ writes them
            raw = _dumps([repr(x) if -1e-4 < x < 1e-4 and x else x for x in values]).replace(
                b'"', b"")
        return self.template % tuple(raw[1:-1].split(b","))

    def as_dict(self, values: tuple) -> dict:
        out, i = {}, 0
        for key, n in self.layout:
            if n is None:
                out[key] = values[i]
                i += 1
            else:
                out[key] = list(values[i:i + n])
                i += n
        return out


def internals_row(fields) -> JsonRow:
    """The ``/controller/internals`` row for the controller's schema ``[(name, n)]``."""
    return JsonRow([(name, None if name in SCALARS else int(n)) for name, n in fields])


def _number_array(n: int, doc: str) -> dict:
    return {"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n,
            "description": doc}


def internals_schema(fields) -> dict:
    """JSON Schema of the ``/controller/internals`` rows for a law's ``[(name, n)]`` layout.

    Single-string types and ``items`` of one type, as Foxglove's schema reader wants (see
    ``recording.schemas``), so its Plot panel can plot ``/controller/internals.s[0]``.
    """
    props = {}
    for name, n in fields:
        doc = DOC.get(name, name)
        props[name] = ({"type": "number", "description": doc} if name in SCALARS
                       else _number_array(int(n), doc))
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": "quadftc.controller.internals", "type": "object",
            "properties": props, "required": [name for name, _ in fields]}
