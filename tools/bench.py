#!/usr/bin/env python3
"""quadftc-sitl benchmark: every figure beside a baseline measured in the same run.

    python tools/bench.py            # full run (a few minutes at most), prints the table
    python tools/bench.py --json OUT # the same figures, machine-readable
    python tools/bench.py --quick    # tiny configuration (the test suite runs this)

Shared machines are noisy: compare ratios within one run, not absolute times across runs.

Figures:
 1. raw UDP round trip, two Python processes bouncing a 60-byte datagram on 127.0.0.1
 2. lockstep SITL at 1 kHz over UDP with MCAP recording (steps/s, real-time factor, ratio to 1)
 3. the same without recording (the cost of recording is 1 - (2)/(3))
 4. in-process simulation (flight core, no network): steps/s and real-time factor
 5. controller step per law: median and 99th percentile µs
 6. MCAP: frames/s written and read back; report from a log, seconds per flight-minute
 7. peak RSS of each process in (2); and a long flight vs a short one (memory stays flat)
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from quadftc_sitl.scenario import load_scenario  # noqa: E402

SCENARIO = ROOT / "scenarios" / "scenario2.toml"
PAYLOAD = bytes(60)

_ECHO = r"""
import socket, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", 0))
print(s.getsockname()[1], flush=True)
while True:
    data, addr = s.recvfrom(2048)
    if data == b"stop":
        break
    s.sendto(data, addr)
"""


def raw_udp_round_trip(seconds: float) -> dict:
    """Figure 1: the floor under any two-process lockstep loop in Python."""
    echo = subprocess.Popen([sys.executable, "-c", _ECHO], stdout=subprocess.PIPE, text=True)
    try:
        port = int(echo.stdout.readline())
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.settimeout(2.0)
        dst = ("127.0.0.1", port)
        for _ in range(200):  # warm up
            s.sendto(PAYLOAD, dst)
            s.recvfrom(2048)
        n, t0 = 0, time.perf_counter()
        deadline = t0 + seconds
        while True:
            for _ in range(500):
                s.sendto(PAYLOAD, dst)
                s.recvfrom(2048)
            n += 500
            if time.perf_counter() >= deadline:
                break
        el = time.perf_counter() - t0
        s.sendto(b"stop", dst)
    finally:
        echo.wait(timeout=5)
    return {"round_trips_per_s": n / el, "us_per_round_trip": el / n * 1e6}


def in_process(seconds_sim: float, law: str = "nn_anftsmc") -> dict:
    """Figure 4: the flight core alone."""
    from quadftc_sitl.core.sim import simulate
    sc = load_scenario(SCENARIO)
    steps = int(seconds_sim / sc.dt_s)
    t0 = time.perf_counter()
    simulate(sc, law, steps=steps)
    el = time.perf_counter() - t0
    return {"law": law, "sim_s": steps * sc.dt_s, "wall_s": el, "steps_per_s": steps / el,
            "real_time_factor": steps * sc.dt_s / el}


def controller_steps(n: int) -> dict:
    """Figure 5: one controller step (law + altitude hold + mixer) per law, on real states."""
    from quadftc_sitl.controllers import LAWS
    from quadftc_sitl.core.sim import build_controller, build_plant
    from quadftc_sitl.core.wire import decode_state, encode_state
    sc = load_scenario(SCENARIO)
    # realistic observations: a short closed-loop flight's states
    fc0, plant = build_controller(sc, "smc"), build_plant(sc)
    obs = []
    for _ in range(n):
        o = decode_state(encode_state(plant.time_usec, plant.state))
        obs.append(o)
        plant.step(fc0.update(o))
    out = {}
    clock = time.perf_counter_ns
    for law in LAWS:
        fc = build_controller(sc, law)
        ts = []
        for o in obs:
            t0 = clock()
            fc.update(o)
            ts.append(clock() - t0)
        ts.sort()
        out[law] = {"median_us": ts[len(ts) // 2] / 1e3, "p99_us": ts[int(len(ts) * 0.99)] / 1e3}
    return out


def mcap_figures(n: int) -> dict:
    """Figure 6 (first half): recorder throughput, written and read back."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink.dialects.v20 import common as m
    from quadftc_sitl.recording.logtools import iter_frames
    from quadftc_sitl.recording.recorder import FlightRecorder
    mav = m.MAVLink(None, srcSystem=1, srcComponent=1)
    frames = []
    for i in range(n):
        if i % 2:
            msg = m.MAVLink_hil_actuator_controls_message(i, [0.4] * 16, 0, 1)
        else:
            msg = m.MAVLink_hil_state_quaternion_message(i, [1, 0, 0, 0], 0.1, 0.2, 0.3, 1, 2,
                                                         3, 1, 2, 3, 0, 0, 1, 2, 3)
        frames.append(bytes(msg.pack(mav)))
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "bench.mcap"
        rec = FlightRecorder(path)
        t0 = time.perf_counter()
        for i, f in enumerate(frames):
            rec.frame("sim", "tx", f, i * 1_000_000)
        rec.close()
        w = time.perf_counter() - t0
        t0 = time.perf_counter()
        k = sum(1 for _ in iter_frames(path))
        r = time.perf_counter() - t0
        size = path.stat().st_size
    return {"frames": n, "write_frames_per_s": n / w, "read_frames_per_s": k / r,
            "bytes_per_frame": size / n}


