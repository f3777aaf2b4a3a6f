#!/usr/bin/env python3
"""Fly a scenario with the PX4-mode pair over TCP (``quadftc vehicle --px4`` +
``quadftc controller --px4``) for each law and print post-fault attitude RMSE.

The faults are landed on their step as ``quadftc run`` lands them (pause at the step, inject,
continue: ``app.run.pause_points`` and the ground-station script). The attitude is sampled from
the vehicle's ATTITUDE telemetry, asked at 1 kHz of wall time (``time_boot_ms`` = simulated
ms; in lockstep the simulation runs faster than that, so a sample every few simulated ms): the
RMSE printed is that of these samples against the scenario's reference, over every sample from
the first fault onset to the end (all post-fault windows together), in mrad, roll / pitch / yaw.
Not a recorded flight: for the exact per-step figures of the UDP link use ``quadftc run``.

Usage: python tools/px4_compare.py [SCENARIO] [--law smc,...] [--state estimate|truth]
"""
from __future__ import annotations

import argparse
import math
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from pymavlink import mavutil  # noqa: E402

from quadftc_sitl.cliargs import add_laws, laws_of  # noqa: E402
from quadftc_sitl.core.laws import BUILTIN_TITLES  # noqa: E402
from quadftc_sitl.link.driver import GroundScript  # noqa: E402
from quadftc_sitl.app.run import pause_points  # noqa: E402
from quadftc_sitl.scenario import load_scenario, resolve_scenario  # noqa: E402

CLI = [sys.executable, "-m", "quadftc_sitl.cli"]
M = mavutil.mavlink


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def fly(scenario_path: str, law: str, state: str) -> dict:
    sc = load_scenario(scenario_path)
    gport = _free_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{gport}", source_system=255,
                                     source_component=191)
    v = subprocess.Popen([*CLI, "vehicle", "--px4", "tcpin:127.0.0.1:0", "--scenario",
                          scenario_path, "--start-paused", "--gcs", f"udpout:127.0.0.1:{gport}",
                          "--cmd", "udpin:127.0.0.1:0", "--quiet"], stdout=subprocess.PIPE,
                         text=True)
    urls = dict(kv.split("=", 1) for kv in v.stdout.readline().split()[1:])
    c = subprocess.Popen([*CLI, "controller", "--law", law, "--px4",
                          urls["sim"].replace("tcpin:", "tcp:"), "--scenario", scenario_path,
                          "--state", state, "--quiet"], stdout=subprocess.DEVNULL)
    d = GroundScript(urls["cmd"].replace("udpin:", "udpout:"))
    samples = {}
    t0 = time.monotonic()
    try:
        d.wait_heartbeat(20)
        gcs.wait_heartbeat(timeout=10)   # udpin: it answers where the vehicle sends from
        gcs.mav.command_long_send(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                  M.MAVLINK_MSG_ID_ATTITUDE, 1000, 0, 0, 0, 0, 0)

        def listen():
            while (m := gcs.recv_match(type="ATTITUDE", blocking=False)) is not None:
                samples[m.time_boot_ms] = (m.roll, -m.pitch, -m.yaw)   # paper frame
        current = 0
        for step, events in pause_points(sc, sc.steps):
            if step != current:
                d.param_set("SIM_PAUSE_AT", step * sc.dt_s)
                d.command(M.MAV_CMD_DO_PAUSE_CONTINUE, (1,))
                while d.paused_step != step:
                    d.pump(0.02)
                    listen()
                current = step
            for ev in events:
                d.inject(ev)
        listen()
    finally:
        d.close()
        for p in (v, c):
            p.terminate()
        for p in (v, c):
            p.wait(timeout=10)
        gcs.close()
    wall = time.monotonic() - t0
    onset = sc.faults.onsets()[0] if sc.faults.onsets() else 0.0
    ts = np.array(sorted(k for k in samples if k * 1e-3 >= onset))
    att = np.array([samples[k] for k in ts])
    ref = np.array([sc.reference.at(k * 1e-3)[0] for k in ts])
    err = (att - ref + math.pi) % (2 * math.pi) - math.pi
    rmse = np.sqrt(np.mean(err ** 2, axis=0)) * 1000
    return {"law": law, "state": state, "samples": len(ts), "rmse_mrad": rmse.tolist(),
            "max_mrad": (np.abs(err).max(axis=0) * 1000).tolist(), "wall_s": wall}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenario", nargs="?", default="scenario2")
    add_laws(ap)   # --law A[,B] as quadftc's (the old --laws still parses, hidden)
    ap.add_argument("--state", default="estimate", choices=("estimate", "truth"))
    a = ap.parse_args()
    path = str(resolve_scenario(a.scenario))
    for law in laws_of(a, BUILTIN_TITLES):
        r = fly(path, law, a.state)
        rm, mx = r["rmse_mrad"], r["max_mrad"]
        lost = max(mx) > 500
        print(f"{law:11s} {a.state:8s} RMSE {rm[0]:7.2f} / {rm[1]:7.2f} / {rm[2]:7.2f} mrad"
              f"  max {max(mx):8.1f} mrad{'  LOST' if lost else ''}  ({r['samples']} samples,"
              f" {r['wall_s']:.0f} s wall)", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
