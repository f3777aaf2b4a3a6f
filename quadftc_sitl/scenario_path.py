"""Where scenarios are, without loading one (no numba import: ``quadftc run`` starts its
processes before it loads anything heavy)."""
from __future__ import annotations

from pathlib import Path

from .shipped import shipped_dir

SCENARIO_DIR = shipped_dir("scenarios")   # package data (quadftc_sitl/shipped.py), in a wheel too
DEFAULT_SCENARIO = SCENARIO_DIR / "scenario2.toml"


def resolve_scenario(arg: str | None) -> Path:
    """A scenario argument may be a path or the bare name of a shipped scenario ("scenario2")."""
    if arg is None:
        return DEFAULT_SCENARIO
    p = Path(arg)
    if p.exists() or p.suffix:
        return p
    cand = SCENARIO_DIR / f"{arg}.toml"
    return cand if cand.exists() else p


def scenario_name(path: Path) -> str:
    """The name a scenario file gives itself (its ``name``, else the file's stem, as
    ``scenario.load_scenario`` reads it), without loading the scenario: ``quadftc run`` makes
    the flight's directory and spool before it starts the processes that write into them."""
    import tomllib
    path = Path(path)
    try:
        with open(path, "rb") as f:
            name = tomllib.load(f).get("name", path.stem)
    except (OSError, ValueError):   # load_scenario says what is wrong with it
        return path.stem
    return name if isinstance(name, str) else path.stem
