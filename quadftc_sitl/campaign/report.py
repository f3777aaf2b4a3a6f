"""``quadftc campaign report DB``: success rates with Wilson 95 % intervals, error quantiles,
the loss-of-control boundary, figures; ``export``: the rows as CSV.

Success rate = kept / (kept + lost); flights that raised (error rows) are counted and shown but
left out of the rate. The interval is Wilson's score interval (z = 1.96), which stays inside
[0, 1] and is honest at 0 % and 100 %, where the normal approximation says ±0.
"""
from __future__ import annotations

import csv
import json
import math
import sys
from pathlib import Path

import numpy as np

from ..analysis.compare import save_figure
from ..analysis.compare import title as law_title
from .store import NAMES, Store

Z95 = 1.959963984540054


def wilson(k: int, n: int, z: float = Z95) -> tuple[float, float, float]:
    """(rate, low, high) of k successes in n trials; (nan, 0, 1) for n = 0."""
    if n == 0:
        return math.nan, 0.0, 1.0
    p = k / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    # at 0 and n the bound is exactly 0 or 1 (the formula gives it up to rounding)
    return p, 0.0 if k == 0 else max(0.0, c - h), 1.0 if k == n else min(1.0, c + h)


def title(label: str) -> str:
    """A variant's title: the law's, and its FDI mode unless off (label ``law`` or
    ``law/mode``)."""
    law, _, mode = label.partition("/")
    return law_title(law) + ("" if mode in ("", "off") else f" +{mode}")


def variants(meta: dict, rows: list[dict]) -> list[str]:
    """The label of every law x FDI mode the campaign flew: ``law/mode``, or the law alone
    when the campaign had no FDI (databases from before the FDI modes included)."""
    laws = [L for L in meta.get("laws", "").split(",") if L] or sorted({r["law"] for r in rows})
    modes = [m for m in meta.get("fdi", "").split(",") if m] or ["off"]
    if modes == ["off"]:
        return laws
    return [f"{L}/{m}" for L in laws for m in modes]


def _of(rows: list[dict], label: str) -> list[dict]:
    """The rows of variant ``label`` (``law`` or ``law/mode``)."""
    law, _, mode = label.partition("/")
    return [r for r in rows if r["law"] == law and (r.get("fdi") or "off") == (mode or "off")]


def _fdi_summary(rs: list[dict], kept: list[dict]) -> dict | None:
    """Detection delay, isolation and false alarms of one variant's FDI flights."""
    rs = [r for r in rs if r.get("detections") is not None]
    if not rs:
        return None
    faulty = [r for r in rs if r["n_faulty"] > 0]
    det = [r for r in faulty if r["detect_delay_s"] is not None]
    return dict(flights=len(rs), faulty=len(faulty), detected=len(det),
                isolation_ok=sum(r["isolation_ok"] == 1 for r in det),
                detect_delay_s=_q([r["detect_delay_s"] for r in det], (0.5, 0.9, 1.0)),
                false_alarms=sum(r["false_alarms"] for r in rs),
                flights_with_false_alarm=sum(r["false_alarms"] > 0 for r in rs),
                flight_s=sum(r["flown_s"] or 0.0 for r in rs),
                relaxed=sum((r["relaxed_s"] or 0) > 0 for r in rs),
                altitude_lost_m=_q([r["altitude_lost_m"] for r in kept
                                    if r.get("altitude_lost_m") is not None], (0.5, 0.9, 1.0)))


def _post_rmse(r: dict) -> float | None:
    v = [r[f"rmse_post_{a}_rad"] for a in ("roll", "pitch", "yaw")]
    v = [x for x in v if x is not None]
    return max(v) if v else None


def _q(vals, qs=(0.5, 0.9, 0.99)):
    vals = [v for v in vals if v is not None and math.isfinite(v)]
    return [float(np.quantile(vals, q)) if vals else None for q in qs]


def severity_bins(n_bins: int = 10) -> list[tuple[float, float]]:
    e = np.linspace(0.0, 1.0, n_bins + 1)
    return [(float(a), float(b)) for a, b in zip(e[:-1], e[1:])]


def _in_bin(s: float, lo: float, hi: float) -> bool:
    return lo <= s < hi or (hi == 1.0 and s == 1.0)


