"""``quadftc compare``: fly every law on a scenario in process; tables, JSON and figures.

The numbers come from :func:`report`, which takes FlightLogs from anywhere: this command flies
them with :func:`quadftc_sitl.sim.simulate`; ``quadftc run`` (two-process SITL) and
``quadftc report FLIGHT.mcap`` rebuild them from recordings and call the same function, so the
same flight gives the same table.

A law may be given as ``NAME@PRESET`` to fly it with another preset than ``--preset``, e.g.
``--laws nn_anftsmc nn_anftsmc@paper smc`` (the label in tables and figures is the same string).

Every flight is judged kept or lost by the campaigns' criteria (``analysis.outcome.judge``, the
defaults of ``campaign.spec.Criteria``, ``skip_s`` = ``--skip``): a law that lost control gets
"lost control at t = X s (reason)" in its table, "lost" in the side-by-side columns, and its
figure label says when; its numbers (up to the end of the flight) stay in the JSON beside its
``outcome``.
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from ..core.laws import BUILTIN_TITLES
from .outcome import Criteria, judge
from .metrics import (AXES, DEFAULT_BAND_RAD, DEFAULT_SKIP_S, flight_metrics,
                      post_fault_rmse)

# The default stream is looked up when called, not bound at import (pytest and other callers
# swap sys.stdout); None means print nothing.
STDOUT = object()


def _out(stream):
    return sys.stdout if stream is STDOUT else stream


DEFAULT_LAWS = tuple(BUILTIN_TITLES)   # the registry's built-in laws, in its order


def title(label: str) -> str:
    name, _, preset = label.partition("@")
    t = BUILTIN_TITLES.get(name)   # a built-in law's title needs no numba (quadftc report)
    if t is None:   # the law class's title (entry point or module:Class)
        from ..controllers import law_title
        t = law_title(name)
    return f"{t} ({preset})" if preset else t


def save_figure(fig, path) -> str:
    """Lay out, write (PNG, 110 dpi) and close a figure: every figure of ``compare`` and of
    ``campaign report`` ends this way. Returns the path written."""
    import matplotlib.pyplot as plt
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)


def control_outcome(log, crit: Criteria, onsets) -> dict:
    """Kept or lost, by the campaigns' rule: {"status": "ok" | "lost", "reason", "t_loss_s"}."""
    status, reason, i = judge(log, crit, onsets)
    return {"status": status, "reason": reason,
            "t_loss_s": None if i is None else float(log.t[i])}


def lost_text(o: dict | None) -> str | None:
    """"lost control at t = X s (reason)" for a lost flight's outcome, else None."""
    if not o or o.get("status") != "lost":
        return None
    return f"lost control at t = {o['t_loss_s']:.3f} s ({o['reason']})"


def criteria_text(c: Criteria) -> str:
    return (f"lost control = |roll| or |pitch| > {c.tilt_rad:g} rad, a non-finite state, or "
            f"|error| > {c.attitude_error_rad:g} rad after {c.skip_s:g} s outside "
            f"{c.recovery_s:g} s after each fault change (the campaigns' criteria)")


# --------------------------------------------------------------------------------- flying

def _fly_one(scenario, label: str, preset: str, n: int):
    from ..sim import simulate
    name, _, p = label.partition("@")
    t0 = time.perf_counter()
    log = simulate(scenario, name, p or preset, steps=n)
    log.law = label
    return log, time.perf_counter() - t0


def fly(scenario, laws=DEFAULT_LAWS, preset: str = "tuned", steps: int | None = None,
        stream=STDOUT, jobs: int = 1) -> dict:
    """Fly each law (``NAME`` or ``NAME@PRESET``) on ``scenario``; one progress line per law.

    ``jobs`` > 1 flies laws in parallel processes: the flights are independent and each is
    deterministic, so the logs are the same as flown one after the other.
    """
    stream = _out(stream)
    n = scenario.steps if steps is None else min(steps, scenario.steps)

    def said(label, log, wall):
        if stream is not None:
            p = label.partition("@")[2] or preset
            print(f"  flew {title(label):<22} preset {p:<6} {n * scenario.dt_s:6.1f} s "
                  f"simulated in {wall:5.1f} s wall", file=stream, flush=True)
        return log

    jobs = max(1, min(jobs, len(laws)))
    if jobs == 1:
        return {label: said(label, *_fly_one(scenario, label, preset, n)) for label in laws}
    from concurrent.futures import ProcessPoolExecutor, as_completed
    with ProcessPoolExecutor(max_workers=jobs) as ex:
        futs = {ex.submit(_fly_one, scenario, label, preset, n): label for label in laws}
        done = {}
        for f in as_completed(futs):
            done[futs[f]] = said(futs[f], *f.result())
    return {label: done[label] for label in laws}


