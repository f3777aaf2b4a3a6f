"""Package layering, read from the source: every import statement of every module of the package,
at module level or inside a function (a lazy import is still a dependency), runs downwards.

    core/         plant, wire, mixer, faults, sensors: pure, imports nothing of ours above it
    controllers/  the laws and the flight controller, on core/
    files         config, vehicle_file, scenario (file readers); logrow, mavcrc (neutral ground)
    sim           plant + controller assembled from a scenario, flown in process
    link/         the vehicle and controller nodes, MAVLink links (no recorder, no report)
    analysis/     metrics, comparison, Lemma 1 (flies in process; knows no link)
    recording/    MCAP writer and readers, live server, log commands (watches the links)
    campaign/     many flights in process, their store and report
    app/          what assembles nodes + recorder + live server + report (quadftc run, vehicle)
    cli           the one command

A module may import its own unit and the units of lower ranks only (two units of one rank know
nothing of each other). The runtime checks below complement this: what ``import`` really loads.
"""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "quadftc_sitl"

RANK = {
    "quadftc_sitl": -1,   # the package's own __init__ (imports only os)
    "core": 0,
    "controllers": 1,
    "config": 2, "vehicle_file": 2, "scenario": 2, "logrow": 2, "mavcrc": 2,
    "shipped": 2, "version": 2, "cliargs": 2, "scenario_path": 2,
    "sim": 3,
    "link": 4, "analysis": 4, "px4sim": 4,   # px4sim: sim at PX4's sensor rate
    "recording": 5,
    "campaign": 6,
    "app": 7,
    "cli": 8,
}
# a unit of the files rank may use another of its rank (scenario reads the vehicle file)
SAME_RANK_OK = {"config", "vehicle_file", "scenario", "logrow", "mavcrc", "shipped",
                "scenario_path"}


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path):
    """(line, absolute module) for every import statement in ``path``, nested ones included,
    and every ``importlib.import_module("quadftc_sitl...")`` with a literal name."""
    mod = _module_name(path)
    pkg = mod.split(".") if path.name == "__init__.py" else mod.split(".")[:-1]
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield node.lineno, a.name
        elif isinstance(node, ast.ImportFrom):
            if node.level == 0:
                yield node.lineno, node.module
                continue
            base = pkg[:len(pkg) - node.level + 1]
            if node.module:
                yield node.lineno, ".".join(base + [node.module])
            else:   # from . import x: x is a module of the package (or a name in __init__)
                for a in node.names:
                    yield node.lineno, ".".join(base + [a.name])
        elif (isinstance(node, ast.Call) and getattr(node.func, "attr", None) == "import_module"
              and node.args and isinstance(node.args[0], ast.Constant)
              and isinstance(node.args[0].value, str)):
            yield node.lineno, node.args[0].value


def _unit(module: str) -> str | None:
    parts = module.split(".")
    if parts[0] != "quadftc_sitl":
        return None
    return parts[1] if len(parts) > 1 else "quadftc_sitl"


def _violations() -> list[str]:
    bad = []
    for path in sorted(PACKAGE.rglob("*.py")):
        src = _unit(_module_name(path))
        for line, target in _imports(path):
            dst = _unit(target)
            if dst is None or dst == src:
                continue
            where = f"{path.relative_to(PACKAGE.parent)}:{line} imports {target}"
            if src not in RANK or dst not in RANK:
                bad.append(f"{where} (unit without a rank: add it to RANK)")
            elif RANK[dst] > RANK[src] or (RANK[dst] == RANK[src] and not
                                            {src, dst} <= SAME_RANK_OK):
                bad.append(f"{where} ({src} is rank {RANK[src]}, {dst} rank {RANK[dst]})")
    return bad


def test_every_import_runs_downwards():
    assert _violations() == []


def test_the_walk_sees_imports_inside_functions(tmp_path):
    """The check itself: a lazy import of the recorder inside a link function is found."""
    global PACKAGE
    pkg = tmp_path / "quadftc_sitl"
    (pkg / "link").mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "link" / "__init__.py").write_text("")
    (pkg / "link" / "node.py").write_text(
        "from . import transport\n\ndef main():\n    from ..recording.live import live_tap\n")
    saved, PACKAGE = PACKAGE, pkg
    try:
        assert _violations() == [
            "quadftc_sitl/link/node.py:4 imports quadftc_sitl.recording.live "
            "(link is rank 4, recording rank 5)"]
    finally:
        PACKAGE = saved


def test_every_module_has_a_rank():
    units = {_unit(_module_name(p)) for p in PACKAGE.rglob("*.py")} - {"quadftc_sitl"}
    assert units <= set(RANK), units - set(RANK)


def _modules_after(stmt: str) -> set[str]:
    code = f"import sys; {stmt}; print(' '.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=120).stdout
    return set(out.split())


def test_nodes_do_not_import_recording():
    mods = _modules_after("import quadftc_sitl.link.controller_node, "
                          "quadftc_sitl.link.vehicle_node, quadftc_sitl.link.px4_autopilot, "
                          "quadftc_sitl.link.fastmav")
    assert not [m for m in mods if m.startswith(("quadftc_sitl.recording", "quadftc_sitl.app"))]


def test_recording_package_import_is_light():
    mods = _modules_after("import quadftc_sitl.recording")
    assert "numpy" not in mods and "mcap" not in mods and "foxglove" not in mods
    mods = _modules_after("from quadftc_sitl.recording import check")
    assert "quadftc_sitl.recording.logtools" in mods


def test_flight_log_reader_needs_no_compiler():
    """FlightLog and the MCAP reader that fills it load without numba (or any law)."""
    mods = _modules_after("from quadftc_sitl.logrow import FlightLog; "
                          "from quadftc_sitl.recording.flightlog import load_flight")
    assert "numba" not in mods and not [m for m in mods if m.startswith(
        ("quadftc_sitl.core", "quadftc_sitl.controllers", "quadftc_sitl.sim"))]
    assert "numpy" not in _modules_after("import quadftc_sitl.logrow")


def test_scenario_and_report_need_no_compiler():
    """A scenario (faults, reference, vehicle, its [sensors]) and the comparison report load
    without numba or a law: the core's data modules hold no compiled code (``*_jit.py`` do)."""
    mods = _modules_after("import quadftc_sitl.scenario, quadftc_sitl.analysis.compare, "
                          "quadftc_sitl.campaign.report")
    assert not [m for m in mods if m.split(".")[0] == "numba" or m.startswith(
        ("quadftc_sitl.core.jit", "quadftc_sitl.controllers", "quadftc_sitl.sim"))], \
        sorted(m for m in mods if "numba" in m or "jit" in m)[:5]


def test_builtin_law_titles_are_the_registry_s():
    """core/laws.py names the built-in laws in the registry's order, and their classes' titles
    are read from it (a report gets them without loading the laws)."""
    from quadftc_sitl.controllers import LAWS
    from quadftc_sitl.core.laws import BUILTIN_TITLES
    assert tuple(LAWS) == tuple(BUILTIN_TITLES)
    assert {n: c.title for n, c in LAWS.items()} == BUILTIN_TITLES