def boundary(points: list[tuple[float, float, float]], level: float = 0.5) -> float | None:
    """Severity where the binned success rate first drops below ``level`` (linear between bin
    centres). ``points`` = (bin centre, rate, n). None if it never does; 0 if it starts below."""
    pts = [(c, r) for c, r, n in points if n > 0 and math.isfinite(r)]
    if not pts:
        return None
    if pts[0][1] < level:
        return pts[0][0]
    for (c0, r0), (c1, r1) in zip(pts, pts[1:]):
        if r1 < level <= r0:
            return c0 + (r0 - level) / (r0 - r1) * (c1 - c0)
    return None


def summarise(store: Store, n_bins: int = 10) -> dict:
    meta = store.meta()
    rows = store.rows()
    out = {"campaign": meta.get("name"), "code_version": meta.get("code_version"),
           "flights_expected": int(meta.get("flights", 0)), "flights_stored": len(rows),
           "laws": {}}
    bins = severity_bins(n_bins)
    for L in variants(meta, rows):
        rs = _of(rows, L)
        kept = [r for r in rs if r["status"] == "ok"]
        lost = [r for r in rs if r["status"] == "lost"]
        err = [r for r in rs if r["status"] == "error"]
        n = len(kept) + len(lost)
        rate, lo, hi = wilson(len(kept), n)
        by_sev = []
        for a, b in bins:
            rk = sum(_in_bin(r["severity"], a, b) for r in kept)
            rn = rk + sum(_in_bin(r["severity"], a, b) for r in lost)
            p, plo, phi = wilson(rk, rn)
            by_sev.append(dict(lo=a, hi=b, kept=rk, n=rn, rate=p, low=plo, high=phi))
        def group(sel, kept=kept, lost=lost):
            k_, n_ = sum(sel(r) for r in kept), sum(sel(r) for r in kept + lost)
            sev = []
            for a, b in bins:
                rk = sum(sel(r) and _in_bin(r["severity"], a, b) for r in kept)
                rn = rk + sum(sel(r) and _in_bin(r["severity"], a, b) for r in lost)
                sev.append(((a + b) / 2, wilson(rk, rn)[0], rn))
            p_, lo_, hi_ = wilson(k_, n_)
            return dict(kept=k_, n=n_, rate=p_, low=lo_, high=hi_, boundary_50=boundary(sev))
        by_motor = {str(m): group(lambda r, m=m: r["motors"] == str(m)) for m in range(1, 5)}
        by_kind = {"permanent": group(lambda r: r["n_faulty"] > 0 and not r["intermittent"]),
                   "intermittent": group(lambda r: r["n_faulty"] > 0 and bool(r["intermittent"])),
                   "no fault": group(lambda r: r["n_faulty"] == 0),
                   "two or more motors": group(lambda r: r["n_faulty"] >= 2)}
        reasons: dict[str, int] = {}
        for r in lost:
            key = (r["reason"] or "").split(":")[0]
            reasons[key] = reasons.get(key, 0) + 1
        lost_sev = [r["severity"] for r in lost]
        kept_sev = [r["severity"] for r in kept]
        out["laws"][L] = dict(
            flights=len(rs), kept=len(kept), lost=len(lost), errors=len(err),
            success=rate, low=lo, high=hi, by_severity=by_sev,
            boundary_50=boundary([((d["lo"] + d["hi"]) / 2, d["rate"], d["n"]) for d in by_sev]),
            lowest_lost_severity=min(lost_sev) if lost_sev else None,
            highest_kept_severity=max(kept_sev) if kept_sev else None,
            lost_reasons=reasons, by_motor=by_motor, by_kind=by_kind,
            t_loss_after_onset_s=_q([r["t_loss_s"] - r["onset_s"] for r in lost
                                     if r["onset_s"] is not None and r["t_loss_s"] is not None]),
            post_rmse_rad=_q([_post_rmse(r) for r in kept]),
            peak_error_rad=_q([r["peak_error_rad"] for r in kept]),
            tv_per_s=_q([r["tv_per_s"] for r in kept]),
            errors_examples=[r["error"] for r in err[:3]],
            fdi=_fdi_summary(rs, kept))
    return out


