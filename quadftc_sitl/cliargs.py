"""The one command-line convention of ``quadftc`` (docs/cli.md): every command that takes the
same thing takes it under the same flag, from here.

    SCENARIO            positional, a file or a shipped name (default scenario2; lemma1: nominal)
    --law A[,B] ...     laws: comma-separated and/or repeated (``all``: every built-in law)
    --preset NAME       gain preset of controllers/presets.toml
    --out DIR           where a command writes its results (flights, databases)
    -o, --output FILE   the one file a command writes
    --figures DIR       where figures go (default: beside the results); --no-figures: none
    --json FILE         the numbers as JSON
    --csv DIR           CSV files into DIR
    --*-timeout-s S     every timeout, in seconds

Old spellings (``--laws``, ``--scenario``, ``--timeout-ms`` ...) still parse, hidden from
``--help``. Bad values are refused by :class:`UsageError`: one line, exit status 2.
Nothing here imports numba or the flight core (``quadftc --help`` stays light).
"""
from __future__ import annotations

import argparse
import math
import tomllib
from importlib import resources

ALL_LAWS = "all"


class UsageError(ValueError):
    """A bad command-line value: ``quadftc`` prints it on one line and exits with status 2."""


def preset_names() -> tuple[str, ...]:
    """The presets of the shipped presets.toml, read as package data (no numba import)."""
    with resources.files("quadftc_sitl").joinpath("controllers/presets.toml").open("rb") as f:
        return tuple(tomllib.load(f))


# -- scenario ----------------------------------------------------------------------------------

def add_scenario(p, default_help: str = "scenario2") -> None:
    """SCENARIO positional (optional), with ``--scenario`` as a hidden alias."""
    p.add_argument("scenario", nargs="?", default=None, metavar="SCENARIO",
                   help=f"scenario file, or the name of a shipped one (nominal, scenario1, "
                        f"scenario2, scenario3, ...; default {default_help})")
    p.add_argument("--scenario", dest="scenario_opt", default=None, help=argparse.SUPPRESS)


def scenario_of(args, default: str | None = None) -> str | None:
    """The scenario argument given either way (positional wins if both agree)."""
    pos, opt = getattr(args, "scenario", None), getattr(args, "scenario_opt", None)
    if pos is not None and opt is not None and pos != opt:
        raise UsageError(f"two scenarios given: {pos} and --scenario {opt}")
    return pos if pos is not None else opt if opt is not None else default


# -- laws --------------------------------------------------------------------------------------

class _DefaultLaws(list):
    """The default of ``--law``: replaced, not extended, by the first law given."""


class _Laws(argparse.Action):
    """``--law a,b --law c`` and the old ``--laws a b``: one list, in order."""

    def __call__(self, parser, ns, values, option_string=None):
        items = values if isinstance(values, list) else [values]
        got = getattr(ns, self.dest, None)
        got = [] if got is None or isinstance(got, _DefaultLaws) else list(got)
        got += [x.strip() for item in items for x in item.split(",") if x.strip()]
        setattr(ns, self.dest, got)


def add_laws(p, default: str | None = ALL_LAWS, one: bool = False) -> None:
    """``--law`` (``one``: exactly one law, required when ``default`` is None)."""
    if one:
        p.add_argument("--law", required=default is None, default=default, metavar="LAW",
                       help="a registered law (nn_anftsmc, anftsmc, asmc, smc, an entry point) "
                            "or package.module:Class")
        return
    p.add_argument("--law", dest="law", action=_Laws, default=_DefaultLaws([default]),
                   metavar="LAW[,LAW]",
                   help="laws to fly, comma-separated or repeated: nn_anftsmc, anftsmc, asmc, "
                        "smc, an entry point, package.module:Class (NAME@PRESET where said); "
                        f"default {default}")
    p.add_argument("--laws", dest="law", action=_Laws, nargs="+", help=argparse.SUPPRESS)


def laws_of(args, builtin) -> list[str]:
    """The laws asked for, ``all`` expanded to ``builtin``; at least one."""
    out = []
    for x in args.law:
        out += list(builtin) if x == ALL_LAWS else [x]
    if not out:
        raise UsageError("--law: no law given")
    return out


