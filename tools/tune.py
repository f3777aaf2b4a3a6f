#!/usr/bin/env python3
"""Fair, reproducible gain tuning for the four attitude laws; writes ``[tuned.*]`` in presets.toml.

Protocol (the same for every law; docs/gains.md explains the why):

* Flight: the first ``--seconds`` (default 15 s) of ``scenarios/nominal.toml`` -- no fault, no
  disturbance, no model mismatch. Faults are never flown here. The only excitation an exact model
  cannot cancel is the reaching phase from the level start to θd(0) = 0.13 rad, plus the float32
  wire; so the cost measures how fast and how cleanly a law converges.
* Budget: every law flies exactly the same number of grid points (72), deterministic: no random
  numbers anywhere, so a re-run gives the same table.
* Cost J: mean over roll, pitch, yaw of the attitude RMSE over the whole flight (from t = 0).
* Constraints (the same numbers for every law):
    - no motor command at a limit (u_min or u_max) at any step;
    - peak motor deviation from hover |u_i - u_hover| <= PEAK_DEV (250, half the hover command):
      the same effort budget for the transient;
    - chattering: total variation of the four motor commands after the first 2 s,
      Σ_i Σ_k |u_i[k+1] - u_i[k]| per second <= TV_CAP (30 /s; smooth tracking alone costs ~18 /s,
      a boundary layer with K dt / φ > 2 or a bare sign() costs 1e3..1e6 /s);
    - max |error| < 0.5 rad (did not lose the vehicle).
* Choice: among the feasible points, those with J <= (1 + TOL) J_best (TOL = 10 %) are
  "equally good at fault-free tracking"; of these the most robust is taken: the largest
  value of the law's robustness gains (SMC: K; ASMC: γ; ANFTSMC: η̂(0); NN-ANFTSMC: μ1, then μ2),
  then the lowest J. A law whose robustness gain hurts nominal tracking or chatters is held back
  by the same rule as every other law.
* Fixed (chosen, not tuned, the same for both NFTSM laws): α = 2, λ1 = 1, p = 30, l = 20
  (paper), z2_floor = 1e-3 rad/s; ϑ = 1e-4 (paper). ASMC: K̂(0) = 1 and K_max = φ / dt, the
  discrete-time stability bound K dt / φ <= 1 (docs/derivations.md, "Boundary layer in
  discrete time": > 2 is unstable) applied to the adapted gain, because nothing else stops K̂
  from climbing into that region.
  NN-ANFTSMC: 5 nodes, σ = 7.5, centres 0.5 (paper; with inputs of order 0.1 rad this is an
  adaptive bias), η̂(0) = 1, ĥ(0) = I (nominal model), projection ĥ ∈ [0.5 I, 20 I].

* Other airframes (``--vehicle FILE --preset NAME``): the same flight, grids, cost and choice
  with that vehicle file; the two motor constraints are the same *fractions of the hover
  command* (250 / 500.6 and 30 / 500.6 per second: for the paper's vehicle exactly the numbers
  above), because a motor command's units are the vehicle's own (Newtons, squared rad/s, ...).
  Written as ``[NAME.*]``, the other sections of presets.toml kept. ``--limits-from-s 2``
  (used for the two airframes): the motor constraints judged after the reaching phase only;
  default 0, the whole flight, as for the paper's vehicle (docs/gains.md says why).

* The airframes as published (``--px4``, with ``--vehicle``): the law flies as ``quadftc run
  --px4`` flies it (``quadftc_sitl.px4sim``): at the vehicle file's sensor rate
  (``[sensors] imu_rate_hz``, 250 Hz), on the estimator (``--state``), through the file's rotor
  lag (``[rotor] time_constant_s``) and the controller's lag compensator (``lag_lead_ratio``).
  The objective is fault-aware (``--faults``, implied by ``--px4``): the flight is the first
  ``--seconds`` (12 s) of the nominal reference with a *tuning fault* -- motor 2 loses 30 % at
  half time -- that none of the paper's scenarios flies (they fault motors 4 and 3 by 20-25 %),
  so the laws are not tuned on the flights they are judged on. J = mean of the attitude RMSE
  before the fault (from t = 0, the reaching phase included) and after it. The choice is then
  the feasible point of lowest J (robustness is in J; the "largest robustness gain within 10 %"
  rule is not used: it gave ASMC γ = 1e5, K̂ at K_max at once, ASMC == SMC). ASMC's points
  must adapt: K̂ below K_max at the fault onset on every axis (one at K_max before the fault is
  the SMC point K = K_max, which the SMC grid flies). K_max = φ / dt with the law's dt
  (1 / imu_rate_hz). Grids: FAULT_GRIDS (72 points each).

Usage:  python tools/tune.py [--seconds 15] [--jobs 2] [--write] [--law smc,asmc,...]
                             [--vehicle vehicles/px4_sih_quadx.toml --preset tuned_sih
                              --limits-from-s 2] [--px4 [--state estimate|truth]]
Without --write it prints the table and the TOML it would write.
"""
from __future__ import annotations