def machine() -> dict:
    return {"python": platform.python_version(), "machine": platform.machine(),
            "cpus": os.cpu_count(), "system": platform.platform()}


def table(res: dict) -> str:
    lines = [f"quadftc-sitl benchmark  ({res['machine']['system']}, {res['machine']['cpus']} "
             f"cpus, Python {res['machine']['python']})", ""]
    raw = res["raw_udp"]
    lines.append(f"1 raw UDP round trip        {raw['round_trips_per_s']:10.0f} rt/s   "
                 f"({raw['us_per_round_trip']:.1f} µs)   baseline")
    for key, label in (("lockstep_recorded", "2 lockstep SITL + MCAP   "),
                       ("lockstep_unrecorded", "3 lockstep SITL, no MCAP "),):
        if key in res:
            x = res[key]
            lines.append(f"{label}   {x['steps_per_s']:10.0f} steps/s  RTF {x['real_time_factor']:6.1f}x"
                         f"   {x['steps_per_s'] / raw['round_trips_per_s']:.2f} of (1)")
    if "lockstep_recorded" in res and "lockstep_unrecorded" in res:
        cost = 1 - res["lockstep_recorded"]["steps_per_s"] / res["lockstep_unrecorded"]["steps_per_s"]
        lines.append(f"  recording cost            {cost * 100:9.1f} %  of loop speed (target <= 15 %)")
    ip = res["in_process"]
    lines.append(f"4 in-process simulation     {ip['steps_per_s']:10.0f} steps/s  RTF "
                 f"{ip['real_time_factor']:6.1f}x   ({ip['law']}, target >= 50x)")
    lines.append("5 controller step           median    p99   (µs; NN-ANFTSMC target < 20)")
    for law, v in res["controller"].items():
        lines.append(f"    {law:<22}  {v['median_us']:7.1f} {v['p99_us']:7.1f}")
    mc = res["mcap"]
    lines.append(f"6 MCAP write                {mc['write_frames_per_s']:10.0f} frames/s   "
                 f"read {mc['read_frames_per_s']:.0f} frames/s   {mc['bytes_per_frame']:.1f} B/frame")
    if "report" in res:
        lines.append(f"  report from a log         {res['report']['s_per_flight_minute']:10.2f} "
                     f"s per flight-minute")
    if "memory" in res:
        for k, v in res["memory"].items():
            lines.append(f"7 peak RSS {k:<18} {v:10.1f} MiB")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", metavar="OUT", help="also write the figures as JSON")
    ap.add_argument("--quick", action="store_true", help="tiny configuration (for the tests)")
    a = ap.parse_args(argv)
    q = a.quick
    res = {"machine": machine(), "quick": q}
    steps = []

    def stage(name, fn, *args):
        t0 = time.perf_counter()
        print(f"[bench] {name} ...", file=sys.stderr, flush=True)
        res[name] = fn(*args)
        steps.append((name, time.perf_counter() - t0))

    stage("raw_udp", raw_udp_round_trip, 0.3 if q else 3.0)
    stage("in_process", in_process, 0.5 if q else 20.0)
    stage("controller", controller_steps, 300 if q else 20000)
    stage("mcap", mcap_figures, 500 if q else 50000)
    try:
        from sitl_bench import sitl_figures  # noqa: F401  (filled in once the bridge lands)
    except ImportError:
        pass
    print(table(res))
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
