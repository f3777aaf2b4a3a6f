#!/usr/bin/env python3
"""docs/results.md's PX4 table: every scenario x airframe x (truth, estimator) flown with
``quadftc run --px4`` (the PX4-mode pair over TCP, faults as MAVLink commands, MCAP recorded),
per-step RMSE from the FlightLog rebuilt from each MCAP (``analysis.metrics``: post-fault
windows together, or after the 1 s skip for a scenario without faults), mrad roll/pitch/yaw.

    python tools/px4_table.py [--scenarios scenario2,...] [--airframes nguyen2020,...]
                              [--states truth,estimate] [--law nn_anftsmc,smc] [--out DIR]

Each cell is appended to DIR/px4_table.jsonl as it is flown (an interrupted run keeps what it
flew); the table is printed from that file at the end (``--table`` prints it without flying).
The airframe is swapped by writing a copy of the scenario with its ``vehicle`` line replaced.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from quadftc_sitl.analysis.compare import control_outcome  # noqa: E402
from quadftc_sitl.analysis.metrics import flight_metrics, post_fault_rmse  # noqa: E402
from quadftc_sitl.analysis.outcome import Criteria  # noqa: E402
from quadftc_sitl.app.run import run_flights  # noqa: E402
from quadftc_sitl.cliargs import add_laws, laws_of  # noqa: E402
from quadftc_sitl.core.laws import BUILTIN_TITLES  # noqa: E402
from quadftc_sitl.scenario import resolve_scenario  # noqa: E402

# each airframe flies its own preset (controllers/presets.toml; docs/gains.md)
PRESETS = {"nguyen2020": "tuned", "px4_sih_quadx": "tuned_sih", "gazebo_iris": "tuned_iris"}


def scenario_on(scenario: str, airframe: str, work: Path) -> Path:
    src = resolve_scenario(scenario)
    text = src.read_text()
    vfile = (ROOT / "vehicles" / f"{airframe}.toml").as_posix()
    text, n = re.subn(r'(?m)^vehicle\s*=.*$', f'vehicle = "{vfile}"', text)
    if n != 1:
        raise SystemExit(f"{src}: no single 'vehicle = ' line")
    out = work / f"{src.stem}.toml"   # same stem: the scenario's name is inside the file
    out.write_text(text)
    return out


def cell(log) -> dict:
    m = flight_metrics(log)
    pf = post_fault_rmse(m)
    r = pf if pf is not None else m["rmse"]
    return {"rmse_mrad": [None if x is None else x * 1000 for x in r],
            "window": "post-fault" if pf is not None else "after 1 s",
            "max_abs_mrad": [None if x is None else x * 1000 for x in m["max_abs"]],
            # kept or lost by the campaigns' criteria (analysis.compare, as quadftc run's table)
            "lost": control_outcome(log, Criteria(), log.fault_times)["status"] == "lost"}


def fly(args) -> None:
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    jl = out / "px4_table.jsonl"
    done = set()
    if jl.exists():   # cells already flown are kept, not flown again
        for x in jl.read_text().splitlines():
            r = json.loads(x)
            done.add((r["scenario"], r["airframe"], r["state"], r["law"]))
    for sc in args.scenarios.split(","):
        for af in args.airframes.split(","):
            for state in args.states.split(","):
                laws = [x for x in laws_of(args, BUILTIN_TITLES)
                        if (sc, af, state, x) not in done]
                if not laws:
                    continue
                work = out / af / state
                work.mkdir(parents=True, exist_ok=True)
                path = scenario_on(sc, af, work)
                t0 = time.monotonic()
                preset = PRESETS.get(af, "tuned")
                r = run_flights(str(path), laws, preset=preset, out=str(work / "flights"),
                                gcs="none", quiet=True, progress=False, report=False,
                                px4=state)
                for law, log in r["logs"].items():
                    row = {"scenario": sc, "airframe": af, "state": state, "law": law,
                           "preset": preset,
                           **cell(log), "steps": len(log.t),
                           "mcap": r["results"][law]["mcap"]}
                    with jl.open("a") as f:
                        f.write(json.dumps(row) + "\n")
                print(f"{sc} {af} {state}: {time.monotonic() - t0:.0f} s", file=sys.stderr,
                      flush=True)


def table(out: Path) -> str:
    rows = [json.loads(x) for x in (out / "px4_table.jsonl").read_text().splitlines() if x]
    laws = list(dict.fromkeys(r["law"] for r in rows))
    lines = ["| scenario | airframe | law sees | " + " | ".join(laws) + " |",
             "|---" * (3 + len(laws)) + "|"]
    cells = {}
    for r in rows:
        cells[(r["scenario"], r["airframe"], r["state"], r["law"])] = r
    for key in dict.fromkeys((r["scenario"], r["airframe"], r["state"]) for r in rows):
        vals = []
        for law in laws:
            r = cells.get((*key, law))
            if r is None:
                vals.append("not flown")
            elif r["lost"]:
                vals.append(f"lost (max {max(x or 0 for x in r['max_abs_mrad']):.0f} mrad)")
            else:
                vals.append(" / ".join(f"{x:.2f}" for x in r["rmse_mrad"]))
        lines.append(f"| {key[0]} | {key[1]} | {key[2]} | " + " | ".join(vals) + " |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", default="scenario2,scenario1,scenario3,nominal")
    ap.add_argument("--airframes", default="nguyen2020,px4_sih_quadx,gazebo_iris")
    ap.add_argument("--states", default="truth,estimate")
    add_laws(ap)   # --law A[,B] as quadftc's (the old --laws still parses, hidden)
    ap.add_argument("--out", default="flights/px4_table")
    ap.add_argument("--table", action="store_true", help="print the table of what was flown")
    a = ap.parse_args()
    if not a.table:
        fly(a)
    print(table(Path(a.out)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