def _pct(x) -> str:
    return "   -  " if x is None or not math.isfinite(x) else f"{100 * x:5.1f}%"


def _mr(x) -> str:
    return "    -" if x is None else f"{1e3 * x:7.2f}"


def format_report(s: dict) -> str:
    laws = list(s["laws"])
    lines = [f"campaign {s['campaign']}: {s['flights_stored']}/{s['flights_expected']} flights "
             f"(code {s['code_version']})",
             "",
             f"  {'law':<14}{'flights':>8}{'kept':>7}{'lost':>7}{'err':>5}  "
             f"{'success [95 % Wilson]':<24}{'50 % boundary':>14}   "
             f"{'post RMSE p50/p90/p99 (mrad, kept)':<36}{'peak p50/p90 (mrad)':<20}"]
    for L, d in s["laws"].items():
        b = d["boundary_50"]
        q, pk = d["post_rmse_rad"], d["peak_error_rad"]
        lines.append(
            f"  {title(L):<14}{d['flights']:>8}{d['kept']:>7}{d['lost']:>7}{d['errors']:>5}  "
            f"{_pct(d['success'])} [{_pct(d['low']).strip()}, {_pct(d['high']).strip()}]"
            .ljust(24 + 43) + f"{'  none' if b is None else f'sev {b:.2f}':>14}   "
            + f"{_mr(q[0])}{_mr(q[1])}{_mr(q[2])}".ljust(36) + f"{_mr(pk[0])}{_mr(pk[1])}")
    lines += ["", "  success by severity (max loss over the faulty motors; 1 = motor off):",
              f"  {'severity':<12}" + "".join(f"{title(L):>32}" for L in laws)]
    first = s["laws"][laws[0]]["by_severity"] if laws else []
    for i, bn in enumerate(first):
        cells = []
        for L in laws:
            d = s["laws"][L]["by_severity"][i]
            if d["n"] == 0:
                cells.append(f"{'-':>32}")
            else:
                cells.append(f"{_pct(d['rate']).strip()} [{_pct(d['low']).strip()}, "
                             f"{_pct(d['high']).strip()}] n={d['n']}".rjust(32))
        lines.append(f"  {bn['lo']:.1f}-{bn['hi']:.1f}     " + "".join(cells))
    lines.append("")
    for L, d in s["laws"].items():
        why = ", ".join(f"{k} {v}" for k, v in sorted(d["lost_reasons"].items())) or "-"
        tl = d["t_loss_after_onset_s"][0]
        lo_l, hi_k = d["lowest_lost_severity"], d["highest_kept_severity"]
        lines.append(f"  {title(L)}: lost by {why}"
                     + ("" if tl is None else f", median {tl:.2f} s after the onset")
                     + ("" if lo_l is None else f"; lowest lost severity {lo_l:.3f}")
                     + ("" if hi_k is None else f"; highest kept {hi_k:.3f}"))
        bm = [f"M{m} {'-' if g['boundary_50'] is None else format(g['boundary_50'], '.2f')}"
              f" (n={g['n']})" for m, g in d["by_motor"].items() if g["n"]]
        if bm:
            lines.append("    50 % boundary by motor (one faulty motor): " + ", ".join(bm))
        bk = [f"{k} {_pct(g['rate']).strip()} [{_pct(g['low']).strip()}, "
              f"{_pct(g['high']).strip()}] n={g['n']}" for k, g in d["by_kind"].items()
              if g["n"]]
        lines.append("    success: " + "; ".join(bk))
        if d["errors"]:
            lines.append(f"    errors: {d['errors']}, e.g. {d['errors_examples'][0]}")
        fd = d.get("fdi")
        if fd:
            q = fd["detect_delay_s"]
            dl = "-" if q[0] is None else \
                f"p50 {1e3 * q[0]:.0f} / p90 {1e3 * q[1]:.0f} / max {1e3 * q[2]:.0f} ms"
            al = fd["altitude_lost_m"]
            lines.append(
                f"    FDI: detected {fd['detected']}/{fd['faulty']} faulty flights, delay {dl}; "
                f"isolation correct {fd['isolation_ok']}/{fd['detected']}; false alarms "
                f"{fd['false_alarms']} in {fd['flights_with_false_alarm']} of {fd['flights']} "
                f"flights ({fd['flight_s']:.0f} s flown); relaxed hover in {fd['relaxed']}"
                + ("" if al[0] is None else
                   f"; altitude lost (kept, after the onset) p50 {al[0]:.2f} / max {al[2]:.2f} m"))
    return "\n".join(lines)


