"""JSON of a row of floats with a fixed layout (the controller's per-step internals), fast.

No heavy imports: the controller process uses it too (it formats its rows while the vehicle
integrates the step, so the recorder only writes them).
"""
from __future__ import annotations

import json

__all__ = ["JsonRow", "internals_row"]

# /controller/internals: these fields are scalars, every other one a list (of 1 too)
SCALARS = ("t_s", "thrust")


class JsonRow:
    """JSON of a row of floats with a fixed layout, e.g. the controller's per-step internals.

    ``layout``: [(key, n)], n = None for a scalar, else a list of n values; ``values``: the
    flat tuple of floats.  :meth:`encode` fills a ``%``-template made once
    (``{"t_s":%r,"attitude":[%r,%r,%r],...}``): ``json`` writes a float as ``float.__repr__``,
    so the bytes are those of ``FlightRecorder.json(topic, as_dict(values))``, without building
    the dict or walking it (the floats' repr is most of what is left).  JSON has no NaN/inf: a row holding one gives None (the caller takes the slow
    path, which writes null as ``json()`` does).
    """

    def __init__(self, layout: list[tuple[str, int | None]]) -> None:
        self.layout = [(str(k), None if n is None else int(n)) for k, n in layout]
        parts = []
        for key, n in self.layout:
            item = "%r" if n is None else "[" + ",".join(["%r"] * n) + "]"
            parts.append(json.dumps(key) + ":" + item)
        self.template = "{" + ",".join(parts) + "}"
        self.size = sum(1 if n is None else n for _, n in self.layout)

    def encode(self, values: tuple) -> bytes | None:
        s = sum(values)
        if s - s:   # NaN: a NaN or an inf among the values (or an overflow: slow path, same result)
            return None
        return (self.template % values).encode()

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