import argparse
import datetime as _dt
import itertools
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from quadftc_sitl.cliargs import add_laws, laws_of  # noqa: E402
from quadftc_sitl.controllers import LAWS, PRESETS_FILE  # noqa: E402
from quadftc_sitl.sim import simulate  # noqa: E402
from quadftc_sitl.scenario import load_scenario  # noqa: E402

SCENARIO = REPO / "scenarios" / "nominal.toml"
PEAK_DEV = 250.0
TV_CAP = 30.0
TV_FROM_S = 2.0
# --limits-from-s: the motor constraints (no motor at a limit, peak deviation) judged from this
# time on; 0 (default) = the whole flight, the protocol the paper vehicle's presets come from;
# 2 = after the reaching phase, the instant the chattering measure starts (the other airframes:
# docs/gains.md, "Other airframes")
LIMITS_FROM_S = 0.0
MAX_ERR = 0.5
TOL = 0.10

DT = 0.001  # nominal.toml's dt_s; K_max = φ / dt for ASMC

FIXED_NFTSM = dict(alpha=2.0, lambda1=1.0, p=30.0, l=20.0, z2_floor=1e-3, theta=1e-4)

# law -> (fixed gains, {gain: grid values}, robustness key gains in priority order).
# Every grid has 72 points.
GRIDS = {
    "smc": (dict(), {"lambda": [5.0, 10.0, 20.0],
                     "K": [25.0, 50.0, 100.0, 200.0, 400.0, 800.0],
                     "boundary": [0.05, 0.1, 0.2, 0.5]}, ("K",)),
    "asmc": (dict(K0=1.0), {"lambda": [5.0, 10.0, 20.0],
                            "gamma": [1.0, 10.0, 100.0, 1e3, 1e4, 1e5],
                            "boundary": [0.05, 0.1, 0.2, 0.5]}, ("gamma",)),
    "anftsmc": (dict(FIXED_NFTSM), {"c1": [2.0, 5.0, 10.0], "lambda2": [0.1, 0.5],
                                    "eta0": [10.0, 25.0, 50.0, 100.0, 200.0, 400.0],
                                    "boundary": [0.02, 0.1]}, ("eta0",)),
    "nn_anftsmc": (dict(FIXED_NFTSM, eta0=1.0, sigma=7.5, centre_lo=0.5, centre_hi=0.5,
                        nodes=5.0, h_min_ratio=0.5, h_max_ratio=20.0),
                   {"c1": [2.0, 5.0, 10.0], "lambda2": [0.1, 0.5],
                    "mu1": [1e3, 1e4, 1e5], "mu2": [1e-4, 1e-2],
                    "boundary": [0.02, 0.1]}, ("mu1", "mu2")),
}