def check_laws(laws, allow_preset: bool = False) -> None:
    """Every law names a usable law (imports the controllers: call after parsing)."""
    from .controllers import LawError, law_class
    for x in laws:
        name = x.partition("@")[0] if allow_preset else x
        try:
            law_class(name)
        except LawError as e:
            raise UsageError(f"--law: {e}") from None
        if allow_preset and "@" in x:
            check_preset(x.partition("@")[2])


# -- preset ------------------------------------------------------------------------------------

def add_preset(p) -> None:
    p.add_argument("--preset", default="tuned", metavar="PRESET",
                   help="gain preset (controllers/presets.toml): tuned (default, the paper's "
                        "vehicle), paper, or an airframe's own (tuned_sih, tuned_iris)")


def check_preset(name: str) -> str:
    known = preset_names()
    if name not in known:
        raise UsageError(f"--preset: unknown preset '{name}' (known: {', '.join(known)})")
    return name


# -- motor FDI ---------------------------------------------------------------------------------

def add_fdi(p, default_help: str) -> None:
    p.add_argument("--fdi", default=None, metavar="off|watch|supervise",
                   help="motor fault detection (docs/fdi.md): watch = STATUSTEXT at a "
                        "detection and a clearing, NAMED_VALUE_FLOAT fdi_m1..4, HEARTBEAT "
                        "EMERGENCY while a motor is declared failed; supervise = also fly the "
                        "degraded modes (reallocation below the full-attitude bound, relaxed "
                        f"hover past it); off; default {default_help}")


def fdi_of(args, scenario_fdi: str) -> str:
    """``--fdi`` if given (checked), else the scenario's ``[fdi] mode``."""
    from .core.laws import FDI_MODES
    v = getattr(args, "fdi", None)
    if v is None:
        return scenario_fdi
    if v not in FDI_MODES:
        raise UsageError(f"--fdi: unknown mode {v!r} (known: {', '.join(FDI_MODES)})")
    return v


# -- outputs -----------------------------------------------------------------------------------

def add_figures(p, default_help: str) -> None:
    """``--figures DIR`` (default ``default_help``) and ``--no-figures``."""
    g = p.add_mutually_exclusive_group()
    g.add_argument("--figures", default=None, metavar="DIR",
                   help=f"directory for the PNG figures (default {default_help})")
    g.add_argument("--no-figures", action="store_true", help="write no figures")


def figures_of(args, default):
    """The figure directory, or None for none."""
    if getattr(args, "no_figures", False):
        return None
    return args.figures if args.figures is not None else default


def add_json(p) -> None:
    p.add_argument("--json", default=None, metavar="FILE", help="write the numbers as JSON")


# -- numbers -----------------------------------------------------------------------------------

def seconds(text: str) -> float:
    """An argparse type: a finite number of seconds >= 0."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number of seconds: {text!r}") from None
    if not (math.isfinite(v) and v >= 0):
        raise argparse.ArgumentTypeError(f"must be a finite number of seconds >= 0: {text!r}")
    return v


def _ms_as_s(text: str) -> float:
    try:
        return seconds(text) / 1000.0
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"not a number of milliseconds >= 0: {text!r}") from None


def add_timeout(p, flag: str, default_s: float | None, help: str, old_ms: str | None = None,
                old_s: str | None = None) -> None:
    """A timeout ``--NAME-timeout-s S`` (dest NAME_timeout_s), with the old spellings in ms
    (``old_ms``) or unsuffixed seconds (``old_s``) kept as hidden aliases."""
    dest = flag.lstrip("-").replace("-", "_")
    shown = "" if default_s is None else f" (default {default_s:g} s)"
    p.add_argument(flag, dest=dest, type=seconds, default=default_s, metavar="S",
                   help=help + shown)
    if old_ms:
        p.add_argument(old_ms, dest=dest, type=_ms_as_s, help=argparse.SUPPRESS)
    if old_s:
        p.add_argument(old_s, dest=dest, type=seconds, help=argparse.SUPPRESS)


def positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1: {text!r}")
    return v
