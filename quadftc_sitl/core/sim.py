"""Moved to :mod:`quadftc_sitl.sim` (the assembly of plant + controller + scenario sits above
``core/`` and ``controllers/``). This re-export keeps the old import path working while other
branches move over; it imports nothing at core import time."""


def __getattr__(name):
    from .. import sim
    return getattr(sim, name)