# --------------------------------------------------------------------------------- tables

def _mrad(x) -> str:
    return "     -  " if x is None or not math.isfinite(x) else f"{1e3 * x:8.3f}"


def _rec(x) -> str:
    return "    n.r." if x is None else f"{x:8.2f}"


def format_law_table(m: dict) -> str:
    """One law's table: one row per window; one line saying when and why for a law that lost
    control (its numbers would only describe the vehicle tumbling)."""
    lost = lost_text(m.get("outcome"))
    if lost is not None:
        return f"{title(m['law'])}  [{m['scenario']}]\n  {lost}"
    lines = [f"{title(m['law'])}  [{m['scenario']}]",
             f"  {'window':<16}{'t0':>6}{'t1':>6} |{'RMSE r':>8}{'p':>8}{'y':>8} |"
             f"{'max r':>8}{'p':>8}{'y':>8} |{'recov r':>8}{'p':>8}{'y':>8} |"
             f" {'TV/s':>8} {'rms u':>7} {'sat%':>5}"]
    for w in m["windows"]:
        rec = w.get("recovery_s")
        ef = w["effort"]
        sat = ef.get("sat_frac")
        lines.append(
            f"  {w['label']:<16}{w['t0']:6.1f}{w['t1']:6.1f} |"
            + "".join(_mrad(x) for x in w["rmse"]) + " |"
            + "".join(_mrad(x) for x in w["max_abs"]) + " |"
            + ("".join(_rec(x) for x in rec) if rec else "       -" * 3) + " |"
            + f" {ef['tv_per_s_total']:8.1f} {ef['rms_total']:7.1f} "
            + (f"{100 * sat:5.1f}" if sat is not None else "   - "))
    ef = m["effort"]
    lines.append(f"  whole flight after {m['skip_s']:g} s: RMSE "
                 + " ".join(f"{a} {_mrad(x).strip()}" for a, x in zip(AXES, m["rmse"]))
                 + f" mrad; TV {ef['tv_per_s_total']:.1f} /s (per motor "
                 + ", ".join(f"{x:.1f}" for x in ef["tv_per_s"]) + "); RMS u "
                 + ", ".join(f"{x:.1f}" for x in ef["rms"]))
    return "\n".join(lines)


def summary(results: dict) -> dict:
    """Side-by-side numbers: per window × axis the RMSE of each law, post-fault RMSE, effort."""
    laws = list(results)
    out = {"laws": laws, "rows": [],
           "outcomes": {L: results[L].get("outcome") for L in laws}}
    if not laws:
        return out
    first = results[laws[0]]
    for wi, w in enumerate(first["windows"]):
        for k, ax in enumerate(AXES):
            vals = [results[L]["windows"][wi]["rmse"][k] if wi < len(results[L]["windows"])
                    else None for L in laws]
            out["rows"].append({"metric": f"RMSE {ax} {w['label']}", "unit": "rad",
                                "values": vals})
    pf = {L: post_fault_rmse(results[L]) for L in laws}
    if any(v is not None for v in pf.values()):
        for k, ax in enumerate(AXES):
            out["rows"].append({"metric": f"RMSE {ax} all post-fault", "unit": "rad",
                                "values": [pf[L][k] if pf[L] else None for L in laws]})
    for wi, w in enumerate(first["windows"]):
        if w["onset"] is None:
            continue
        for k, ax in enumerate(AXES):
            out["rows"].append({"metric": f"recovery {ax} {w['label']}", "unit": "s",
                                "values": [results[L]["windows"][wi].get("recovery_s",
                                                                         [None] * 3)[k]
                                           for L in laws]})
    out["rows"].append({"metric": "TV motors total", "unit": "1/s",
                        "values": [results[L]["effort"]["tv_per_s_total"] for L in laws]})
    out["rows"].append({"metric": "RMS motor command", "unit": "-",
                        "values": [results[L]["effort"]["rms_total"] for L in laws]})
    out["rows"].append({"metric": "RMS motor deviation (mean of 4)", "unit": "-",
                        "values": [float(np.mean(results[L]["effort"]["rms_dev"])) for L in laws]})
    out["rows"].append({"metric": "samples at a motor limit", "unit": "fraction",
                        "values": [results[L]["effort"]["sat_frac"] for L in laws]})
    return out