# The fault-aware protocol (--faults / --px4): the grids reach lower adaptation rates for
# NN-ANFTSMC (with rotor lag its Ŵ loop's bandwidth H |V| √μ1 must stay below 1/τ: docs/gains.md)
# and give it η̂(0) as ANFTSMC has it. Boundary layers are given for a 1 kHz law and scaled by
# dt / 1 ms (points()): the discrete-time bound K dt / φ < 2 (docs/derivations.md) is then the
# same at 250 Hz as at 1 kHz -- a sample-rate-aware layer. 72 points each.
FAULT_GRIDS = {
    "smc": (dict(), {"lambda": [5.0, 10.0, 20.0],
                     "K": [25.0, 50.0, 100.0, 200.0, 400.0, 800.0],
                     "boundary": [0.05, 0.1, 0.2, 0.5]}, ()),
    "asmc": (dict(K0=1.0), {"lambda": [5.0, 10.0, 20.0],
                            "gamma": [1.0, 10.0, 100.0, 1e3, 1e4, 1e5],
                            "boundary": [0.05, 0.1, 0.2, 0.5]}, ()),
    "anftsmc": (dict(FIXED_NFTSM), {"c1": [2.0, 5.0, 10.0], "lambda2": [0.1, 0.5],
                                    "eta0": [10.0, 25.0, 50.0, 100.0, 200.0, 400.0],
                                    "boundary": [0.02, 0.1]}, ()),
    "nn_anftsmc": (dict(FIXED_NFTSM, sigma=7.5, centre_lo=0.5, centre_hi=0.5,
                        nodes=5.0, h_min_ratio=0.5, h_max_ratio=20.0),
                   {"c1": [5.0, 10.0], "lambda2": [0.1, 0.5],
                    "mu1": [1.0, 10.0, 100.0], "mu2": [1e-4, 1e-2],
                    ("eta0", "boundary"): [(1.0, 0.02), (100.0, 0.02), (100.0, 0.1)]}, ()),
}
TUNING_FAULT = dict(motor=2, loss=0.30)   # at half the flight; no paper scenario flies it
# the motor constraints (limits, peak deviation, TV) are not judged in the first second after
# the tuning fault: every law saturates a motor for tens of ms reacting to a 30 % loss, and
# that reaction is what J pays for
FAULT_WINDOW_S = 1.0
# fault-aware peak deviation from hover: 0.6 of the hover command instead of 0.5 (a 30 % loss
# alone puts the failed motor 0.43 above hover)
FAULT_PEAK_SCALE = 1.2
# --px4: the chattering cap x10 (0.3 of the hover command per second): at 250 Hz on the
# estimator a smooth flight costs 0.05-0.3 /s (the estimate's steps at the 10 Hz GPS fixes,
# through the lag compensator's lead), bang-bang between the limits 100-600 /s (measured,
# docs/gains.md); the cap still separates them by 300x
PX4_TV_SCALE = 10.0


def derived(law: str, gains: dict, dt: float = DT) -> dict:
    """Gains that follow from others by a stated rule."""
    if law == "asmc":
        return {"K_max": gains["boundary"] / dt}
    return {}


def points(law: str, grids: dict | None = None, dt: float = DT) -> list[dict]:
    fixed, grid, _ = (grids or GRIDS)[law]
    names = list(grid)
    out = []
    for vals in itertools.product(*(grid[n] for n in names)):
        g = dict(fixed)
        for n, v in zip(names, vals):
            g.update(zip(n, v) if isinstance(n, tuple) else [(n, v)])
        if grids is FAULT_GRIDS and "boundary" in g:   # the layer's width in units of the
            g["boundary"] *= dt / DT                      # law's step (K dt / φ kept)
        g.update(derived(law, g, dt))
        out.append(g)
    return out


HOVER_PAPER = 500.6482758620690   # the paper's vehicle's hover command: the constraints' scale