# ------------------------------------------------------------------------------ figures

def figures(store: Store, s: dict, out_dir) -> list[str]:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = s["campaign"]
    rows = store.rows()
    laws = list(s["laws"])
    paths = []

    fig, ax = plt.subplots(figsize=(9, 5))
    for L in laws:
        b = [d for d in s["laws"][L]["by_severity"] if d["n"] > 0]
        x = [(d["lo"] + d["hi"]) / 2 for d in b]
        line, = ax.plot(x, [100 * d["rate"] for d in b], "o-", lw=1.5, ms=4, label=title(L))
        ax.fill_between(x, [100 * d["low"] for d in b], [100 * d["high"] for d in b],
                        color=line.get_color(), alpha=0.15)
    ax.set_xlabel("severity (max loss of effectiveness; 1 = motor off)")
    ax.set_ylabel("kept control (%)")
    ax.set_ylim(-2, 102)
    ax.set_xlim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"{name}: success rate against severity (bands: Wilson 95 %)")
    paths.append(save_figure(fig, out / f"{name}_success_vs_severity.png"))

    fig, axs = plt.subplots(1, len(laws), figsize=(3.6 * len(laws) + 1, 4), sharey=True,
                            squeeze=False)
    for ax, L in zip(axs[0], laws):
        rs = [r for r in _of(rows, L) if r["onset_s"] is not None]
        for status, mk, col, lab in (("ok", "o", "tab:green", "kept"),
                                     ("lost", "x", "tab:red", "lost"),
                                     ("error", "s", "k", "error")):
            sel = [r for r in rs if r["status"] == status]
            if sel:
                ax.scatter([r["onset_s"] for r in sel], [r["severity"] for r in sel], s=9,
                           marker=mk, c=col, lw=0.8, label=f"{lab} ({len(sel)})", alpha=0.7)
        b = s["laws"][L]["boundary_50"]
        if b is not None:
            ax.axhline(b, color="0.3", ls="--", lw=1, label=f"50 % at {b:.2f}")
        ax.set_title(title(L), fontsize=10)
        ax.set_xlabel("onset (s)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower left")
    axs[0, 0].set_ylabel("severity")
    fig.suptitle(f"{name}: loss-of-control boundary (severity against onset)")
    paths.append(save_figure(fig, out / f"{name}_boundary.png"))

    fig, ax = plt.subplots(figsize=(9, 5))
    for L in laws:
        v = np.sort([x for x in (_post_rmse(r) for r in _of(rows, L)
                                 if r["status"] == "ok") if x is not None])
        if len(v):
            ax.step(1e3 * v, np.arange(1, len(v) + 1) / len(v), where="post", label=title(L))
    ax.set_xscale("log")
    ax.set_xlabel("post-fault RMSE, worst axis (mrad), flights that kept control")
    ax.set_ylabel("fraction of flights")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    ax.set_title(f"{name}: error distribution per law (empirical CDF)")
    paths.append(save_figure(fig, out / f"{name}_errors.png"))
    return paths


def export_csv(store: Store, path) -> int:
    rows = store.rows()
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with open(p, "w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(NAMES)
        for r in rows:
            w.writerow(["" if r[c] is None else (repr(r[c]) if isinstance(r[c], float) else r[c])
                        for c in NAMES])
    return len(rows)


def report(db, figures_dir=None, json_path=None, stream=...) -> dict:
    """Table to ``stream`` (default: stdout at call time; None: silent), figures, JSON."""
    stream = sys.stdout if stream is ... else stream
    st = Store.open(db)
    try:
        s = summarise(st)
        if stream is not None:
            print(format_report(s), file=stream)
        if figures_dir is not None:
            s["figures"] = figures(st, s, figures_dir)
            if stream is not None:
                print("figures: " + ", ".join(s["figures"]), file=stream)
        if json_path is not None:
            Path(json_path).write_text(json.dumps(s, indent=1, default=float), encoding="utf-8")
        return s
    finally:
        st.conn.close()
