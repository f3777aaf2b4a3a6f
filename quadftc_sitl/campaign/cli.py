"""``quadftc campaign``: fly a fault campaign, report it, export it, re-fly one of its flights.

    quadftc campaign [run] SPEC [--workers N] [--scheduler tcp://HOST:8786] [--out DIR] [--resume]
    quadftc campaign report DB [--figures DIR | --no-figures] [--json FILE]
    quadftc campaign export DB --csv DIR
    quadftc campaign scenario DB FLIGHT_ID [-o FILE]
    quadftc campaign verify DB FLIGHT_ID SCENARIO FLIGHT.mcap

SPEC is a campaign file or a shipped name (smoke, envelope, ...); 'run' may be left out.
"""
from __future__ import annotations

import argparse
import json
import math
import signal
import sys
from pathlib import Path

from ..cliargs import add_figures, add_json, add_timeout, figures_of, positive_int
from ..config import ConfigError

DEFAULT_OUT = "campaign-results"


def _run_parser(p: argparse.ArgumentParser) -> None:
    p.add_argument("spec", help="campaign file, or a name in campaigns/ (e.g. envelope)")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="local worker processes (default: one per CPU; 1 = in this process)")
    p.add_argument("--scheduler", default=None,
                   help="a Dask distributed scheduler, e.g. tcp://127.0.0.1:8786, instead of "
                        "the local pool")
    add_timeout(p, "--scheduler-timeout-s", 10.0, "how long to wait for the scheduler",
                old_s="--scheduler-timeout")
    p.add_argument("--out", default=DEFAULT_OUT, metavar="DIR",
                   help=f"directory of the database DIR/<campaign>.db (default {DEFAULT_OUT})")
    p.add_argument("--db", default=None, help="the database file itself (overrides --out)")
    p.add_argument("--resume", action="store_true",
                   help="continue a campaign's database: fly only the flights without a row")
    p.add_argument("--chunk", type=positive_int, default=None,
                   help="flights per chunk (default: adaptive, about --chunk-seconds of work)")
    p.add_argument("--chunk-seconds", type=float, default=None,
                   help="target work per chunk when adaptive (default 3 s)")
    p.add_argument("--limit", type=positive_int, default=None,
                   help="fly at most this many flights now (continue later with --resume)")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")


def _sigterm(signum, frame):
    raise KeyboardInterrupt


def run_main(args) -> int:
    from .engines import make_engine
    from .runner import DEFAULT_CHUNK_S, EngineFailure, run_campaign
    from .spec import load_campaign, resolve_campaign
    c = load_campaign(resolve_campaign(args.spec))
    db = Path(args.db) if args.db else Path(args.out) / f"{c.name}.db"
    if not args.scheduler:
        # compile (a cold cache) or load the flight core once here, with its progress, before
        # the local workers start: they then load it instead of each compiling it at once
        from ..sim import ensure_compiled
        ensure_compiled()
    engine = make_engine(args.workers, args.scheduler, args.scheduler_timeout_s)
    where = f"Dask at {args.scheduler}" if args.scheduler else \
        ("this process" if engine.workers == 1 else "a local pool")
    if not args.quiet:
        modes = "" if c.fdi == ("off",) else f" x {len(c.fdi)} FDI modes"
        print(f"campaign {c.name}: {c.flights} cases x {len(c.laws)} laws{modes} = {c.total} flights "
              f"of {c.duration_s:g} s, on {where} ({engine.workers} workers) -> {db}",
              file=sys.stderr, flush=True)
    # SIGTERM like Ctrl-C: stop cleanly with the database consistent
    old = signal.signal(signal.SIGTERM, _sigterm)
    try:
        st = run_campaign(c, db, engine, resume=args.resume, chunk=args.chunk,
                          target_chunk_s=args.chunk_seconds or DEFAULT_CHUNK_S,
                          progress=not args.quiet, limit=args.limit)
    except KeyboardInterrupt:
        print(f"stopped; the database {db} is consistent: continue with "
              f"'quadftc campaign {args.spec} --resume" +
              (f" --db {db}'" if args.db else f" --out {args.out}'"), file=sys.stderr)
        engine.close(cancel=True)
        return 130
    except EngineFailure as e:
        print(f"quadftc campaign: {e}; the database {db} keeps every finished chunk "
              f"(continue with --resume)", file=sys.stderr)
        engine.close(cancel=True)
        return 1
    finally:
        signal.signal(signal.SIGTERM, old)
    engine.close()
    if not args.quiet:
        rate = st.done / st.wall_s * 60 if st.wall_s > 0 else math.nan
        over = 1 - st.work_s / (st.wall_s * engine.workers) if st.wall_s > 0 else math.nan
        print(f"done: {st.done} flights in {st.wall_s:.1f} s ({rate:.0f} flights/min, "
              f"{st.chunks} chunks, idle+overhead {100 * over:.1f} % of worker time); "
              f"lost {st.lost}, errors {st.errors}. Report: quadftc campaign report {db}",
              file=sys.stderr)
    return 0