def nominal(vehicle_file: str | None):
    sc = load_scenario(SCENARIO)
    if vehicle_file:
        import dataclasses
        from quadftc_sitl.vehicle_file import load_vehicle
        sc = dataclasses.replace(sc, vehicle=load_vehicle(vehicle_file))
    return sc


def with_tuning_fault(sc, seconds: float):
    """The nominal flight with TUNING_FAULT at half of ``seconds``."""
    import dataclasses
    from quadftc_sitl.core.faults import FaultEvent, FaultSchedule
    ev = FaultEvent(t_s=seconds / 2.0, motor=TUNING_FAULT["motor"], loss=TUNING_FAULT["loss"])
    return dataclasses.replace(sc, faults=FaultSchedule((ev,)))


def evaluate(args) -> dict:
    """Fly one grid point; return cost and constraint numbers."""
    law, gains, seconds, vehicle_file, limits_from_s, mode = args
    sc = nominal(vehicle_file)
    faults = mode is not None
    if faults:
        sc = with_tuning_fault(sc, seconds)
    steps = int(round(seconds / sc.dt_s))
    t0 = time.perf_counter()
    try:
        if mode in ("estimate", "truth"):
            from quadftc_sitl.px4sim import simulate_px4
            log = simulate_px4(sc, law, "tuned", steps=steps, state=mode,
                               stop=lambda t, err: not np.abs(err).max() < 2 * MAX_ERR, **gains)
        else:
            log = simulate(sc, law, "tuned", steps=steps, **gains)
    except (ValueError, OverflowError) as e:  # a gain set the law refuses
        return dict(law=law, gains=gains, ok=False, why=f"refused: {e}", J=math.inf)
    e, u, t = log.error, log.motors, log.t
    if len(t) < 2 or t[-1] < seconds - 2 * sc.dt_s * 4 - 1e-9:   # lost and stopped early
        return dict(law=law, gains=gains, ok=False, why=f"lost at {t[-1]:.2f} s", J=math.inf,
                    wall=time.perf_counter() - t0)
    v = sc.vehicle
    hover = v.hover_u
    peak_dev, tv_cap = PEAK_DEV * hover / HOVER_PAPER, TV_CAP * hover / HOVER_PAPER
    if faults:   # the failed motor's steady share (+43 % of hover for 30 %) needs room
        peak_dev *= FAULT_PEAK_SCALE
    if mode in ("estimate", "truth"):
        tv_cap *= PX4_TV_SCALE
    J = float(np.mean(np.sqrt(np.mean(e ** 2, axis=0))))
    extra = {}
    if faults:   # the mean of the pre-fault and post-fault RMSE
        tf = seconds / 2.0
        pre, post = t < tf - 1e-9, t >= tf - 1e-9
        j_pre = float(np.mean(np.sqrt(np.mean(e[pre] ** 2, axis=0))))
        j_post = float(np.mean(np.sqrt(np.mean(e[post] ** 2, axis=0))))
        J = 0.5 * (j_pre + j_post)
        extra = dict(J_pre=j_pre, J_post=j_post)
        if law == "asmc":   # does K̂ adapt? at the fault onset and at the end
            kh = log.internals["k_hat"]
            i_f = int(np.searchsorted(t, tf - 1e-9))
            extra.update(k_hat_fault=kh[max(0, i_f - 1)].tolist(), k_hat_end=kh[-1].tolist())
    tol = 1e-6 * (v.u_max - v.u_min)
    lm = t >= limits_from_s - 1e-9
    m = t >= TV_FROM_S
    if faults:   # the fault's own transient (FAULT_WINDOW_S after it) is not judged
        tf = seconds / 2.0
        quiet = (t < tf - 1e-9) | (t >= tf + FAULT_WINDOW_S - 1e-9)
        lm, m = lm & quiet, m & quiet
    sat = bool(np.any((u[lm] <= v.u_min + tol) | (u[lm] >= v.u_max - tol)))
    peak = float(np.max(np.abs(u[lm] - hover)))
    both = m[1:] & m[:-1]   # steps whose both ends are judged
    tv = float(np.sum(np.abs(np.diff(u, axis=0))[both]) / (np.count_nonzero(both)
                                                             * (t[1] - t[0])))
    emax = float(np.max(np.abs(e)))
    why = []
    if not np.isfinite(J) or emax >= MAX_ERR:
        why.append(f"max|e| {emax:.3g} rad")
    if sat:
        why.append("motor at limit")
    if peak > peak_dev:
        why.append(f"peak dev {peak:.3g}")
    if tv > tv_cap:
        why.append(f"TV {tv:.3g}/s")
    if "k_hat_fault" in extra and max(extra["k_hat_fault"]) >= 0.999 * gains["K_max"]:
        why.append("K_hat at K_max before the fault")
    return dict(law=law, gains=gains, ok=not why, why=", ".join(why) or "ok", J=J, peak=peak,
                tv=tv, emax=emax, wall=time.perf_counter() - t0, **extra)


