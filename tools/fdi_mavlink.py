"""Complete loss of one rotor at hover, motors 1-4, flown three ways and judged alike: over
MAVLink (``quadftc run``, UDP lockstep), over PX4's simulator protocol (``quadftc run --px4``,
the autopilot on its estimator and the gyro), and in process (``fly_fdi``), each with the motor
FDI and the supervisor (issue 18; docs/results.md, "Motor loss").

    nice -n 10 python tools/fdi_mavlink.py [--after 6] [--motors 1 2 3 4] [--out DIR]
                                           [--json out.json] [--px4-alt-source truth|baro]

The scenario is ``motor_loss_hover`` (px4_sih_spin, rigid body, rotor lag 50 ms, onset 2 s),
its fault moved to each motor, flown ``--after`` s past the onset; NN-ANFTSMC ``paper``. The
MAVLink flights are judged from their recordings alone (``FlightLog.extra["fdi"]``, the rows'
FDI fields), the in-process ones from ``fly_fdi``'s arrays, by the same
``analysis.motor_loss.judge_motor_loss``. In process: with the gyro noise of the spin campaign
(0.0003 rad/s/√Hz at 1 kHz) and without (the UDP link carries the truth state, no noise).
``--px4-alt-source SRC``: only the ``--px4`` flights, the autopilot's altitude and climb rate
from SRC (its ``--alt-source``; default auto: the barometer's altitude, the GPS's climb rate).
``--px4-climb-source fused``: only the ``--px4`` flights, the climb rate from the accelerometer
corrected at each GPS fix (its ``--climb-source``).
"""
from __future__ import annotations

import argparse
import json
import re
import sys
import tempfile
import time
from pathlib import Path

from quadftc_sitl.analysis.fdi_flight import GYRO_SIGMA_RAD_S, fly_fdi
from quadftc_sitl.analysis.motor_loss import judge_log, judge_motor_loss
from quadftc_sitl.app.run import Flight, run_flights
from quadftc_sitl.scenario import load_scenario, resolve_scenario

LAW, PRESET = "nn_anftsmc", "paper"


def scenario_for(motor: int, after: float, tmp: Path) -> Path:
    """motor_loss_hover with its fault on ``motor``, ``after`` s flown past the onset."""
    src = resolve_scenario("motor_loss_hover")
    text = src.read_text()
    sc = load_scenario(src)
    onset = sc.faults.onsets()[0]
    vehicle = (src.parent / re.search(r'^vehicle = "(.*)"', text, re.M).group(1)).resolve()
    text = re.sub(r'^vehicle = ".*"', f'vehicle = "{vehicle.as_posix()}"', text, flags=re.M)
    text = re.sub(r"^duration_s = .*", f"duration_s = {onset + after!r}", text, flags=re.M)
    text = re.sub(r'^name = ".*"', f'name = "motor_loss_hover_m{motor}"', text, flags=re.M)
    text = re.sub(r"^motor = \d", f"motor = {motor}", text, flags=re.M)
    p = tmp / f"motor_loss_hover_m{motor}.toml"
    p.write_text(text)
    return p


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--after", type=float, default=6.0, help="seconds flown past the onset")
    ap.add_argument("--motors", type=int, nargs="+", default=[1, 2, 3, 4])
    ap.add_argument("--out", default=None, help="where the MCAPs go (default: a temporary dir)")
    ap.add_argument("--json", default=None)
    ap.add_argument("--px4-alt-source", default=None, choices=("baro", "gps", "truth"))
    ap.add_argument("--px4-climb-source", default=None, choices=("fused",))
    a = ap.parse_args(argv)
    ways = (("udp", None), ("px4", "estimate"))
    only_px4 = a.px4_alt_source or a.px4_climb_source
    if only_px4:
        flags = (("--alt-source", a.px4_alt_source), ("--climb-source", a.px4_climb_source))
        Flight.controller_args = tuple(x for f, v in flags if v for x in (f, v))
        ways = (("px4, " + " ".join(Flight.controller_args), "estimate"),)
    rows = []
    with tempfile.TemporaryDirectory() as td:
        tmp = Path(td)
        out = Path(a.out) if a.out else tmp / "flights"
        for motor in a.motors:
            path = scenario_for(motor, a.after, tmp)
            sc = load_scenario(path)
            onset, z_ref = sc.faults.onsets()[0], sc.reference.altitude_m
            for how, px4 in ways:
                t0 = time.time()
                r = run_flights(str(path), [LAW], PRESET, out=str(out / how), gcs="none",
                                quiet=True, progress=False, report=False, px4=px4,
                                fdi="supervise")
                row = judge_log(r["logs"][LAW], z_ref)
                rows.append(dict(how=how, wall_s=round(time.time() - t0, 1),
                                 mcap=r["results"][LAW]["mcap"], **row))   # row: its motor
                print(json.dumps(rows[-1]), flush=True)
            for how, noise in (("in process, gyro noise", GYRO_SIGMA_RAD_S),
                               ("in process, no noise", 0.0)) if not only_px4 else ():
                t0 = time.time()
                f = fly_fdi(sc, LAW, PRESET, gyro_noise_rad_s=noise, seed=motor, supervise=True)
                row = judge_motor_loss(f.flown(), onset, z_ref, complete=f.steps == sc.steps,
                                       onsets=sc.faults.onsets())
                rows.append(dict(how=how, motor=motor, wall_s=round(time.time() - t0, 1),
                                 **row))
                print(json.dumps(rows[-1]), flush=True)
    print("\n| flown | motor | detection delay | isolated | altitude lost | spin at end | "
          "kept |\n|---|---|---|---|---|---|---|")
    for r in sorted(rows, key=lambda r: (r["how"], r["motor"])):
        d = "-" if r["detect_s"] is None else f"{r['detect_s'] * 1e3:.0f} ms"
        print(f"| {r['how']} | {r['motor']} | {d} | {r['isolated'] == r['motor']} | "
              f"{r['altitude_lost_m']:.2f} m | {r['spin_end_rad_s']:.1f} rad/s | "
              f"{'yes' if r['kept'] else 'no (' + str(r['lost_because']) + ')'} |")
    if a.json:
        Path(a.json).write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