def format_summary(s: dict) -> str:
    laws = s["laws"]
    lost = {L: lost_text(s.get("outcomes", {}).get(L)) for L in laws}
    w = max(12, *(len(title(L)) + 1 for L in laws)) if laws else 12
    lines = [f"  {'metric':<34}{'unit':>6} " + "".join(f"{title(L):>{w}}" for L in laws)]
    for r in s["rows"]:
        unit = r["unit"]
        vals = r["values"]
        cells = []
        lower_better = unit in ("rad", "s")
        finite = [v for v, L in zip(vals, laws)
                  if v is not None and math.isfinite(v) and lost[L] is None]
        best = min(finite) if finite and lower_better else None
        for v, L in zip(vals, laws):
            if lost[L] is not None:
                c = "lost"
            elif v is None:
                c = "n.r." if unit == "s" else "-"
            elif unit == "rad":
                c = f"{1e3 * v:.3f}"
            elif unit == "s":
                c = f"{v:.2f}"
            elif unit == "fraction":
                c = f"{100 * v:.1f}%"
            else:
                c = f"{v:.1f}"
            if best is not None and lost[L] is None and v is not None and v == best and \
                    len(finite) > 1:
                c += "*"
            cells.append(f"{c:>{w}}")
        shown = "mrad" if unit == "rad" else unit
        lines.append(f"  {r['metric']:<34}{shown:>6} " + "".join(cells))
    lines += [f"  {title(L)}: {why}" for L, why in lost.items() if why is not None]
    lines.append("  (* lowest of the laws that kept control; n.r. = not recovered inside the "
                 "window)")
    return "\n".join(lines)


# -------------------------------------------------------------------------------- figures