def choose(law: str, results: list[dict], grids: dict | None = None) -> dict | None:
    """The most robust of the feasible points within TOL of the best J (GRIDS' key gains); with
    the fault-aware grids (no key gains: robustness is in J) the point of lowest J."""
    feas = [r for r in results if r["ok"]]
    if not feas:
        return None
    best = min(r["J"] for r in feas)
    keys = (grids or GRIDS)[law][2]
    near = [r for r in feas if r["J"] <= (1 + TOL) * best] if keys else feas
    near.sort(key=lambda r: (tuple(-r["gains"][k] for k in keys), r["J"]))
    pick = dict(near[0])
    pick["J_best"] = best
    pick["n_feasible"] = len(feas)
    pick["n_near"] = len(near)
    return pick


def _fmt(v: float) -> str:
    return f"{v:g}" if v != int(v) or abs(v) >= 1e5 else f"{v:.1f}"


def presets_text(picks: dict[str, dict], seconds: float, stamp: str) -> str:
    """presets.toml with the paper section kept verbatim and [tuned.*] regenerated."""
    old = PRESETS_FILE.read_text(encoding="utf-8")
    head, _, rest = old.partition("# ---- tuned")
    head = head.rstrip() + "\n\n"
    others = rest.split("\n# ---- ", 1)          # other airframes' sections follow: kept
    tail = "\n# ---- " + others[1] if len(others) > 1 else ""
    lines = [f"# ---- tuned: written by tools/tune.py on {stamp} "
             f"(python tools/tune.py --seconds {seconds:g} --write).",
             "# Fault-free nominal.toml only, first "
             f"{seconds:g} s; same 72-point budget per law; cost = mean attitude RMSE;",
             f"# constraints: no motor at a limit, |u - hover| <= {PEAK_DEV:g}, "
             f"TV after {TV_FROM_S:g} s <= {TV_CAP:g} /s;",
             f"# choice: most robust gains within {TOL:.0%} of the best cost. See docs/gains.md."]
    for law in LAWS:   # the registry, in its order
        p = picks.get(law)
        lines.append("")
        lines.append(f"[tuned.{law}]")
        if p is None:
            lines.append("# no feasible point: code defaults")
            continue
        lines.append(f"# J = {p['J']:.5g} rad (best feasible {p['J_best']:.5g}); "
                     f"{p['n_feasible']}/72 feasible, {p['n_near']} within {TOL:.0%}")
        for k, v in p["gains"].items():
            lines.append(f"{k} = {_fmt(float(v))}")
    return head + "\n".join(lines) + "\n" + tail