def report_main(args) -> int:
    from .report import report
    db = Path(args.db)
    report(db, figures_of(args, str(db.parent / f"{db.stem}_figures")), args.json)
    return 0


def export_main(args) -> int:
    from .report import export_csv
    from .store import Store
    csv = Path(args.csv)
    # --csv DIR, as every command's: DIR/<campaign database>.csv; a path ending in .csv is the
    # file itself (what --csv meant here before)
    out = csv if csv.suffix.lower() == ".csv" else csv / f"{Path(args.db).stem}.csv"
    st = Store.open(args.db)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        n = export_csv(st, out)
    finally:
        st.conn.close()
    print(f"{n} rows -> {out}")
    return 0


def _flight_row(st, flight: int) -> dict:
    r = st.row(flight)
    if r is None:
        total = st.meta().get("flights", "?")
        raise ConfigError(f"{st.path}: no flight {flight} (flights 0..{int(total) - 1} when "
                          f"complete; {st.count()} stored)")
    return r


def write_flight_scenario(db, flight: int, out: str | Path | None = None) -> tuple[Path, dict]:
    """Write flight ``flight`` of campaign database ``db`` as a scenario file (and the vehicle
    file it names, beside it). Returns (scenario path, row)."""
    from ..scenario import load_scenario
    from .spec import _q, case_scenario, params_from_row, scenario_toml
    from .store import Store
    st = Store.open(db)
    try:
        meta = st.meta()
        row = _flight_row(st, flight)
    finally:
        st.conn.close()
    name = meta["name"]
    out = Path(out) if out else Path(f"{name}_flight{flight}.toml")
    out.parent.mkdir(parents=True, exist_ok=True)
    veh = out.with_name(out.stem + "_vehicle.toml")
    veh.write_text(meta["vehicle_text"], encoding="utf-8")
    tmp = out.with_name(out.stem + "_base.tmp.toml")
    tmp.write_text(meta["base_toml"].replace('vehicle = "VEHICLE"', f"vehicle = {_q(veh.name)}",
                                             1), encoding="utf-8")
    try:
        base = load_scenario(tmp)
    finally:
        tmp.unlink()
    p = params_from_row(row)
    # a lost flight is written as long as it was judged (to its loss), a kept one in full
    dur = float(row["flown_s"]) if row["status"] == "lost" else float(meta["duration_s"])
    sc = case_scenario(base, name, p, dur)
    sc = sc.__class__(**{**sc.__dict__, "name": f"{name}_flight{flight}",
                         "description": f"campaign {name}, flight {flight} ({row['law']}, "
                                        f"case {p.case}): {row['status']}"
                                        + (f", {row['reason']} at {row['t_loss_s']!r} s"
                                           if row["status"] == "lost" else "")})
    comment = (f"Flight {flight} of campaign {name} (code {meta['code_version']}), written by\n"
               f"'quadftc campaign scenario'. Fly it over MAVLink:\n"
               f"  quadftc run {out} --law {row['law']} --preset {preset_of(meta, row['law'])}")
    if (row.get("fdi") or "off") != "off":
        comment += (f"\nThe campaign flew it with the motor FDI ({row['fdi']}), in process "
                    f"(analysis.fdi_flight.fly_fdi, gyro noise seeded by the case).")
    out.write_text(scenario_toml(sc, veh.name, comment), encoding="utf-8")
    return out, row


def preset_of(meta: dict, law: str) -> str:
    """The preset ``law`` flew in a campaign database (its [presets] entry, else 'preset')."""
    per = dict(kv.split("=", 1) for kv in meta.get("presets", "").split(",") if "=" in kv)
    return per.get(law, meta["preset"])


def scenario_main(args) -> int:
    out, row = write_flight_scenario(args.db, args.flight, args.output)
    from .store import Store
    st = Store.open(args.db)
    preset = preset_of(st.meta(), row["law"])
    st.conn.close()
    print(f"{out}: flight {args.flight} ({row['law']}), {row['status']}"
          + (f" ({row['reason']} at t = {row['t_loss_s']:g} s)" if row["status"] == "lost"
             else ""))
    print(f"fly it: quadftc run {out} --law {row['law']} --preset {preset}")
    return 0