def _decimate(n: int, cap: int = 5000) -> slice:
    return slice(None, None, max(1, n // cap))


def figures(logs: dict, onsets, out_dir, name: str = "", outcomes: dict | None = None
            ) -> list[str]:
    """PNG figures like the paper's: attitude (Figs 2/5/8), errors (3/6/9), motors (4/7/10).
    ``outcomes``: label -> :func:`control_outcome` (default: judged here by the default
    criteria)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    labels = list(logs)
    paths = []
    pre = f"{name}_" if name else ""

    def marks(ax):
        for o in onsets:
            ax.axvline(o, color="0.4", ls=":", lw=1)

    fig, axs = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    ref_log = logs[labels[0]]
    sl = _decimate(len(ref_log.t))
    for k, ax in enumerate(axs):
        ax.plot(ref_log.t[sl], ref_log.reference[sl, k], "k--", lw=1.5, label="reference")
        for L in labels:
            lg = logs[L]
            s = _decimate(len(lg.t))
            ax.plot(lg.t[s], lg.attitude[s, k], lw=1, label=title(L))
        marks(ax)
        ax.set_ylabel(f"{AXES[k]} (rad)")
        ax.grid(alpha=0.3)
    axs[0].legend(loc="upper right", fontsize=8, ncol=3)
    axs[-1].set_xlabel("t (s)")
    fig.suptitle(f"{name}: attitude tracking (faults dotted)")
    paths.append(save_figure(fig, out / f"{pre}attitude.png"))

    if outcomes is None:
        outcomes = {L: control_outcome(logs[L], Criteria(), onsets) for L in labels}
    lost = {L: outcomes[L]["t_loss_s"] for L in labels
            if outcomes.get(L, {}).get("status") == "lost"}
    fig, axs = plt.subplots(3, 1, figsize=(10, 8), sharex=True)
    for k, ax in enumerate(axs):
        for L in labels:
            lg = logs[L]
            s = _decimate(len(lg.t))
            ax.plot(lg.t[s], lg.error[s, k], lw=1, label=title(L))
        marks(ax)
        ax.set_ylabel(f"e {AXES[k]} (rad)")
        ax.grid(alpha=0.3)
        # y-range: after the reaching transient (t > 5 s), from the laws that kept control;
        # a law that lost control runs off scale and its label says so
        lims = [float(np.max(np.abs(logs[L].error[logs[L].t > 5.0, k]), initial=0.0))
                for L in labels if L not in lost]
        kept = [x for x in lims if np.isfinite(x)]
        if kept:
            lim = max(max(kept) * 1.1, 1e-4)
            ax.set_ylim(-lim, lim)
    handles, names = axs[0].get_legend_handles_labels()
    names = [n + (f" (lost control at t = {lost[L]:.2f} s, off scale)" if L in lost else "")
             for n, L in zip(names, labels)]
    axs[0].legend(handles, names, loc="upper right", fontsize=8, ncol=2)
    axs[-1].set_xlabel("t (s)")
    fig.suptitle(f"{name}: tracking errors (y-range: t > 5 s; faults dotted)")
    paths.append(save_figure(fig, out / f"{pre}errors.png"))

    fig, axs = plt.subplots(len(labels), 1, figsize=(10, 2.4 * len(labels) + 1), sharex=True,
                            squeeze=False)
    for ax, L in zip(axs[:, 0], labels):
        lg = logs[L]
        s = _decimate(len(lg.t), 20000)
        for i in range(lg.motors.shape[1]):
            ax.plot(lg.t[s], lg.motors[s, i], lw=0.6, label=f"u{i + 1}")
        marks(ax)
        ax.set_ylabel(title(L), fontsize=9)
        ax.grid(alpha=0.3)
    axs[0, 0].legend(loc="upper right", fontsize=8, ncol=4)
    axs[-1, 0].set_xlabel("t (s)")
    fig.suptitle(f"{name}: motor commands u_i (faults dotted)")
    paths.append(save_figure(fig, out / f"{pre}motors.png"))
    return paths


# --------------------------------------------------------------------------------- report

def _no_nan(obj):
    """JSON has no NaN: an empty window's metric (NaN) is written as null."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _no_nan(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_no_nan(v) for v in obj]
    return obj


def report(scenario, logs: dict, out_dir=None, json_path=None, stream=STDOUT, *,
           onsets=None, skip_s: float = DEFAULT_SKIP_S, band_rad: float = DEFAULT_BAND_RAD,
           u_limits=None, criteria: Criteria | None = None) -> dict:
    """Tables (to ``stream``), JSON (to ``json_path``) and figures (into ``out_dir``).

    ``scenario``: a :class:`~quadftc_sitl.scenario.Scenario` or None (then ``onsets`` come from
    the logs' ``fault_times`` and ``u_limits`` from the argument). ``logs``: label -> FlightLog.
    Only the logs' t, error, motors, attitude, reference and fault_times are read.
    ``criteria``: when a flight counts as lost (default: the campaigns' defaults with
    ``skip_s``). Returns the dict that is written as JSON.
    """
    stream = _out(stream)
    if onsets is None:
        if scenario is not None:
            onsets = scenario.faults.onsets()
        else:
            first = next(iter(logs.values()), None)
            onsets = list(first.fault_times) if first is not None else []
    if u_limits is None and scenario is not None:
        u_limits = (scenario.vehicle.u_min, scenario.vehicle.u_max)
    name = scenario.name if scenario is not None else \
        next((lg.scenario for lg in logs.values()), "")
    crit = dataclasses.replace(Criteria(), skip_s=skip_s) if criteria is None else criteria
    results = {L: flight_metrics(lg, onsets, skip_s, band_rad, u_limits) for L, lg in logs.items()}
    for L, lg in logs.items():
        results[L]["law"] = L
        results[L]["outcome"] = control_outcome(lg, crit, onsets)
    out = dict(scenario=name, onsets=list(onsets), skip_s=skip_s, band_rad=band_rad,
               criteria=dataclasses.asdict(crit),
               units=dict(error="rad", time="s", tv="motor-command units per s"),
               laws=results, summary=summary(results))
    if stream is not None:
        print(f"\n== {name}: fault onsets {', '.join(f'{o:g} s' for o in onsets) or 'none'};"
              f" errors in mrad; pre-fault window skips the first {skip_s:g} s; recovery ="
              f" time until |e| stays < {band_rad:g} rad ==", file=stream)
        print(f"   ({criteria_text(crit)})", file=stream)
        for m in results.values():
            print(format_law_table(m), file=stream)
        print("\nside by side:", file=stream)
        print(format_summary(out["summary"]), file=stream, flush=True)
    from .motor_loss import fdi_figure, format_rows, judge_log
    z_ref = scenario.reference.altitude_m if scenario is not None else 10.0
    fdi = {L: r for L, lg in logs.items() if (r := judge_log(lg, z_ref)) is not None}
    if fdi:   # flights with the motor FDI (logrow.FDI_FIELDS): detection, altitude, spin
        out["motor_loss"] = fdi
        if stream is not None:
            print(f"\nmotor FDI and supervisor (altitude reference {z_ref:g} m; kept, judged"
                  " over the last 2 s: the thrust axis within 30 deg and the altitude within 1 m"
                  " in the relaxed hover, the attitude within 0.2 rad otherwise; at every step"
                  " no gyro axis at 2000 deg/s, the thrust axis above horizontal, all finite):",
                  file=stream)
            print(format_rows(fdi), file=stream, flush=True)
    if out_dir is not None and logs:
        out["figures"] = figures(logs, onsets, out_dir, name,
                                 {L: results[L]["outcome"] for L in results})
        if fdi:
            pre = f"{name}_" if name else ""
            out["figures"].append(fdi_figure(logs, Path(out_dir) / f"{pre}fdi.png", name))
        if stream is not None:
            print("figures: " + ", ".join(out["figures"]), file=stream)
    if json_path is not None:
        p = Path(json_path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(_no_nan(out), indent=1, allow_nan=False), encoding="utf-8")
        if stream is not None:
            print(f"json: {p}", file=stream)
    return out


# ------------------------------------------------------------------------------------ CLI

DEFAULT_OUT = "compare-results"


def register(sub) -> None:
    from ..cliargs import add_figures, add_json, add_laws, add_preset, add_scenario
    p = sub.add_parser("compare", help="fly every law on a scenario in process and compare",
                       description=__doc__.split("\n\n")[0])
    add_scenario(p)
    add_laws(p)
    p.epilog = "A law may carry its own preset: --law nn_anftsmc@paper,nn_anftsmc@tuned."
    add_preset(p)
    p.add_argument("--out", default=DEFAULT_OUT, metavar="DIR",
                   help=f"results directory: the figures go to OUT/<scenario>/ (default "
                        f"{DEFAULT_OUT})")
    add_figures(p, "OUT/<scenario>/")
    add_json(p)
    p.add_argument("--steps", type=int, default=None, help="fly only this many steps")
    p.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                   help="laws flown in parallel processes (default: one per CPU; results are "
                        "the same for any value)")
    p.add_argument("--skip", type=float, default=DEFAULT_SKIP_S,
                   help=f"initial transient left out of the pre-fault window (s, default "
                        f"{DEFAULT_SKIP_S:g})")
    p.add_argument("--band", type=float, default=DEFAULT_BAND_RAD,
                   help=f"recovery band on |error| (rad, default {DEFAULT_BAND_RAD:g})")
    p.set_defaults(func=main)


def main(args) -> int:
    from ..cliargs import check_laws, check_preset, figures_of, laws_of, scenario_of
    from ..scenario import load_scenario, resolve_scenario
    laws = laws_of(args, DEFAULT_LAWS)
    check_preset(args.preset)
    check_laws(laws, allow_preset=True)
    sc = load_scenario(resolve_scenario(scenario_of(args)))
    print(f"{sc.name}: {sc.description} ({sc.duration_s:g} s at {1 / sc.dt_s:g} Hz)", flush=True)
    t0 = time.perf_counter()
    logs = fly(sc, laws, args.preset, args.steps, jobs=args.jobs)
    print(f"  all laws in {time.perf_counter() - t0:.1f} s", flush=True)
    report(sc, logs, figures_of(args, str(Path(args.out) / sc.name)), args.json,
           skip_s=args.skip, band_rad=args.band)
    return 0