def section_text(name: str, picks: dict[str, dict], seconds: float, stamp: str,
                 vehicle_file: str, limits_from_s: float = 0.0, mode: str | None = None,
                 state: str = "estimate") -> str:
    """presets.toml with the ``[name.*]`` section (another airframe's) replaced or added."""
    old = PRESETS_FILE.read_text(encoding="utf-8")
    marker = f"# ---- {name}:"
    if marker in old:
        before, rest = old.split(marker, 1)
        after = rest.split("\n# ---- ", 1)
        old = before.rstrip() + ("\n\n# ---- " + after[1] if len(after) > 1 else "\n")
    body = presets_text(picks, seconds, stamp).split("# ---- tuned", 1)[1]
    body = body.split("\n# ---- ", 1)[0]           # our section only
    body = body.split("\n", 1)[1].replace("[tuned.", f"[{name}.")
    if mode:
        body = body.replace("# Fault-free nominal.toml only, first", "# nominal.toml + the "
                            "tuning fault, first").replace(
            f"# choice: most robust gains within {TOL:.0%} of the best cost.",
            "# choice: the lowest fault-aware J (ASMC: K_hat below K_max at the fault).")
    hover = nominal(vehicle_file).vehicle.hover_u
    body = body.replace(f"|u - hover| <= {PEAK_DEV:g}, TV after {TV_FROM_S:g} s <= {TV_CAP:g} /s",
                        f"|u - hover| <= {PEAK_DEV * hover / HOVER_PAPER:.4g}, TV after "
                        f"{TV_FROM_S:g} s <= {TV_CAP * hover / HOVER_PAPER:.4g} /s")
    lim = f" --limits-from-s {limits_from_s:g}" if limits_from_s else ""
    px4 = ""
    if mode in ("estimate", "truth"):
        lim += " --px4" + (" --state truth" if state == "truth" else "")
        px4 = (" Flown as quadftc run --px4 flies (px4sim): the file's sensor rate, rotor lag "
               f"and lag compensator, on the {'estimator' if state == 'estimate' else 'truth'}"
               f"; fault-aware J (motor {TUNING_FAULT['motor']} loses "
               f"{TUNING_FAULT['loss']:.0%} at {seconds / 2:g} s; mean of the pre- and "
               "post-fault RMSE), the lowest J chosen.")
    elif mode:
        lim += " --faults"
    head = (f"{marker} written by tools/tune.py on {stamp} (python tools/tune.py --seconds "
            f"{seconds:g} --vehicle {vehicle_file} --preset {name}{lim} --write). The same "
            "protocol as [tuned.*] with this vehicle; motor constraints as fractions of its "
            "hover command" + (f", judged from t = {limits_from_s:g} s (after the reaching "
                               "phase)." if limits_from_s else ".") + px4)
    return old.rstrip() + "\n\n" + head + "\n" + body


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=15.0, help="flight length (s)")
    ap.add_argument("--jobs", type=int, default=min(2, os.cpu_count() or 1))
    add_laws(ap)   # --law A[,B] as quadftc's (the old --laws still parses, hidden)
    ap.add_argument("--write", action="store_true", help="write [tuned.*] into presets.toml")
    ap.add_argument("--dump", default=None, help="write every grid point's numbers as JSON here")
    ap.add_argument("--vehicle", default=None, help="another vehicle file (default: the "
                    "nominal scenario's, the paper's)")
    ap.add_argument("--preset", default="tuned", help="the preset to write (with --vehicle: a "
                    "name of its own, e.g. tuned_sih)")
    ap.add_argument("--limits-from-s", type=float, default=LIMITS_FROM_S,
                    help="judge the motor constraints (at a limit, peak deviation) from this "
                         "time on (default 0: the whole flight; 2: after the reaching phase)")
    ap.add_argument("--px4", action="store_true",
                    help="fly as quadftc run --px4 does (quadftc_sitl.px4sim): the vehicle "
                         "file's sensor rate and rotor lag, the estimator; implies --faults")
    ap.add_argument("--state", choices=("estimate", "truth"), default="estimate",
                    help="--px4: what the law sees (default: the estimator)")
    ap.add_argument("--faults", action="store_true",
                    help="the fault-aware objective and grids (module docstring)")
    a = ap.parse_args(argv)
    mode = a.state if a.px4 else ("1khz" if a.faults else None)
    grids = FAULT_GRIDS if mode else GRIDS
    dt_law = DT
    if a.px4:
        if not a.vehicle:
            print("tune.py: --px4 needs --vehicle", file=sys.stderr)
            return 2
        from quadftc_sitl.vehicle_file import sensor_model
        v = nominal(a.vehicle)
        dt_law = 1.0 / sensor_model(v.vehicle).rate_hz(v.dt_s)
    if not 0.0 <= a.limits_from_s < a.seconds:
        print("tune.py: --limits-from-s must be in [0, --seconds)", file=sys.stderr)
        return 2
    if a.vehicle and a.preset in ("tuned", "paper"):
        print("tune.py: --vehicle needs a --preset name of its own", file=sys.stderr)
        return 2
    laws = laws_of(a, [x for x in LAWS if x in GRIDS])
    bad = [x for x in laws if x not in GRIDS]
    if bad:
        print(f"tune.py: no tuning grid for {', '.join(bad)} (grids: {', '.join(GRIDS)})",
              file=sys.stderr)
        return 2
    picks: dict[str, dict] = {}
    every: dict[str, list] = {}
    t_all = time.perf_counter()
    with ProcessPoolExecutor(max_workers=a.jobs) as ex:
        for law in laws:
            t0 = time.perf_counter()
            pts = points(law, grids, dt_law)
            res = list(ex.map(evaluate, [(law, g, a.seconds, a.vehicle, a.limits_from_s, mode)
                                         for g in pts]))
            p = choose(law, res, grids)
            every[law] = res
            picks[law] = p
            nf = sum(r["ok"] for r in res)
            print(f"{law:<11} {len(pts)} flights in {time.perf_counter() - t0:5.1f} s, "
                  f"{nf} feasible", flush=True)
            reasons: dict[str, int] = {}
            for r in res:
                if not r["ok"]:
                    for w in r["why"].split(", "):
                        reasons[w.split(" ")[0]] = reasons.get(w.split(" ")[0], 0) + 1
            if reasons:
                print("            refused: " + ", ".join(f"{k} x{v}" for k, v in
                                                          sorted(reasons.items())))
            if p is None:
                print("            no feasible point")
            else:
                tuned = {k: p["gains"][k] for n in grids[law][1]
                         for k in (n if isinstance(n, tuple) else (n,))}
                print(f"            pick {tuned}  J = {p['J']:.5g} (best {p['J_best']:.5g}), "
                      f"peak dev {p['peak']:.3g}, TV {p['tv']:.3g}/s"
                      + (f", J pre/post fault {p['J_pre']:.4g}/{p['J_post']:.4g}"
                         if "J_pre" in p else "")
                      + (f", K_hat at fault {max(p['k_hat_fault']):.3g} -> end "
                         f"{max(p['k_hat_end']):.3g} (K_max {p['gains']['K_max']:.3g})"
                         if "k_hat_fault" in p else ""), flush=True)
    if a.write and set(laws) != set(grids):
        print("tune.py: --write needs every law tuned in one run (no --law)", file=sys.stderr)
        return 2
    if a.dump:
        Path(a.dump).write_text(json.dumps(every, indent=1), encoding="utf-8")
    stamp = _dt.date.today().isoformat()
    text = (section_text(a.preset, picks, a.seconds, stamp, a.vehicle, a.limits_from_s,
                         mode, a.state)
            if a.vehicle
            else presets_text(picks, a.seconds, stamp))
    print(f"total {time.perf_counter() - t_all:.0f} s")
    if a.write:
        PRESETS_FILE.write_text(text, encoding="utf-8")
        print(f"wrote {PRESETS_FILE}")
    else:
        print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
