"""``quadftc feasibility``: for each airframe and motor, can a weak or dead motor be survived?

Prints, per vehicle file: the full-attitude bound on the loss of each motor (level, and at the
reference's largest tilt when a scenario is given), the relaxed-hover table over the opposite
motor's share at the loss asked (default 1: the motor gone), and the verdict with its reason.
The math is ``feasibility.py`` (pure); the derivation is docs/relaxed_hover.md.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from ..core.feasibility import SHARES, Limits, assess, judge, relaxed_hover

VEHICLE_DIR = Path(__file__).resolve().parents[2] / "vehicles"


def reference_cos_tilt(scenario, samples_hz: float = 100.0) -> float:
    """min over the flight of cos φ_d cos θ_d, clamped at 0.5 as the altitude loop clamps it
    (controllers/flight.py)."""
    n = max(2, int(scenario.duration_s * samples_hz) + 1)
    c = min(math.cos(x[0]) * math.cos(x[1])
            for x in (scenario.reference.at(t)[0] for t in np.linspace(0, scenario.duration_s, n)))
    return max(0.5, c)


def _table_rows(v, motor, severity, limits):
    rows = []
    for s in SHARES[::4]:
        e = judge(v, relaxed_hover(v, motor, severity, s), limits)
        if not e.exists:
            rows.append(f"    {s:5.2f}  {'-':>28}  {e.reason}")
            continue
        f = e.fractions(v)
        rows.append(f"    {s:5.2f}  {e.spin_rate_rad_s:6.1f} {math.degrees(e.spin_rate_rad_s):7.0f}"
                    f" {math.degrees(e.tilt_rad):6.1f} {100 * e.headroom:5.0f}   "
                    + " ".join(f"{100 * x:4.0f}" for x in f)
                    + ("   " + "; ".join(e.problems) if e.problems else "   ok"))
    return rows


def report(vehicles, severity: float, cos_tilt: float, limits: Limits, table: bool,
           out=sys.stdout) -> list[dict]:
    """Print the verdicts (and tables) for ``vehicles``; returns them as plain dicts."""
    found = []
    print(f"limits: gyro {math.degrees(limits.gyro_range_rad_s):.0f} deg/s, control "
          f"{limits.control_rate_hz:g} Hz (<= {limits.max_step_rad:.2f} rad/step), lag x spin "
          f"<= {limits.max_lag_rad:g} rad, axis tilt <= {math.degrees(limits.max_tilt_rad):.0f} "
          f"deg, headroom >= {100 * limits.min_headroom:.0f} %; loss {severity:g}; reference "
          f"cos(tilt) {cos_tilt:.4f}", file=out)
    for v in vehicles:
        tw = len(v.motors) * v.thrust_coefficient * v.u_max / (v.mass_kg * v.gravity_m_s2)
        print(f"\n{v.name}: T/W {tw:.2f}, Izz/Ixx {v.inertia_kg_m2[2] / v.inertia_kg_m2[0]:.2f}, "
              f"yaw damping {v.drag[5]:g} N m s/rad, rotor lag {1000 * v.rotor_time_constant_s:g}"
              f" ms", file=out)
        print("  motor  bound(level)  bound(ref tilt)  verdict", file=out)
        shown = set()
        for m in v.motors:
            a = assess(v, m.id, severity, cos_tilt, limits)
            print(f"  {m.id:5d}  {a.bound_level:12.3f}  {a.bound_tilt:15.3f}  {a.verdict}"
                  + (f" (opposite share {a.best.share:g})" if a.best and not a.full_attitude
                     else ""), file=out)
            b = a.best
            found.append(dict(
                vehicle=v.name, motor=m.id, severity=severity, bound_level=a.bound_level,
                bound_tilt=a.bound_tilt, full_attitude=a.full_attitude,
                survivable=a.survivable, verdict=a.verdict,
                relaxed_hover=None if b is None else dict(
                    share=b.share, u=list(b.u), omega_rad_s=list(b.omega_rad_s),
                    spin_rate_rad_s=b.spin_rate_rad_s, tilt_deg=math.degrees(b.tilt_rad),
                    headroom=b.headroom, problems=list(b.problems))))
            key = tuple(np.round(sorted(np.hypot(x.x_m - m.x_m, x.y_m - m.y_m)
                                        for x in v.motors), 6))
            if table and key not in shown:   # symmetric motors: one table each
                shown.add(key)
                print(f"  relaxed hover, motor {m.id} at loss {severity:g}, over the opposite "
                      "motor's share:", file=out)
                print("    share  spin rad/s deg/s  tilt  head%   u1%  u2%  u3%  u4%", file=out)
                for row in _table_rows(v, m.id, severity, limits):
                    print(row, file=out)
    return found


def register(sub) -> None:
    p = sub.add_parser(
        "feasibility", help="full-attitude bound and relaxed hover (spinning, yaw given up) "
                            "after a motor loss, per airframe and motor",
        description=__doc__.split("\n\n")[0] + " Derivation: docs/relaxed_hover.md.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("vehicles", nargs="*",
                   help="vehicle files (default: every vehicles/*.toml)")
    p.add_argument("--loss", type=float, default=1.0,
                   help="loss of effectiveness of the motor, 0..1 (1: the motor is gone)")
    # the airframes are this command's subject (positional, several), so the scenario, which
    # only sets the tilt the bound is judged at, is the one --scenario option (docs/cli.md)
    p.add_argument("--scenario", default=None, metavar="SCENARIO",
                   help="scenario file or name: the full-attitude bound at its reference's "
                        "largest tilt")
    p.add_argument("--gyro-dps", type=float, default=2000.0, help="gyro full scale, deg/s")
    p.add_argument("--control-hz", type=float, default=250.0, help="rate-loop frequency")
    p.add_argument("--min-headroom", type=float, default=Limits().min_headroom,
                   help="share of the command range the busiest motor must keep")
    p.add_argument("--max-tilt-deg", type=float, default=math.degrees(Limits().max_tilt_rad),
                   help="largest angle between spin axis and thrust axis")
    p.add_argument("--no-table", action="store_true", help="verdicts only")
    from ..cliargs import add_json
    add_json(p)
    p.set_defaults(func=main)


def main(args) -> int:
    from ..config import ConfigError
    from ..scenario import load_scenario, resolve_scenario
    from ..vehicle_file import load_vehicle
    if not 0.0 <= args.loss <= 1.0:
        raise ConfigError(f"--loss must be in [0, 1] (got {args.loss})")
    for name, val in (("--gyro-dps", args.gyro_dps), ("--control-hz", args.control_hz),
                      ("--max-tilt-deg", args.max_tilt_deg)):
        if not (math.isfinite(val) and val > 0):
            raise ConfigError(f"{name} must be a positive number (got {val})")
    if not 0.0 <= args.min_headroom < 1.0:
        raise ConfigError(f"--min-headroom must be in [0, 1) (got {args.min_headroom})")
    paths = args.vehicles or sorted(str(p) for p in VEHICLE_DIR.glob("*.toml"))
    vehicles = [load_vehicle(p) for p in paths]
    cos_tilt = 1.0
    if args.scenario:
        cos_tilt = reference_cos_tilt(load_scenario(resolve_scenario(args.scenario)))
    limits = Limits(gyro_range_rad_s=math.radians(args.gyro_dps),
                    control_rate_hz=args.control_hz, max_tilt_rad=math.radians(args.max_tilt_deg),
                    min_headroom=args.min_headroom)
    found = report(vehicles, args.loss, cos_tilt, limits, not args.no_table)
    if args.json:
        Path(args.json).write_text(json.dumps(found, indent=1))
    return 0
