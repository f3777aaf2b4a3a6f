"""Control laws behind one interface (:class:`~.base.AttitudeLaw`), and their gain presets.

``make_law(name, model, dt, preset="tuned")`` builds any of them; the comparison code never
special-cases a law. Presets live in ``presets.toml`` beside this file.
"""
from __future__ import annotations

import tomllib
from pathlib import Path

from .base import AttitudeLaw, AxisModel
from .nftsmc import ANFTSMC, NNANFTSMC
from .smc import ASMC, SMC

LAWS: dict[str, type[AttitudeLaw]] = {c.name: c for c in (NNANFTSMC, ANFTSMC, ASMC, SMC)}
PRESETS_FILE = Path(__file__).with_name("presets.toml")


def presets() -> dict:
    with open(PRESETS_FILE, "rb") as f:
        return tomllib.load(f)


def make_law(name: str, model: AxisModel, dt: float, preset: str = "tuned",
             torque_limit=None, **overrides) -> AttitudeLaw:
    if name not in LAWS:
        raise KeyError(f"unknown law '{name}' (known: {', '.join(LAWS)})")
    table = presets().get(preset)
    if table is None:
        raise KeyError(f"unknown preset '{preset}' (known: {', '.join(presets())})")
    gains = dict(table.get(name, {}))
    gains.update(overrides)
    kw = {} if torque_limit is None else {"torque_limit": torque_limit}
    return LAWS[name](model, dt, **kw, **gains)


__all__ = ["AttitudeLaw", "AxisModel", "LAWS", "make_law", "presets",
           "NNANFTSMC", "ANFTSMC", "SMC", "ASMC"]
