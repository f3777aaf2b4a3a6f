"""Complete loss of one rotor at hover with the FDI and the degraded-mode supervisor: a small
campaign over motor, onset time, initial attitude and disturbance (issue 18, "Done when" 1).

    python tools/spin_campaign.py [--scenario motor_loss_hover] [--law nn_anftsmc]
                                  [--preset paper] [--after 6] [--onsets 1.0 1.7]
                                  [--motors 1 2 3 4] [--vehicle FILE] [--lag-lead-ratio A]
                                  [--json out.json]

Each flight: the scenario's vehicle at hover, gyro noise 0.0003 rad/s/√Hz at 1 kHz on what the
controller and the FDI see, the fault at the onset, flown ``--after`` s past it. Criteria over
the last 2 s: thrust axis within 30° of vertical, altitude within 1 m of the reference, spin
rate under the gyro range, everything finite. Columns: detection delay, isolation, altitude
lost (height at onset - lowest height after it), the spin rate at the end. In process, one
flight after another (the campaign/ pool is not used here); it prints as it goes.
"""
from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import sys
import time

import numpy as np

from quadftc_sitl.analysis.fdi_flight import GYRO_SIGMA_RAD_S, fly_fdi
from quadftc_sitl.analysis.motor_loss import judge_motor_loss
from quadftc_sitl.core.faults import Disturbance, FaultEvent, FaultSchedule
from quadftc_sitl.scenario import load_scenario, resolve_scenario

DISTURBANCES = {"none": Disturbance(),
                "d0.5+sin1": Disturbance(offset_rad_s2=(0.5, -0.5, 0.2),
                                         amplitude_rad_s2=(1.0, 1.0, 0.5), frequency_hz=1.3)}


def judge(f, scenario, onset, after):
    """analysis/motor_loss.py's row and verdict (the summary's, in outcome.py's terms: the
    ``quadftc report`` of a recorded flight judges alike), and the columns of this campaign:
    the lowest point below the reference, the height at the onset, the largest tilt."""
    truncated = f.steps < scenario.steps
    f = f.flown()
    n = f.steps
    z_ref = scenario.reference.altitude_m
    k0 = int(round(onset / scenario.dt_s))
    z0 = f.altitude[k0]
    phi, th = f.attitude[:, 0], f.attitude[:, 1]
    tilt = np.degrees(np.arccos(np.clip(np.cos(phi) * np.cos(th), -1, 1)))
    row = judge_motor_loss(f, onset, z_ref, complete=not truncated)
    row.update(below_reference_max_m=round(float(z_ref - f.altitude[k0:n].min()), 3),
               height_at_onset_m=round(float(z0), 3),
               tilt_max_deg=round(float(tilt[k0:].max()), 1))
    row["reason"] = row.pop("lost_because")
    return row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenario", default="motor_loss_hover")
    ap.add_argument("--law", default="nn_anftsmc")
    ap.add_argument("--preset", default="paper")
    ap.add_argument("--after", type=float, default=6.0, help="seconds flown past the onset")
    ap.add_argument("--onsets", type=float, nargs="+", default=[1.0, 1.7])
    ap.add_argument("--motors", type=int, nargs="+", default=[1, 2, 3, 4])
    ap.add_argument("--vehicle", default=None,
                    help="fly this vehicle file instead of the scenario's, on the rigid body")
    ap.add_argument("--lag-lead-ratio", type=float, default=None,
                    help="override the vehicle file's [rotor] lag_lead_ratio (1 = compensator "
                         "off)")
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    base = load_scenario(resolve_scenario(a.scenario))
    if a.vehicle:
        from quadftc_sitl.vehicle_file import load_vehicle
        base = dataclasses.replace(base, vehicle=dataclasses.replace(load_vehicle(a.vehicle),
                                                                     plant_model="rigid_body"))
    if a.lag_lead_ratio is not None:
        base = dataclasses.replace(base, vehicle=dataclasses.replace(
            base.vehicle, lag_lead_ratio=a.lag_lead_ratio))
    rows = []
    t0 = time.time()
    cases = list(itertools.product(a.motors, a.onsets, ((0, 0, 0), (0.1, -0.08, 0.0)),
                                   DISTURBANCES))
    for i, (motor, onset, att0, dname) in enumerate(cases):
        sc = dataclasses.replace(base, duration_s=onset + a.after,
                                 faults=FaultSchedule((FaultEvent(onset, motor, 1.0),)),
                                 initial_attitude_rad=att0, disturbance=DISTURBANCES[dname])
        f = fly_fdi(sc, a.law, a.preset, gyro_noise_rad_s=GYRO_SIGMA_RAD_S, seed=i, supervise=True)
        row = dict(motor=motor, onset_s=onset, attitude0=list(att0), disturbance=dname,
                   **judge(f, sc, onset, a.after))
        rows.append(row)
        print(json.dumps(row), flush=True)
    kept = sum(r["kept"] for r in rows)
    lost = [r["altitude_lost_m"] for r in rows]
    below = [r["below_reference_max_m"] for r in rows]
    det = [r["detect_s"] for r in rows if r["detect_s"] is not None]
    iso = sum(r["isolated"] == r["motor"] for r in rows)
    print(f"\n{kept}/{len(rows)} kept; isolation {iso}/{len(rows)}; detection "
          f"{min(det):.3f}-{max(det):.3f} s; altitude lost median {np.median(lost):.2f} m, "
          f"max {max(lost):.2f} m (below the reference: median {np.median(below):.2f}, max "
          f"{max(below):.2f} m); thrust-axis tilt max {max(r['tilt_max_deg'] for r in rows):.0f} "
          f"deg; wall {time.time() - t0:.0f} s", flush=True)
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(rows, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
