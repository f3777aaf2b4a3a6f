"""Control laws behind one interface (:class:`~.base.AttitudeLaw`), their registry and presets.

The one registry of laws is :data:`LAWS` (name -> class); a law's name, title and MAVLink
parameter prefix are attributes of its class. Laws come from three places:
  * built in: the four below (adding one: its module, and one entry in ``_BUILTIN``);
  * installed packages: the entry-point group ``quadftc_sitl.laws`` (name = law name,
    value = ``package.module:ClassName``);
  * anywhere importable, by spec: ``package.module:ClassName`` (``quadftc run --law``,
    ``quadftc controller --law``, ``simulate(scenario, "pkg.mod:Cls")``).
``make_law(name_or_spec, model, dt, preset="tuned")`` builds any of them; the comparison code never
special-cases a law. Presets live in ``presets.toml`` beside this file (a law with no preset
table flies its defaults).
"""
from __future__ import annotations

import copy
import importlib
import tomllib
from importlib.metadata import entry_points
from pathlib import Path

from .base import AttitudeLaw, AxisModel, Gain
from .nftsmc import ANFTSMC, NNANFTSMC
from .smc import ASMC, SMC

ENTRY_POINT_GROUP = "quadftc_sitl.laws"
_BUILTIN: tuple[type[AttitudeLaw], ...] = (NNANFTSMC, ANFTSMC, ASMC, SMC)
LAWS: dict[str, type[AttitudeLaw]] = {c.name: c for c in _BUILTIN}
PRESETS_FILE = Path(__file__).with_name("presets.toml")


class LawError(KeyError):
    """A law name or spec that does not name a usable law."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


def _check_class(cls, where: str) -> type[AttitudeLaw]:
    if not (isinstance(cls, type) and issubclass(cls, AttitudeLaw)):
        raise LawError(f"{where} is not an AttitudeLaw subclass")
    if not isinstance(cls.name, str) or not cls.name or cls.name == "base":
        raise LawError(f"{where}: a law needs a 'name'")
    return cls


def _load_spec(spec: str) -> type[AttitudeLaw]:
    mod_name, _, cls_name = spec.partition(":")
    if not mod_name or not cls_name:
        raise LawError(f"law spec '{spec}': expected package.module:ClassName")
    try:
        mod = importlib.import_module(mod_name)
    except ImportError as e:
        raise LawError(f"law spec '{spec}': cannot import {mod_name} ({e})") from None
    cls = getattr(mod, cls_name, None)
    if cls is None:
        raise LawError(f"law spec '{spec}': {mod_name} has no {cls_name}")
    return _check_class(cls, f"law spec '{spec}'")


def installed_laws() -> dict[str, type[AttitudeLaw]]:
    """Built-in laws and those installed packages declare (entry points)."""
    out = dict(LAWS)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name in out:
            continue
        try:
            out[ep.name] = _check_class(ep.load(), f"entry point {ep.name} ({ep.value})")
        except Exception:   # a broken third-party package must not break the built-in laws
            continue
    return out


def law_class(name: str) -> type[AttitudeLaw]:
    """The law named ``name`` (registry or entry point) or given as ``module:Class``."""
    if name in LAWS:
        return LAWS[name]
    if ":" in name:
        return _load_spec(name)
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name == name:
            try:
                return _check_class(ep.load(), f"entry point {name} ({ep.value})")
            except LawError:
                raise
            except Exception as e:
                raise LawError(f"law '{name}': entry point {ep.value} failed: {e}") from None
    raise LawError(f"unknown law '{name}' (known: {', '.join(installed_laws())}; or give "
                   "package.module:ClassName)")


def law_title(name: str) -> str:
    try:
        return law_class(name).title
    except LawError:
        return name


_presets_cache: tuple = (None, None)


def presets() -> dict:
    """presets.toml, parsed once per process (again if the file changes); a fresh copy."""
    global _presets_cache
    stamp = PRESETS_FILE.stat().st_mtime_ns
    if _presets_cache[0] != stamp:
        with open(PRESETS_FILE, "rb") as f:
            _presets_cache = (stamp, tomllib.load(f))
    return copy.deepcopy(_presets_cache[1])


def make_law(name: str, model: AxisModel, dt: float, preset: str = "tuned",
             torque_limit=None, **overrides) -> AttitudeLaw:
    cls = law_class(name)
    table = presets().get(preset)
    if table is None:
        raise KeyError(f"unknown preset '{preset}' (known: {', '.join(presets())})")
    gains = dict(table.get(cls.name, {}))
    gains.update(overrides)
    kw = {} if torque_limit is None else {"torque_limit": torque_limit}
    return cls(model, dt, **kw, **gains)


__all__ = ["AttitudeLaw", "AxisModel", "Gain", "LAWS", "LawError", "ENTRY_POINT_GROUP",
           "make_law", "law_class", "law_title", "installed_laws", "presets",
           "NNANFTSMC", "ANFTSMC", "SMC", "ASMC"]