def flight_row_from_log(db, flight: int, log, scenario) -> dict:
    """The outcome columns a flight log (e.g. rebuilt from an MCAP by ``quadftc run``) gives
    under campaign ``db``'s criteria."""
    from ..analysis.outcome import outcome_row
    from ..analysis.outcome import Criteria
    from .store import OUTCOME_COLUMNS, Store
    st = Store.open(db)
    try:
        crit = Criteria(**json.loads(st.meta()["criteria_json"]))
    finally:
        st.conn.close()
    v = scenario.vehicle
    row = outcome_row(log, crit, scenario.faults.onsets(), (v.u_min, v.u_max), scenario.dt_s)
    # every outcome column, as the store holds the row: the FDI's are NULL for a flight flown
    # without it (the only kind a 'quadftc run' MCAP is recomputed from here)
    return {c: row.get(c) for c, _ in OUTCOME_COLUMNS}


def verify_main(args) -> int:
    """Recompute a flight's row from its MCAP and compare with the database."""
    from ..recording.flightlog import load_flight
    from ..scenario import load_scenario
    from .store import OUTCOME_COLUMNS, Store
    st = Store.open(args.db)
    try:
        row = _flight_row(st, args.flight)
    finally:
        st.conn.close()
    if (row.get("fdi") or "off") != "off":
        raise ConfigError(f"flight {args.flight} was flown with the motor FDI "
                          f"({row['fdi']}, in process): its row cannot be recomputed from an "
                          f"MCAP of 'quadftc run' here")
    log = load_flight(args.mcap)[0]
    sc = load_scenario(args.scenario)
    got = flight_row_from_log(args.db, args.flight, log, sc)
    diff = [(c, row[c], got.get(c)) for c, _ in OUTCOME_COLUMNS if row[c] != got.get(c)]
    for c, a, b in diff:
        print(f"  {c}: database {a!r}, flight log {b!r}")
    print(f"flight {args.flight}: {'identical' if not diff else f'{len(diff)} columns differ'}")
    return 0 if not diff else 1


def _report_args(p) -> None:
    p.add_argument("db", metavar="DB", help="campaign database")
    add_figures(p, "DB_figures/ beside the database")
    add_json(p)


def _export_args(p) -> None:
    p.add_argument("db", metavar="DB", help="campaign database")
    p.add_argument("--csv", required=True, metavar="DIR",
                   help="write DIR/<DB name>.csv (a path ending in .csv: that file)")


def _scenario_args(p) -> None:
    p.add_argument("db", metavar="DB", help="campaign database")
    p.add_argument("flight", type=int, metavar="FLIGHT_ID")
    p.add_argument("-o", "--output", default=None, metavar="FILE",
                   help="scenario file (default NAME_flightID.toml)")


def _verify_args(p) -> None:
    p.add_argument("db", metavar="DB", help="campaign database")
    p.add_argument("flight", type=int, metavar="FLIGHT_ID")
    p.add_argument("scenario", metavar="SCENARIO", help="the file 'campaign scenario' wrote")
    p.add_argument("mcap", metavar="FLIGHT.mcap", help="the flight 'quadftc run' recorded")


ACTIONS = {
    # action -> (parser builder, function, help)
    "run": (_run_parser, run_main,
            "fly a campaign (the default action: 'quadftc campaign SPEC')"),
    "report": (_report_args, report_main,
               "success rates with Wilson 95 % intervals, quantiles, figures"),
    "export": (_export_args, export_main, "every row as CSV"),
    "scenario": (_scenario_args, scenario_main,
                 "write one flight as a scenario file for 'quadftc run'"),
    "verify": (_verify_args, verify_main, "recompute a flight's row from its MCAP and compare"),
}


def register(sub) -> None:
    p = sub.add_parser("campaign", help="fault campaigns: many flights over random faults",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    actions = p.add_subparsers(dest="campaign_action", metavar="ACTION")
    for name, (build, func, helptext) in ACTIONS.items():
        q = actions.add_parser(name, help=helptext.replace("%", "%%"), description=helptext)
        build(q)
        q.set_defaults(func=func)
    p.set_defaults(func=lambda a, _p=p: (_p.print_help(), 2)[1])


def argv_hook(argv: list[str]) -> list[str]:
    """``quadftc campaign SPEC ...`` and ``quadftc campaign --workers 2 SPEC``: the ``run``
    action, implied (argparse matches an action name only as the first word after
    ``campaign``). ``campaign``, ``campaign -h`` and ``campaign ACTION ...`` are left alone."""
    rest = argv[1:]
    if not rest or rest[0] in ACTIONS or rest[0] in ("-h", "--help"):
        return argv
    return [argv[0], "run", *rest]
