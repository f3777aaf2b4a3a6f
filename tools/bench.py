#!/usr/bin/env python3
"""quadftc-sitl benchmark: every figure beside a baseline measured in the same run.

    python tools/bench.py            # full run (about five minutes), prints the table
    python tools/bench.py --json OUT # the same figures, machine-readable
    python tools/bench.py --quick    # tiny configuration (the test suite runs this)

Shared machines are noisy: compare ratios within one run, not absolute times across runs.

Figures:
 1. raw UDP round trip, two Python processes bouncing a 60-byte datagram on 127.0.0.1, both
    blocking in recvfrom, and both busy-polling (select with timeout 0, as the lockstep loop's
    --spin-us does): the floor under any two-process lockstep loop in Python. The loop spins,
    so the spinning round trip is the fair baseline for (2) and (3).
 2. lockstep SITL at 1 kHz over UDP with MCAP recording: the real ``quadftc run`` machinery
    (``app.run.Flight``: vehicle and controller processes, the driver landing the faults, the
    recorder) flying scenario2 (100 s) with NN-ANFTSMC; steps/s, real-time factor, ratio to (1)
 3. the same with recording off (``--record off``); the cost of recording is 1 - (2)/(3).
    Beside them, short flights with one thing changed back, in the same run: pymavlink's codec
    on the sim link, both ends of the sim link recorded (``--record full``), no busy-poll
 4. in-process simulation (``sim.simulate``, no network, one core): steps/s and real-time factor
 5. controller step per law (law + altitude hold + mixer) on real states: median and p99 µs,
    through the Python shell the SITL controller process calls (``FlightController.update``)
    and compiled alone (the law's step called from a compiled loop, median over batches of 100);
    the plant step likewise (``Plant.step`` and the compiled ``plant_step``)
 8. compiling: a cold cache (first run, everything, NUMBA_CACHE_DIR in a temp dir) and the start
    of a process with a warm cache (import + build controller and plant) vs today's start

"Today" beside 2-5 and 8: the pre-change source (``--baseline``, default 74c2d2f, the last
commit with the pure-Python core) extracted with ``git archive`` into a temp dir and measured in
subprocesses of this same run; the new source under NUMBA_DISABLE_JIT=1 (the same functions as
plain Python) beside 4 and 5 too.
 6. MCAP: frames/s written and read back; the recorder's frame path old vs new
    (``recording.bench.compare``); a report from the MCAP of (2) (``recording.load_flight`` +
    ``analysis.compare.report``, no figures): seconds per flight-minute
 7. peak RSS of each process of (2): vehicle and controller (``ru_maxrss`` at exit, in their
    stats), the run process while flying and recording, and separately while building the
    FlightLog and report afterwards (VmHWM reset with /proc/self/clear_refs); and memory
    flatness: a 1-minute flight vs a long one (as long as fits the budget, up to 10 min),
    recording on, each process within 10 %
 9. real-time mode (``--realtime``, speed 1): the pace the vehicle keeps by the wall clock over
    a flight, simulated seconds per wall second from its own HIL_STATE_QUATERNION frames in
    the MCAP (log_time = simulated, publish_time = wall), beside 1.0 (the wall clock itself);
    the share of steps flown on an older command (late) and the overruns the vehicle counted.
    (The test suite checks the schedule's guarantees, not this figure: it depends on load.)
10. Foxglove: the well-known channels (recorded by default) against the same flight without
    them, and ``--live`` with one WebSocket client subscribed against no live server
    (``foxglove_figures``: pairs of 10 s flights, alternated, best of each); beside each, the
    recorder's CPU per step (the collector threads' ``thread_time``)
11. fault campaigns (``quadftc_sitl.campaign.bench``): flights per minute of the envelope
    campaign's 100 s flights on the local process pool and on a Dask cluster of as many
    single-threaded workers on 127.0.0.1, the same flights (Dask >= 0.9 of local); the
    overhead of one chunk on each engine (an empty chunk's round trip) against a 3 s chunk;
    each worker's memory after its third and last chunk; database bytes per row
12. the PX4 link's per-frame sensor path and the autopilot's filter update: one HIL_SENSOR frame
    (specific force + IMU/mag/baro, a HIL_GPS fix every 100th) and one complementary-filter
    update, through the shells the PX4 link and autopilot call, median and p99 µs; beside the
    plain-Python sensor model and filter of ``--sensors-baseline`` (default 2e4f7aa, the last
    commit before they were compiled), measured in a subprocess of the same run.
13. the rigid-body plant (``[plant] model = "rigid_body"``, core/rigid_body.py) beside Eq. 8's
    in the same run, on the paper vehicle (scenario2): the compiled plant step of each
    (``plant_step`` from a compiled loop, batches of 100, the two alternated, median), target
    rigid <= 2x Eq. 8's; ``Plant.step`` through the shell; and whole in-process flights of
    scenario2 (100 s, NN-ANFTSMC) on each plant, target >= 500x real time on the rigid body;
    beside them the same flight on PX4's SIH and Gazebo's Iris files as published (rigid body,
    rotor lag, the lag compensator; presets tuned_sih / tuned_iris; the law on the truth at
    1 kHz), same target.
"""
from __future__ import annotations

import argparse
import io
import json
import math
import os
import platform
import re
import select
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if "QUADFTC_BENCH_SOURCE" not in os.environ:   # set: measure that source tree (PYTHONPATH)
    sys.path.insert(0, str(ROOT))

from quadftc_sitl.scenario import load_scenario  # noqa: E402

SCENARIO = ROOT / "scenarios" / "scenario2.toml"
LAW = "nn_anftsmc"
PAYLOAD = bytes(60)
BUDGET_S = 330.0          # the whole run stays under six minutes
BASELINE = "74c2d2f"      # the last commit with the pure-Python flight core
SENSORS_BASELINE = "2e4f7aa"   # the last commit with the plain-Python sensor model and filter

_ECHO = r"""
import select, socket, sys
spin = sys.argv[1] == "spin"
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", 0))
s.setblocking(not spin)
print(s.getsockname()[1], flush=True)
while True:
    if spin:
        while not select.select([s], [], [], 0)[0]:
            pass
    data, addr = s.recvfrom(2048)
    if data == b"stop":
        break
    s.sendto(data, addr)
"""


def raw_udp_round_trip(seconds: float, spin: bool = False) -> dict:
    """Figure 1: the floor under any two-process lockstep loop in Python."""
    echo = subprocess.Popen([sys.executable, "-c", _ECHO, "spin" if spin else "block"],
                            stdout=subprocess.PIPE, text=True)
    try:
        port = int(echo.stdout.readline())
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.settimeout(None if spin else 2.0)
        s.setblocking(not spin)
        dst = ("127.0.0.1", port)
        sel = select.select

        def one():
            s.sendto(PAYLOAD, dst)
            if spin:
                while not sel([s], [], [], 0)[0]:
                    pass
            s.recvfrom(2048)

        for _ in range(200):  # warm up
            one()
        n, t0 = 0, time.perf_counter()
        deadline = t0 + seconds
        while True:
            for _ in range(500):
                one()
            n += 500
            if time.perf_counter() >= deadline:
                break
        el = time.perf_counter() - t0
        s.sendto(b"stop", dst)
    finally:
        echo.wait(timeout=5)
    return {"mode": "spin" if spin else "blocking", "round_trips_per_s": n / el,
            "us_per_round_trip": el / n * 1e6}


def in_process(seconds_sim: float, law: str = LAW) -> dict:
    """Figure 4: the flight core alone."""
    try:
        from quadftc_sitl.sim import simulate
    except ImportError:   # the baseline source (pure-Python core)
        from quadftc_sitl.core.sim import simulate
    sc = load_scenario(SCENARIO)
    steps = int(seconds_sim / sc.dt_s)
    simulate(sc, law, steps=10)   # compile or load from the cache first: figure 8 counts that
    t0 = time.perf_counter()
    simulate(sc, law, steps=steps)
    el = time.perf_counter() - t0
    return {"law": law, "sim_s": steps * sc.dt_s, "wall_s": el, "steps_per_s": steps / el,
            "real_time_factor": steps * sc.dt_s / el}


def controller_steps(n: int) -> dict:
    """Figure 5: one controller step (law + altitude hold + mixer) per law, on real states."""
    from quadftc_sitl.controllers import LAWS
    try:
        from quadftc_sitl.sim import build_controller, build_plant
    except ImportError:   # the baseline source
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
    # the plant step through its shell (what the SITL vehicle process calls)
    ts = []
    u = (plant.vehicle.hover_u,) * 4
    for _ in range(n):
        t0 = clock()
        plant.step(u)
        ts.append(clock() - t0)
    ts.sort()
    out["plant"] = {"median_us": ts[len(ts) // 2] / 1e3, "p99_us": ts[int(len(ts) * 0.99)] / 1e3}
    return out


def compiled_steps(n: int, batch: int = 100) -> dict:
    """Figure 5, compiled alone: each law's compiled step and the plant's, called from a
    compiled loop over ``batch`` steps (no Python between steps); median and p99 over batches of
    the mean per step."""
    import numpy as np
    from numba import njit

    from quadftc_sitl.controllers import LAWS
    from quadftc_sitl.core.plant import plant_step
    from quadftc_sitl.sim import build_controller, build_plant, controller_step, \
        vehicle_observation, vehicle_step

    @njit
    def law_batch(step, g, model, dt, lim, st, obs, ref, tau, k0, k1):
        for k in range(k0, k1):
            step(g, model, dt, lim, st, obs[k], ref[k], tau)

    @njit
    def plant_batch(c, a, k0, k1):
        for k in range(k0, k1):
            plant_step(c, a, k)

    sc = load_scenario(SCENARIO)
    fc0, plant = build_controller(sc, "smc"), build_plant(sc)
    obs, ref = np.empty((n, 9)), np.empty((n, 9))
    from quadftc_sitl.core.reference_jit import reference_into
    for k in range(n):
        controls = controller_step(fc0, vehicle_observation(plant))[1]
        obs[k] = fc0.obs
        reference_into(fc0.ref_offsets, fc0.ref_sines, obs[k, 0], ref[k])
        vehicle_step(plant, controls)
    clock = time.perf_counter_ns

    def batches(call):
        call(0, batch)   # compile
        ts = []
        for k0 in range(0, n - batch + 1, batch):
            t0 = clock()
            call(k0, k0 + batch)
            ts.append((clock() - t0) / batch)
        ts.sort()
        return {"median_us": ts[len(ts) // 2] / 1e3, "p99_us": ts[int(len(ts) * 0.99)] / 1e3,
                "batch": batch}

    out = {}
    for law in LAWS:
        lw = build_controller(sc, law).law
        tau = np.zeros(3)
        out[law] = batches(lambda k0, k1: law_batch(type(lw).step, lw.g, lw.model, lw.dt,
                                                     lw.torque_limit, lw.state, obs, ref, tau,
                                                     k0, k1))
    p = build_plant(sc)
    out["plant"] = batches(lambda k0, k1: plant_batch(p.const, p.arrays, k0, k1))
    return out


def rigid_body_figures(n: int, seconds_sim: float, rounds: int = 5,
                       batch: int = 100) -> dict:
    """Figure 13: the rigid-body plant's step and whole flights beside Eq. 8's, alternated."""
    from dataclasses import replace

    import numpy as np
    from numba import njit

    from quadftc_sitl.core.plant import plant_step
    from quadftc_sitl.sim import build_plant, simulate
    from quadftc_sitl.vehicle_file import load_vehicle

    @njit
    def plant_batch(c, a, k0, k1):
        for k in range(k0, k1):
            plant_step(c, a, k)

    sc = load_scenario(SCENARIO)
    models = {"paper": sc, "rigid_body": replace(sc, vehicle=replace(
        sc.vehicle, plant_model="rigid_body"))}
    clock = time.perf_counter_ns
    plants = {}
    for name, s in models.items():
        p = build_plant(s)
        rng = np.random.default_rng(0)     # commands around hover, as a flight gives
        p.arrays.last_u[:] = p.vehicle.hover_u * (1 + 0.05 * rng.standard_normal(4))
        plant_batch(p.const, p.arrays, 0, batch)   # compile
        plants[name] = p
    ts = {k: [] for k in models}
    shell = {k: [] for k in models}
    for _ in range(rounds):
        for name, p in plants.items():
            for k0 in range(0, n - batch + 1, batch):
                t0 = clock()
                plant_batch(p.const, p.arrays, k0, k0 + batch)
                ts[name].append((clock() - t0) / batch)
            u = p.last_u
            for _ in range(n // rounds):
                t0 = clock()
                p.step(u)
                shell[name].append(clock() - t0)
    out = {"compiled": {}, "shell": {}, "flight": {}}
    for name in models:
        a, b = sorted(ts[name]), sorted(shell[name])
        out["compiled"][name] = {"median_us": a[len(a) // 2] / 1e3,
                                 "p99_us": a[int(len(a) * 0.99)] / 1e3}
        out["shell"][name] = {"median_us": b[len(b) // 2] / 1e3,
                              "p99_us": b[int(len(b) * 0.99)] / 1e3}
    # whole flights: the paper vehicle on each plant, and the PX4 airframes as published
    # (rigid body, their rotor lag and the lag compensator, Iris's rotor-speed command map) on
    # their presets; the law on the truth at 1 kHz (sim.simulate: PX4's 250 Hz estimator is
    # px4sim's plain-Python loop, not this one)
    flights = {name: (s, "tuned") for name, s in models.items()}
    for name, preset in AIRFRAMES:
        flights[name] = (replace(sc, vehicle=load_vehicle(ROOT / "vehicles" / f"{name}.toml")),
                         preset)
    steps = int(seconds_sim / sc.dt_s)
    best = {k: math.inf for k in flights}
    for _ in range(2):
        for name, (s, preset) in flights.items():
            simulate(s, LAW, preset, steps=10)
            t0 = time.perf_counter()
            simulate(s, LAW, preset, steps=steps)
            best[name] = min(best[name], time.perf_counter() - t0)
    for name, (_, preset) in flights.items():
        out["flight"][name] = {"law": LAW, "preset": preset, "sim_s": steps * sc.dt_s,
                               "wall_s": best[name], "steps_per_s": steps / best[name],
                               "real_time_factor": steps * sc.dt_s / best[name]}
    return out


AIRFRAMES = (("px4_sih_quadx", "tuned_sih"), ("gazebo_iris", "tuned_iris"))


def rigid_body_rows(res: dict) -> list[tuple]:
    rb = res.get("rigid_body")
    if not rb:
        return []
    c, sh, fl = rb["compiled"], rb["shell"], rb["flight"]
    ratio = c["rigid_body"]["median_us"] / c["paper"]["median_us"]
    rtf, rtf_p = fl["rigid_body"]["real_time_factor"], fl["paper"]["real_time_factor"]
    return [
        ("13 plant step, compiled: rigid body", f"median {c['rigid_body']['median_us']:.3f} µs, "
         f"p99 {c['rigid_body']['p99_us']:.3f} µs",
         f"Eq. 8 {c['paper']['median_us']:.3f} µs", f"{ratio:.2f}x", "<= 2x Eq. 8",
         ratio <= 2.0),
        ("13 plant step, Python shell: rigid body", f"median {sh['rigid_body']['median_us']:.2f}"
         " µs", f"Eq. 8 {sh['paper']['median_us']:.2f} µs",
         f"{sh['rigid_body']['median_us'] / sh['paper']['median_us']:.2f}x", "", None),
        ("13 in-process flight on the rigid body", f"RTF {rtf:.0f}x",
         f"Eq. 8 RTF {rtf_p:.0f}x", f"{rtf / rtf_p:.2f}", "RTF >= 500x", rtf >= 500),
    ] + [
        (f"13 in-process flight: {name} as published", f"RTF {fl[name]['real_time_factor']:.0f}x",
         f"Eq. 8 RTF {rtf_p:.0f}x", f"{fl[name]['real_time_factor'] / rtf_p:.2f}",
         "RTF >= 500x", fl[name]["real_time_factor"] >= 500)
        for name, _ in AIRFRAMES if name in fl]


def sensor_steps(n: int) -> dict:
    """Figure 12: one PX4-link sensor frame and one filter update, through the Python shells
    (this source: ``SensorFrames`` and ``estimator.Filter``; an older one: the plain-Python
    ``imu_sample`` / ``gps_fix`` / ``estimator.update`` it had)."""
    import numpy as np

    from quadftc_sitl.controllers import estimator as est
    from quadftc_sitl.core import sensors as sn
    model = sn.SensorModel(accel_noise_density=0.004, gyro_noise_density=0.0003,
                           mag_noise_gauss=0.002, baro_noise_hpa=0.02, gps_pos_noise_m=0.3,
                           gps_vel_noise_m_s=0.05)
    rng = np.random.default_rng(0)
    xs = rng.normal(0.0, 0.3, (n, 12))
    draws, gdraws = rng.standard_normal((n, sn.N_IMU_DRAWS)), rng.standard_normal((n, 6))
    drag, a_ned = (0.01, 0.01, 0.01), (0.0, 0.1, -0.05)
    clock = time.perf_counter_ns
    compiled = hasattr(sn, "SensorFrames")
    if compiled:
        sf, filt = sn.SensorFrames(model, 0.001), est.Filter()

        def frame(k):
            imu = sf.imu_frame(xs[k], 17.4, 1.776, drag, draws[k])
            if k % 100 == 0:
                sf.gps_frame(xs[k], gdraws[k])
            return imu

        def update(imu):
            filt.update(imu.gyro, imu.acc, imu.mag, a_ned, 0.001, 5.0, 0.0)
    else:
        fs = [est.FilterState()]

        def frame(k):
            x = xs[k].tolist()   # the old link passed plant.state, a list
            acc = sn.specific_force_frd(x, 17.4, 1.776, drag)
            imu = sn.imu_sample(x, acc, model, draws[k], 0.001)
            if k % 100 == 0:
                sn.gps_fix(x, model, gdraws[k])
            return imu

        def update(imu):
            fs[0] = est.update(fs[0], imu.gyro, imu.acc, imu.mag, a_ned, 0.001, 5.0, 0.0)
    frame(0)
    update(frame(1))    # compile or load from the cache first
    tf, tu = [], []
    for k in range(n):
        t0 = clock()
        imu = frame(k)
        t1 = clock()
        update(imu)
        tu.append(clock() - t1)
        tf.append(t1 - t0)

    def stats(ts):
        ts.sort()
        return {"median_us": ts[len(ts) // 2] / 1e3, "p99_us": ts[int(len(ts) * 0.99)] / 1e3}
    return {"compiled": compiled, "frame": stats(tf), "filter": stats(tu)}


_START = r"""
import sys, time, json
t0 = time.perf_counter()
try:
    from quadftc_sitl.sim import build_controller, build_plant
except ImportError:
    from quadftc_sitl.core.sim import build_controller, build_plant
from quadftc_sitl.scenario import load_scenario
sc = load_scenario(sys.argv[1])
build_controller(sc, "nn_anftsmc")
build_plant(sc)
print(json.dumps({"start_s": time.perf_counter() - t0}))
"""

_COLD = r"""
import json, time
t0 = time.perf_counter()
from quadftc_sitl.sim import ensure_compiled
ensure_compiled()
print(json.dumps({"compile_s": time.perf_counter() - t0}))
"""


def _py(code: str, *args, env=None, timeout=600) -> dict:
    p = subprocess.run([sys.executable, "-c", code, *args], env=env, capture_output=True,
                       text=True, timeout=timeout, cwd=tempfile.gettempdir())
    if p.returncode != 0:
        raise RuntimeError(f"child failed:\n{p.stderr[-3000:]}")
    out = json.loads(p.stdout.strip().splitlines()[-1])
    out["stderr"] = p.stderr.strip()[-500:]
    return out


def compile_figures(work: Path, baseline: Path | None, repeat: int = 3,
                    cold: bool = True) -> dict:
    """Figure 8: a cold compile of everything (skipped by --quick: it is the one slow part),
    and process start with a warm cache vs today's."""
    res = {}
    if cold:
        env = dict(os.environ, NUMBA_CACHE_DIR=str(work / "numba-cold"),
                   PYTHONPATH=str(ROOT))
        c = _py(_COLD, env=env)
        res = {"cold_compile_s": c["compile_s"], "cold_message": c["stderr"]}
    warm_env = dict(os.environ, PYTHONPATH=str(ROOT))
    _py(_START, str(SCENARIO), env=warm_env)   # make sure the normal cache is warm
    res["start_s"] = min(_py(_START, str(SCENARIO), env=warm_env)["start_s"]
                         for _ in range(repeat))
    if baseline is not None:
        benv = dict(os.environ, PYTHONPATH=str(baseline))
        res["start_s_today"] = min(_py(_START, str(SCENARIO), env=benv)["start_s"]
                                   for _ in range(repeat))
    return res


_CHILD_FIGURES = r"""
import json, sys
sys.path.insert(0, sys.argv[1])   # this bench's tools/; the package from PYTHONPATH
import bench
what = json.loads(sys.argv[2])
out = {}
if "in_process" in what:
    out["in_process"] = bench.in_process(what["in_process"])
if "controller" in what:
    out["controller"] = bench.controller_steps(what["controller"])
if "sensors" in what:
    out["sensors"] = bench.sensor_steps(what["sensors"])
print(json.dumps(out))
"""


def other_source(root: Path, what: dict, jit_off: bool = False) -> dict:
    """Figures 4 and 5 of another source tree (the baseline) or of this one with the JIT off,
    in a subprocess."""
    env = dict(os.environ, PYTHONPATH=str(root), QUADFTC_BENCH_SOURCE=str(root))
    if jit_off:
        env["NUMBA_DISABLE_JIT"] = "1"
    out = _py(_CHILD_FIGURES, str(ROOT / "tools"), json.dumps(what), env=env)
    out.pop("stderr", None)
    return out


def extract_baseline(commit: str, work: Path) -> Path | None:
    """The pre-change source at ``commit`` (git archive), or None if git or the commit is
    missing (a shallow clone): the baseline figures are then left out, and the table says so."""
    d = work / f"baseline-{commit}"
    d.mkdir()
    try:
        arch = subprocess.run(["git", "-C", str(ROOT), "archive", commit],
                              capture_output=True, timeout=60, check=True).stdout
        subprocess.run(["tar", "-x", "-C", str(d)], input=arch, check=True, timeout=60)
    except (OSError, subprocess.SubprocessError):
        return None
    return d


def mcap_figures(n: int) -> dict:
    """Figure 6 (first half): recorder throughput, written and read back, and the recorder's
    frame path before (pymavlink parser, message_to_json, mcap's Writer) and after."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink.dialects.v20 import common as m
    from quadftc_sitl.recording.bench import compare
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
    c = compare(max(200, n // 3), repeat=2)
    return {"frames": n, "write_frames_per_s": n / w, "read_frames_per_s": k / r,
            "bytes_per_frame": size / n,
            "frame_path_us": {"before": c["before"]["mean_us"], "after": c["after"]["mean_us"],
                              "speedup": c["speedup"]}}


# -- the two-process lockstep loop (figures 2, 3, 6b, 7) -------------------------------------
def scenario_copy(duration_s: float, directory: Path) -> Path:
    """scenario2 with another duration (same faults, plant and reference), vehicle path absolute."""
    text = SCENARIO.read_text()
    vehicle = (SCENARIO.parent / re.search(r'^vehicle\s*=\s*"([^"]+)"', text, re.M).group(1))
    text = re.sub(r"^duration_s\s*=.*$", f"duration_s = {duration_s!r}", text, count=1, flags=re.M)
    text = re.sub(r'^vehicle\s*=.*$', f"vehicle = {json.dumps(str(vehicle.resolve()))}", text,
                  count=1, flags=re.M)
    path = directory / f"scenario2_{duration_s:g}s.toml"
    path.write_text(text)
    return path


def _vm_hwm_kib() -> int | None:
    try:
        for line in open("/proc/self/status"):
            if line.startswith("VmHWM:"):
                return int(line.split()[1])
    except OSError:
        pass
    return None


def _reset_hwm() -> bool:
    try:
        with open("/proc/self/clear_refs", "w") as f:
            f.write("5")   # resets the peak RSS (VmHWM) to the current RSS
        return True
    except OSError:
        return False


def flight_child(spec: dict) -> dict:
    """Run in a fresh process (so the run process's memory is its own): one Flight, and the
    report from its MCAP if asked."""
    import resource

    try:   # the baseline source first: there the run application is link/run.py (the editable
        # install would find today's app/run.py beside the baseline's package and mix the two)
        from quadftc_sitl.link.run import Flight
    except ImportError:
        from quadftc_sitl.app.run import Flight
    path = Path(spec["scenario"])
    sc = load_scenario(path)
    out = Path(spec["out"])
    live, client = _live_client() if spec.get("live_client") else (None, None)
    if "well_known" in spec:
        Flight.well_known = spec["well_known"]
    f = Flight(path, sc, spec.get("law", LAW), "tuned", out, steps=spec.get("steps"), quiet=True,
               progress=False, record=spec["record"],
               **({"spin_us": spec["spin_us"]} if spec.get("spin_us") is not None else {}),
               **({"live": live} if live is not None else {}),
               **({"px4": spec["px4"]} if spec.get("px4") else {}))
    if spec.get("spin_by_process"):   # issue 16's spin policies, per process
        f.spin_by_process = spec["spin_by_process"]
    mcap = f.fly()
    st = f.stats
    res = dict(f.result)
    res.pop("injected", None)
    res["mcap"] = str(mcap)
    res["resends"] = st["vehicle"].get("resends")
    res["errors"] = st.get("errors", [])
    res["collector_cpu_s"] = st.get("collector_cpu_s", {})   # the recorder's CPU, per child
    res["derive_s"] = st.get("derive_s", 0.0)
    res["derive_trail_cpu_s"] = st.get("derive_trail_cpu_s", 0.0)
    res["timing"] = st.get("timing", {})
    if live is not None:
        res["live"] = live.stats()
        live.close()
        # the server is closed: the client sees the connection end and prints its counts (on a
        # loaded machine that can take a while: a hang is what the timeout is for)
        out, err = "", ""
        try:
            out, err = client.communicate(timeout=120)
            res["live"]["client"] = json.loads(out.splitlines()[-1])
        except Exception as e:   # the figure is the flight's speed; the client's counts are a check
            if client.poll() is None:
                client.kill()
            res["live"]["client"] = {"error": repr(e), "exit": client.poll(),
                                     "stdout": out[-500:], "stderr": err[-1500:]}
    res["peak_rss_mib"] = {
        "vehicle": st["vehicle"].get("max_rss_kib", 0) / 1024,
        "controller": st["controller"].get("max_rss_kib", 0) / 1024,
        "run (flying + recording)": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
    if spec.get("report"):
        from quadftc_sitl.analysis.compare import report
        from quadftc_sitl.recording import load_flight
        separate = _reset_hwm()
        t0 = time.perf_counter()
        log, scenario, _ = load_flight(mcap)
        t1 = time.perf_counter()
        report(scenario, {LAW: log}, stream=io.StringIO())
        t2 = time.perf_counter()
        minutes = len(log.t) * sc.dt_s / 60.0
        res["report"] = {"load_s": t1 - t0, "report_s": t2 - t1,
                         "s_per_flight_minute": (t2 - t0) / minutes, "flight_minutes": minutes}
        hwm = _vm_hwm_kib()
        key = "run (FlightLog + report)" if separate else "run (whole process)"
        res["peak_rss_mib"][key] = (hwm or 0) / 1024
    if not spec.get("keep"):
        try:
            os.unlink(mcap)
        except OSError:
            pass
    return res


def _live_client():
    """A LiveServer on a free port and one Foxglove WebSocket client in its own process
    (``tools/wsclient.py``), connected before the flight; it subscribes to every channel as
    it is advertised and reads until the server closes."""
    from quadftc_sitl.recording.live import LiveServer
    live = LiveServer("127.0.0.1:0", quiet=True)
    client = subprocess.Popen([sys.executable, str(Path(__file__).with_name("wsclient.py")),
                               live.url, "900"], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, cwd=ROOT)
    line = client.stdout.readline()
    if "CONNECTED" not in line:
        raise RuntimeError(f"bench live client did not connect: {line!r}")
    return live, client


def lockstep(scenario: Path, workdir: Path, record: str, steps: int | None = None,
             spin_us: float | None = None, codec: str = "fast", report: bool = False,
             source: Path | None = None, well_known: bool = True,
             live_client: bool = False, px4: str | None = None,
             spin_by_process: dict | None = None) -> dict:
    """One flight through ``flight_child`` in a fresh Python process (of the package in
    ``source`` if given: the baseline; its child processes inherit PYTHONPATH).
    ``well_known=False``: without Foxglove's 3D/Log channels; ``live_client``: with a live
    server and one WebSocket client subscribed (figure 10)."""
    tag = ("today" if source is not None else "now") + ("" if well_known else "-nowk") + \
        ("-live" if live_client else "")
    spec = {"scenario": str(scenario),
            "out": str(workdir / f"{record}-{codec}-{spin_us if spin_us is not None else 'default'}-{tag}"),
            "record": record, "steps": steps, "spin_us": spin_us, "report": report}
    if not well_known:
        spec["well_known"] = False
    if live_client:
        spec["live_client"] = True
    if px4:
        spec["px4"] = px4
        spec["out"] += "-px4"
    if spin_by_process:
        spec["spin_by_process"] = spin_by_process
        spec["out"] += "-" + "-".join(f"{v:g}" for v in spin_by_process.values())
    env = dict(os.environ, QUADFTC_SIM_CODEC=codec, PYTHONPATH=str(ROOT))
    if source is not None:
        env.update(PYTHONPATH=str(source), QUADFTC_BENCH_SOURCE=str(source))
    # not from the checkout: its children run ``python -m quadftc_sitl.cli``, and ``-m`` puts
    # the working directory first on their path (the baseline's children ran this tree's code)
    p = subprocess.run([sys.executable, __file__, "--flight-child", json.dumps(spec)], env=env,
                       capture_output=True, text=True, timeout=600, cwd=tempfile.gettempdir())
    if p.returncode != 0:
        raise RuntimeError(f"lockstep flight failed ({spec}):\n{p.stderr[-3000:]}")
    res = json.loads(p.stdout.strip().splitlines()[-1])
    res.update(record=record, codec=codec, spin_us=spin_us)
    res["real_time_factor"] = res.pop("rtf")
    return res


def realtime_pace(scenario: Path, workdir: Path, seconds: float, speed: float = 1.0) -> dict:
    """One real-time flight of ``seconds`` (the real ``app.run.Flight``); its pace from the
    vehicle's HIL_STATE_QUATERNION frames, first to last (process start-up not counted)."""
    try:   # the baseline source first: there the run application is link/run.py (the editable
        # install would find today's app/run.py beside the baseline's package and mix the two)
        from quadftc_sitl.link.run import Flight
    except ImportError:
        from quadftc_sitl.app.run import Flight
    from quadftc_sitl.recording.logtools import iter_frames
    sc = load_scenario(scenario)
    steps = int(round(seconds / sc.dt_s))
    f = Flight(scenario, sc, LAW, "tuned", workdir / "realtime", True, speed, "none", steps,
               True, False, 200.0, "vehicle")
    mcap = f.fly()
    first = last = None
    for log_t, pub_t, _, _, raw in iter_frames(mcap, "sim", "tx"):
        if raw[0] != 0xFD or int.from_bytes(raw[7:10], "little") != 115:
            continue   # HIL_STATE_QUATERNION only
        if first is None:
            first = (log_t, pub_t)
        last = (log_t, pub_t)
    sim_s = (last[0] - first[0]) * 1e-9
    wall_s = (last[1] - first[1]) * 1e-9
    v = f.stats["vehicle"]
    return {"sim_s": sim_s, "wall_s": wall_s, "speed": speed,
            "pace": sim_s / wall_s / speed if wall_s > 0 else 0.0,
            "steps": v.get("steps"), "late": v.get("late"), "overruns": v.get("overruns")}


# -- output ------------------------------------------------------------------------------------
def machine() -> dict:
    return {"python": platform.python_version(), "machine": platform.machine(),
            "cpus": os.cpu_count(), "system": platform.platform()}


def rows(res: dict) -> list[tuple]:
    """(figure, value, baseline, ratio, target, met) for the table; None where not applicable."""
    out = []
    raw, spin = res["raw_udp"], res["raw_udp_spin"]
    out.append(("1 raw UDP round trip, blocking", f"{raw['round_trips_per_s']:.0f} rt/s "
                f"({raw['us_per_round_trip']:.1f} µs)", "", "", "", None))
    out.append(("1 raw UDP round trip, spinning", f"{spin['round_trips_per_s']:.0f} rt/s "
                f"({spin['us_per_round_trip']:.1f} µs)", "", "", "fair baseline for 2, 3", None))
    base = spin["round_trips_per_s"]
    rec, unrec = res["lockstep_recorded"], res["lockstep_unrecorded"]
    today = res.get("today") or {}
    for label, x, key, tgt in (("2 lockstep SITL + MCAP", rec, "lockstep_recorded", 10),
                               ("3 lockstep SITL, no MCAP", unrec, "lockstep_unrecorded", 15)):
        out.append((label, f"{x['steps_per_s']:.0f} steps/s, RTF {x['real_time_factor']:.1f}x",
                    f"{base:.0f} rt/s (1, spin)", f"{x['steps_per_s'] / base:.2f}",
                    f"RTF >= {tgt}x", x["real_time_factor"] >= tgt))
        if key in today:
            t = today[key]
            out.append((f"  {label[2:]}: today", f"RTF {t['real_time_factor']:.1f}x", "",
                        f"{x['real_time_factor'] / t['real_time_factor']:.2f}x faster now",
                        "", None))
    out.append(("2 ... vs half of (1) spinning", f"{rec['steps_per_s']:.0f} steps/s",
                f"{base / 2:.0f}", f"{rec['steps_per_s'] / (base / 2):.2f}", ">= 1",
                rec["steps_per_s"] >= base / 2))
    cost = 1 - rec["steps_per_s"] / unrec["steps_per_s"]
    out.append(("  recording cost 1-(2)/(3)", f"{cost * 100:.1f} %", "", "", "<= 15 %",
                cost <= 0.15))
    for key, label in (("ab_pymavlink", "  A/B: pymavlink codec (before)"),
                       ("ab_full", "  A/B: --record full (before)"),
                       ("ab_nospin", "  A/B: --spin-us 0")):
        if key in res:
            a, b = res[key]["before"], res[key]["now"]
            out.append((label, f"{a['steps_per_s']:.0f} steps/s",
                        f"{b['steps_per_s']:.0f} (now, same length)",
                        f"{b['steps_per_s'] / a['steps_per_s']:.2f}x faster now", "", None))
    ip = res["in_process"]
    ipt = today.get("in_process")
    off = res.get("jit_off") or {}
    out.append(("4 in-process simulation", f"{ip['steps_per_s']:.0f} steps/s, RTF "
                f"{ip['real_time_factor']:.1f}x",
                f"today RTF {ipt['real_time_factor']:.1f}x" if ipt else "(no baseline)",
                f"{ip['real_time_factor'] / ipt['real_time_factor']:.0f}x" if ipt else "",
                "RTF >= 500x", ip["real_time_factor"] >= 500))
    if "in_process" in off:
        out.append(("  same source, NUMBA_DISABLE_JIT=1",
                    f"RTF {off['in_process']['real_time_factor']:.1f}x", "", "", "", None))
    comp = res.get("compiled") or {}
    ctt = today.get("controller") or {}
    for law, v in res["controller"].items():
        what = "plant step" if law == "plant" else f"controller step {law}"
        tgt = law in ("nn_anftsmc", "plant")
        c = comp.get(law)
        if c:
            out.append((f"5 {what}, compiled", f"median {c['median_us']:.2f} µs, p99 "
                        f"{c['p99_us']:.2f} µs",
                        f"today {ctt[law]['median_us']:.1f} µs" if law in ctt else "",
                        f"{ctt[law]['median_us'] / c['median_us']:.0f}x" if law in ctt else "",
                        "<= 2 µs" if tgt else "", c["median_us"] <= 2 if tgt else None))
        out.append((f"5 {what}, Python shell", f"median {v['median_us']:.1f} µs, p99 "
                    f"{v['p99_us']:.1f} µs",
                    f"today {ctt[law]['median_us']:.1f} µs" if law in ctt else "",
                    f"{ctt[law]['median_us'] / v['median_us']:.1f}x" if law in ctt else "",
                    "", None))
        if law in (off.get("controller") or {}):
            out.append((f"  {what}, NUMBA_DISABLE_JIT=1",
                        f"median {off['controller'][law]['median_us']:.1f} µs", "", "", "",
                        None))
    mc = res["mcap"]
    out.append(("6 MCAP write / read", f"{mc['write_frames_per_s']:.0f} / "
                f"{mc['read_frames_per_s']:.0f} frames/s", "", "",
                f"{mc['bytes_per_frame']:.1f} B/frame", None))
    fp = mc["frame_path_us"]
    out.append(("6 recorder frame path", f"{fp['after']:.2f} µs/frame", f"{fp['before']:.2f} "
                "(old path)", f"{fp['speedup']:.1f}x", "", None))
    if "report" in rec:
        r = rec["report"]
        out.append(("6 report from the MCAP of (2)", f"{r['s_per_flight_minute']:.2f} s per "
                    "flight-minute", "", "", "", None))
    for proc, mib in rec["peak_rss_mib"].items():
        out.append((f"7 peak RSS {proc}", f"{mib:.1f} MiB", "", "", "", None))
    cf = res.get("compile")
    if cf and "cold_compile_s" in cf:
        out.append(("8 first run: cold compile, everything", f"{cf['cold_compile_s']:.1f} s", "",
                    "", "<= 30 s", cf["cold_compile_s"] <= 30))
    if cf:
        st, stt = cf["start_s"], cf.get("start_s_today")
        out.append(("8 process start, warm cache", f"{st:.2f} s",
                    f"today {stt:.2f} s" if stt is not None else "",
                    f"+{st - stt:.2f} s" if stt is not None else "", "<= +2 s",
                    (st - stt) <= 2 if stt is not None else None))
    if not today:
        out.append(("(baseline source not available: no 'today' figures)", "", "", "", "",
                    None))
    mem = res.get("memory")
    if mem:
        for proc in ("vehicle", "controller", "run (flying + recording)"):
            a, b = mem["short"]["peak_rss_mib"][proc], mem["long"]["peak_rss_mib"][proc]
            out.append((f"7 memory flat: {proc}",
                        f"{b:.1f} MiB ({mem['long']['sim_s']:.0f} s)",
                        f"{a:.1f} MiB ({mem['short']['sim_s']:.0f} s)", f"{b / a:.3f}",
                        "<= 1.10", b / a <= 1.10))
    se, seb = res.get("sensors"), res.get("sensors_before")
    if se:
        for key, label in (("frame", "12 PX4 sensor frame (+ GPS 1/100)"),
                           ("filter", "12 complementary filter update")):
            now, old = se[key], (seb or {}).get(key)
            out.append((f"{label}, compiled", f"median {now['median_us']:.1f} µs, p99 "
                        f"{now['p99_us']:.1f} µs",
                        f"plain Python {old['median_us']:.1f} µs" if old else "(no baseline)",
                        f"{old['median_us'] / now['median_us']:.1f}x" if old else "", "",
                        None))
    rt = res.get("realtime")
    if rt is not None:
        late = rt["late"] / rt["steps"] if rt["steps"] else 0.0
        out.append((f"9 real-time pace, speed {rt['speed']:g}",
                    f"{rt['pace']:.4f} ({rt['sim_s']:.1f} s in {rt['wall_s']:.2f} s wall; "
                    f"late {late:.1%}, overruns {rt['overruns']})", "1.0 (wall clock)",
                    f"{rt['pace']:.4f}", "within 5 %", abs(rt["pace"] - 1) < 0.05))
    out += campaign_rows(res)
    return out


def _recorder_us_per_step(x: dict) -> float:
    """CPU of the run process's recorder per step while flying, µs (its collector threads and
    the thread deriving the spool at nice 19 on the core the lockstep pair leaves idle): a
    figure that the machine's load changes much less than steps/s."""
    steps = x.get("steps_per_s", 0) * x.get("wall_s", 0)
    cpu = sum(x.get("collector_cpu_s", {}).values()) + x.get("derive_trail_cpu_s", 0.0)
    return cpu * 1e6 / steps if steps else 0.0


def foxglove_rows(res: dict) -> list[tuple]:
    """Figure 10: Foxglove's well-known channels and the live server, each against the same
    flight without it, flown as a pair right after each other (``ab_wellknown``, ``ab_live``);
    beside each, the recorder's CPU per step."""
    out = []
    rec = res.get("lockstep_recorded", {})
    if rec.get("collector_cpu_s"):
        out.append(("  recorder CPU per step (2)", f"{_recorder_us_per_step(rec):.1f} µs",
                    "", "", "", None))
    for key, label, base in (("ab_wellknown", "10 + well-known channels (/tf, scene, log)",
                              "without"),
                             ("ab_live", "10 + --live, one client subscribed", "no --live")):
        if key not in res:
            continue
        a, b = res[key]["before"], res[key]["now"]
        cost = 1 - b["steps_per_s"] / a["steps_per_s"]
        out.append((label, f"{b['steps_per_s']:.0f} steps/s", f"{a['steps_per_s']:.0f} ({base})",
                    f"cost {cost * 100:.1f} %", "<= 5 %", cost <= 0.05))
        out.append(("    recorder CPU per step", f"{_recorder_us_per_step(b):.1f} µs",
                    f"{_recorder_us_per_step(a):.1f} µs", "", "", None))
    if "ab_live" in res:
        b = res["ab_live"]["now"]
        cl = b.get("live", {}).get("client", {}).get("counts", {})
        out.append(("10   the client got", f"{sum(cl.values())} messages on {len(cl)} topics",
                    "", "", "", None))
    return out
def campaign_figures(quick: bool, in_process_rtf: float) -> dict:
    """11: the campaign runner's throughput, local pool vs Dask (see the module docstring)."""
    from quadftc_sitl.campaign.bench import throughput
    workers = os.cpu_count() or 2
    if quick:
        return throughput(2 * workers, workers, quick=True)
    flight_s = 100.0 / max(in_process_rtf, 1e-3)          # wall seconds per 100 s flight
    return throughput(max(3 * workers, round(20.0 * workers / flight_s)), workers)


def campaign_rows(res: dict) -> list[tuple]:
    from quadftc_sitl.campaign.bench import rows as _rows
    if "campaign" not in res:
        return []
    ipt = (res.get("today") or {}).get("in_process")
    return _rows(res["campaign"], ipt["real_time_factor"] if ipt else None)


def table(res: dict) -> str:
    m = res["machine"]
    head = (f"quadftc-sitl benchmark  ({m['system']}, {m['cpus']} cpus, Python {m['python']})"
            + ("  [--quick: figures not meaningful]" if res.get("quick") else ""))
    r = [("figure", "value", "baseline", "ratio", "target", "met?")] + [
        (a, b, c, d, e, "" if f is None else ("yes" if f else "NO")) for a, b, c, d, e, f in
        rows(res) + foxglove_rows(res) + rigid_body_rows(res)]
    w = [max(len(str(x[i])) for x in r) for i in range(6)]
    lines = [head, ""]
    for i, x in enumerate(r):
        lines.append("  ".join(str(v).ljust(w[j]) for j, v in enumerate(x)).rstrip())
        if i == 0:
            lines.append("  ".join("-" * n for n in w))
    lines.append("")
    lines.append("stages (wall s): " + ", ".join(f"{k} {v:.1f}" for k, v in res["stages_s"]))
    return "\n".join(lines)


def foxglove_figures(res: dict, stages: list, scenario: Path, work: Path, steps: int,
                     pairs: int = 2) -> None:
    """Figure 10: the well-known channels off / on, and no live server / live server with one
    client, as pairs of same-length flights alternated ``pairs`` times (best of each side),
    so a machine that slows down mid-run hits both."""
    for key, off, on in (("wellknown", dict(well_known=False), dict()),
                         ("live", dict(), dict(live_client=True))):
        t0 = time.perf_counter()
        print(f"[bench] A/B {key} ...", file=sys.stderr, flush=True)
        best = {"before": None, "now": None}
        # the live client subscribes to each channel as the server advertises it: a flight
        # over in a few ms (--quick's 400 steps) can end before it has (the test then saw none)
        n = max(steps, 3000) if key == "live" else steps
        for _ in range(pairs):
            for side, kw in (("before", off), ("now", on)):
                r = lockstep(scenario, work, "vehicle", n, **kw)
                if best[side] is None or r["steps_per_s"] > best[side]["steps_per_s"]:
                    best[side] = r
        res[f"ab_{key}"] = best
        stages.append((f"ab_{key}", time.perf_counter() - t0))


# -- issue 16: what a user sees, from the command to its exit (--only run) -------------------
RUN_BASELINE = "06a48ff"   # "today" for these figures: main before the flight spool (issue 16)


def _median_spread(xs: list[float]) -> dict:
    xs = sorted(xs)
    n = len(xs)
    med = xs[n // 2] if n % 2 else 0.5 * (xs[n // 2 - 1] + xs[n // 2])
    return {"median": med, "min": xs[0], "max": xs[-1], "n": n, "all": xs}


def whole_run(argv: list[str], source: Path | None, workdir: Path,
              extra_env: dict | None = None) -> dict:
    """One ``quadftc run ...`` from the command to its exit, wall seconds, in a fresh process
    of the package in ``source`` (today's) or of this tree (``extra_env`` added to its
    environment)."""
    env = dict(os.environ, **(extra_env or {}))
    env["PYTHONPATH"] = str(source if source is not None else ROOT)
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "quadftc_sitl.cli", "run", *argv, "--out",
                        str(workdir)], env=env, capture_output=True, text=True, timeout=900,
                       cwd=tempfile.gettempdir())
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        raise RuntimeError(f"quadftc run {argv} failed:\n{p.stderr[-3000:]}")
    return {"wall_s": wall, **_run_phases(workdir, wall)}


def _run_phases(workdir: Path, wall: float) -> dict:
    """Where a whole run's time went, from the phases its driver wrote into the recording
    (``quadftc.link.stats`` ``timing``, s from the driver's start): the start (to the first
    heartbeat), the flight, and after it (the children's exit, the derive, closing the file;
    with the interpreter's own start and exit, what is left of the wall time)."""
    from mcap.reader import make_reader
    files = sorted(Path(workdir).rglob("*.mcap"), key=lambda q: q.stat().st_mtime)
    if not files:
        return {}
    try:
        with open(files[-1], "rb") as f:
            st = {m.name: m.metadata for m in make_reader(f).iter_metadata()}
        st = st.get("quadftc.link.stats", {})
        t = json.loads(st["timing"])
        out = {"phase_start_s": t["heartbeat"], "phase_flight_s": t["flown"] - t["heartbeat"],
               "phase_after_s": wall - t["flown"]}
        if "derive_precoded" in st:
            out["derive_precoded"] = float(st["derive_precoded"])
        return out
    except (OSError, KeyError, ValueError, TypeError):
        return {}


def replay_window(mcap: Path, source: Path | None, start_s: float, end_s: float,
                  speed: float) -> dict:
    """``quadftc replay MCAP --start S --end E --speed X`` to a UDP socket here: wall seconds
    from the command to its first datagram, and from the first datagram to the last."""
    env = dict(os.environ, PYTHONPATH=str(source if source is not None else ROOT))
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    t0 = time.perf_counter()
    p = subprocess.Popen([sys.executable, "-m", "quadftc_sitl.cli", "replay", str(mcap),
                          "--to", f"udpout:127.0.0.1:{port}", "--start", repr(start_s),
                          "--end", repr(end_s), "--speed", repr(speed)], env=env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                         cwd=tempfile.gettempdir())
    first = last = None
    n = 0
    try:
        while True:
            r, _, _ = select.select([s], [], [], 0.2)
            now = time.perf_counter()
            if r:
                s.recv(65536)
                n += 1
                first = now if first is None else first
                last = now
            elif p.poll() is not None:
                break
            if now - t0 > 600:
                p.kill()
                break
    finally:
        s.close()
        err = p.stderr.read()
        p.wait()
    if p.returncode != 0 or first is None:
        raise RuntimeError(f"replay failed ({p.returncode}, {n} frames): {err[-2000:]}")
    return {"first_frame_s": first - t0, "sending_s": last - first, "frames": n,
            "window_wall_s": (end_s - start_s) / speed}


def _warm(source: Path | None) -> None:
    """Compile (or load) the numba cache of a source tree before anything is timed: a cold
    compile is figure 8's, and would trip a node's readiness limit under load."""
    env = dict(os.environ, PYTHONPATH=str(source if source is not None else ROOT))
    _py("from quadftc_sitl import sim; sim.ensure_compiled(); print('{}')", env=env,
        timeout=900)


def px4_scenario(directory: Path, rate_hz: float = 250.0) -> Path:
    """scenario2 on a copy of its vehicle file with PX4's sensor rate (``[sensors]
    imu_rate_hz``): a HIL_SENSOR frame, and a lockstep round trip, every 4th plant step."""
    text = SCENARIO.read_text()
    vehicle = (SCENARIO.parent / re.search(r'^vehicle\s*=\s*"([^"]+)"', text, re.M).group(1))
    vt = vehicle.read_text()
    if re.search(r"^\[sensors\]", vt, re.M):
        vt = re.sub(r"^\[sensors\]", f"[sensors]\nimu_rate_hz = {rate_hz!r}", vt, count=1,
                    flags=re.M)
    else:
        vt += f"\n[sensors]\nimu_rate_hz = {rate_hz!r}\n"
    vpath = directory / f"vehicle_{rate_hz:g}hz.toml"
    vpath.write_text(vt)
    text = re.sub(r'^vehicle\s*=.*$', f"vehicle = {json.dumps(str(vpath))}", text, count=1,
                  flags=re.M)
    path = directory / f"scenario2_{rate_hz:g}hz.toml"
    path.write_text(text)
    return path


WHOLE_RUN_SPINS = (0.0, 200.0, 5000.0)   # quadftc run --spin-us, both processes

SPIN_POLICIES = {   # (vehicle, controller) busy-poll before blocking, µs
    "block/block": (0.0, 0.0),
    "spin200/spin200": (200.0, 200.0),
    "spin200/block": (200.0, 0.0),
    "block/spin200": (0.0, 200.0),
    "spin5ms/spin5ms": (5000.0, 5000.0),
}


def run_figures(work: Path, rounds: int, quick: bool, today: str | None,
                loop_steps: int | None = None, flight_steps: int | None = None) -> dict:
    """Issue 16's figures, each the median of ``rounds`` rounds with its spread, this tree and
    today's source interleaved in every round (they see the same load):
      * the spinning raw UDP round trip (the floor);
      * the flight loop, lockstep + MCAP and without recording (steps/s of the driver's loop);
      * a whole ``quadftc run scenario2 --law nn_anftsmc --no-report`` of one 100 s flight, and
        of ``--steps 1000``, from the command to its exit;
      * PX4's TCP link with the sensor frames at 250 Hz (``--px4 truth``), the loop;
      * the spin policy per process (this tree only), the loop unrecorded and recorded."""
    base = None if today in (None, "none") else extract_baseline(today, work)
    sources = {"now": None, **({"today": base} if base is not None else {})}
    for name, src in sources.items():
        _warm(src)
        try:   # the PX4 link's sensor model and filter compile on their first frame
            lockstep(px4_scenario(work), work, "off", 20, source=src, px4="truth")
        except RuntimeError as e:
            print(f"[bench] warming the PX4 link ({name}): {e}", file=sys.stderr)
    loop_steps = loop_steps or (2000 if quick else 20000)
    flight_steps = flight_steps or (2000 if quick else None)   # None: the whole 100 s
    full_args = [str(SCENARIO), "--law", LAW, "--no-report"] + \
        (["--steps", str(flight_steps)] if flight_steps else [])
    px4 = px4_scenario(work)
    out: dict = {"rounds": rounds, "today": today if base is not None else None,
                 "load_before": os.getloadavg()}
    acc: dict = {}
    out["retries"] = []

    def add(key, v):
        acc.setdefault(key, []).append(v)

    def again(fn, *args, **kw):
        """A flight that failed (on a loaded machine a node can miss its readiness limit) is
        flown once more; the failure is listed in ``retries``."""
        try:
            return fn(*args, **kw)
        except RuntimeError as e:
            out["retries"].append(f"{fn.__name__}: {str(e).splitlines()[-1][:200]}")
            return fn(*args, **kw)

    for r in range(rounds):
        print(f"[bench] run figures: round {r + 1}/{rounds} ...", file=sys.stderr, flush=True)
        add("raw_udp_spin", raw_udp_round_trip(0.3 if quick else 2.0, spin=True)
            ["round_trips_per_s"])
        for name, src in sources.items():
            pair = {}
            for rec in ("vehicle", "off"):
                x = again(lockstep, SCENARIO, work, rec, loop_steps, source=src)
                add(f"{name}:loop_{rec}", x["steps_per_s"])
                pair[rec] = x["steps_per_s"]
                if rec == "vehicle":
                    add(f"{name}:recorder_us_per_step", _recorder_us_per_step(x))
            # the two flights of a round fly seconds apart: their ratio is freer of the VM's
            # drift over the bench's minutes than the ratio of the two medians
            add(f"{name}:recording_cost_paired", 1.0 - pair["vehicle"] / pair["off"])
            x = again(lockstep, px4, work, "vehicle", loop_steps, source=src, px4="truth")
            add(f"{name}:px4_250hz_loop", x["steps_per_s"])
            add(f"{name}:run_1000_steps_s", again(whole_run,
                [str(SCENARIO), "--law", LAW, "--no-report", "--steps", "1000"], src,
                work / f"w1k-{name}")["wall_s"])
            x = again(whole_run, full_args, src, work / f"wfull-{name}")
            add(f"{name}:run_flight_s", x["wall_s"])
            for k in ("phase_start_s", "phase_flight_s", "phase_after_s", "derive_precoded"):
                if k in x:
                    add(f"{name}:{k}", x[k])
            mcap = work / f"wfull-{name}" / "scenario2" / f"{LAW}.mcap"
            dur = flight_steps * 0.001 if flight_steps else 100.0
            a = 20.0 if dur >= 30 else dur / 5   # 10 s (20..30 s) of a 100 s flight
            b = a + min(10.0, dur / 2)
            x = again(replay_window, mcap, src, a, b, speed=2.0)
            add(f"{name}:replay_first_frame_s", x["first_frame_s"])
            add(f"{name}:replay_pace", x["sending_s"] / x["window_wall_s"])
        for spin in WHOLE_RUN_SPINS:   # the whole run per spin policy (this tree): the
            # spool is derived while flying only on a core the lockstep pair leaves idle
            add(f"spin:{spin:g}:run_flight_s", again(
                whole_run, full_args + ["--spin-us", repr(spin)], None,
                work / f"wspin-{spin:g}")["wall_s"])
        for pol, (v, c) in SPIN_POLICIES.items():
            for rec in ("off", "vehicle"):
                x = again(lockstep, SCENARIO, work, rec, max(1000, loop_steps // 4),
                             spin_by_process={"vehicle": v, "controller": c})
                add(f"spin:{pol}:{rec}", x["steps_per_s"])
        partial = os.environ.get("QUADFTC_BENCH_PARTIAL")   # every round's figures so far
        if partial:
            Path(partial).write_text(json.dumps({**out, "figures": acc}, indent=1))
    out["load_after"] = os.getloadavg()
    out["flight_s"] = flight_steps * 0.001 if flight_steps else \
        load_scenario(SCENARIO).duration_s
    out["figures"] = {k: _median_spread(v) for k, v in acc.items()}
    return out


def run_table(res: dict) -> str:
    f = res["figures"]
    dur = res["flight_s"]

    def cell(key, fmt="{:.0f}"):
        x = f.get(key)
        if x is None:
            return "-"
        return (fmt.format(x["median"]) + " [" + fmt.format(x["min"]) + ".." +
                fmt.format(x["max"]) + "]")

    def ratio(key, inverse=False):
        a, b = f.get(f"now:{key}"), f.get(f"today:{key}")
        if a is None or b is None or not a["median"] or not b["median"]:
            return "-"
        r = b["median"] / a["median"] if inverse else a["median"] / b["median"]
        return f"{r:.2f}x"

    raw = f["raw_udp_spin"]["median"]
    lines = [f"issue 16 figures: median [min..max] of {res['rounds']} rounds; load average "
             f"before {res['load_before'][0]:.2f}, after {res['load_after'][0]:.2f} "
             f"({os.cpu_count()} CPUs); today = {res['today']}",
             f"{'figure':<44} {'now':>24} {'today':>24} {'now/today':>9}"]

    def row(label, key, fmt="{:.0f}", inverse=False):
        lines.append(f"{label:<44} {cell('now:' + key, fmt):>24} "
                     f"{cell('today:' + key, fmt):>24} {ratio(key, inverse):>9}")

    lines.append(f"{'raw UDP round trip, spinning (rt/s)':<44} {cell('raw_udp_spin'):>24}")
    row("lockstep + MCAP loop (steps/s)", "loop_vehicle")
    row("lockstep, no recording (steps/s)", "loop_off")
    row("recorder CPU per step (µs, driver)", "recorder_us_per_step", "{:.1f}", inverse=True)
    row("PX4 TCP link, 250 Hz sensors (steps/s)", "px4_250hz_loop")
    row("quadftc run --steps 1000, whole (s)", "run_1000_steps_s", "{:.2f}", inverse=True)
    row(f"quadftc run, one {dur:g} s flight, whole (s)", "run_flight_s", "{:.2f}", inverse=True)
    row("  its start, to the first heartbeat (s)", "phase_start_s", "{:.2f}", inverse=True)
    row("  its flight (s)", "phase_flight_s", "{:.2f}", inverse=True)
    row("  after the flight: derive, close, exit (s)", "phase_after_s", "{:.2f}", inverse=True)
    row("  records whose JSON the precoder made", "derive_precoded")
    row("replay of a 10 s window: first frame (s)", "replay_first_frame_s", "{:.2f}",
        inverse=True)
    row("  its sending time / (10 s / speed 2)", "replay_pace", "{:.2f}")
    for name in ("now", "today"):
        if f"{name}:loop_vehicle" not in f:
            continue
        rec, off = f[f"{name}:loop_vehicle"]["median"], f[f"{name}:loop_off"]["median"]
        run_s = f[f"{name}:run_flight_s"]["median"]
        pc = f.get(f"{name}:recording_cost_paired")
        paired = "" if pc is None else (
            f" (paired by round: {100 * pc['median']:.1f} % [{100 * pc['min']:.1f}.."
            f"{100 * pc['max']:.1f}])")
        lines.append(f"  {name}: loop x{rec / 1000:.1f} real time recorded, x{off / 1000:.1f} "
                     f"unrecorded, recording costs {100 * (1 - rec / off):.1f} %{paired}, loop/raw rt "
                     f"{rec / raw:.3f}; PX4 250 Hz x{f[f'{name}:px4_250hz_loop']['median'] / 1000:.1f}; "
                     f"whole run x{dur / run_s:.2f} real time")
    if res.get("retries"):
        lines.append(f"flights flown again after a failure: {len(res['retries'])} "
                     f"({res['retries'][0]})")
    lines.append(f"whole {dur:g} s run per --spin-us (both processes), this tree, s: " + ", ".join(
        f"{spin:g} us {cell(f'spin:{spin:g}:run_flight_s', '{:.2f}')}" for spin in WHOLE_RUN_SPINS
        if f"spin:{spin:g}:run_flight_s" in f))
    lines.append("spin policy (vehicle/controller), this tree, steps/s: unrecorded | recorded")
    for pol in SPIN_POLICIES:
        lines.append(f"  {pol:<20} {cell(f'spin:{pol}:off'):>24} | "
                     f"{cell(f'spin:{pol}:vehicle'):>24}")
    return "\n".join(lines)


# -- issue 16: where one lockstep step's time goes, per process (--only profile) -------------
PROFILE_KINDS = {   # cProfile's names of the calls that are not our Python
    "wait": ("select.select", "posix.sched_yield"),
    "send": ("'sendto' of '_socket.socket'", "'sendall' of '_socket.socket'",
             "'send' of '_socket.socket'"),
    "recv": ("'recvfrom' of '_socket.socket'", "'recv' of '_socket.socket'",
             "'recv_into' of '_socket.socket'", "'recvfrom_into' of '_socket.socket'"),
}


def _profile_split(path: Path, steps: int) -> dict:
    """One node's cProfile statistics -> µs per step waiting, in the socket calls, and in
    everything else (the codec, the shell, the compiled steps: 'python')."""
    import pstats
    st = pstats.Stats(str(path)).stats
    out = {k: 0.0 for k in PROFILE_KINDS}
    calls = {k: 0 for k in PROFILE_KINDS}
    total = 0.0
    for (_file, _line, name), (_cc, nc, tt, _ct, _callers) in st.items():
        total += tt
        for kind, names in PROFILE_KINDS.items():
            if any(n in name for n in names):
                out[kind] += tt
                calls[kind] += nc
    res = {f"{k}_us": v / steps * 1e6 for k, v in out.items()}
    res["python_us"] = (total - sum(out.values())) / steps * 1e6
    res["total_us"] = total / steps * 1e6
    res.update({f"{k}_calls_per_step": calls[k] / steps for k in ("send", "recv")})
    return res


def profile_figures(work: Path, steps: int, rounds: int) -> dict:
    """Figure 16: one lockstep step's wall time split per process (the vehicle, the
    controller), from cProfile over the flight loop only (``QUADFTC_PROFILE``, link/node.py),
    for each spin policy, recorded; beside the same flight unprofiled and the raw round trip.
    cProfile's own cost lands in 'python' (roughly doubles it): read the socket calls and the
    waits as measured, the Python share as an upper bound."""
    res = {"steps": steps, "raw_udp_spin": raw_udp_round_trip(2.0, spin=True),
           "raw_udp_block": raw_udp_round_trip(2.0), "policies": {}}
    _warm(None)
    for name, spin in (("block", 0.0), ("spin200", 200.0), ("spin5ms", 5000.0)):
        rows = []
        for r in range(rounds):
            d = work / f"prof-{name}-{r}"
            d.mkdir(parents=True)
            argv = [SCENARIO.stem, "--law", LAW, "--steps", str(steps), "--no-report",
                    "--quiet", "--spin-us", repr(spin)]
            plain = whole_run(argv, None, work / f"plain-{name}-{r}")
            whole_run(argv, None, work / f"prof-out-{name}-{r}", {"QUADFTC_PROFILE": str(d)})
            split = {f.name.split("-")[0]: _profile_split(f, steps) for f in d.glob("*.pstats")}
            rows.append({"split": split, "plain_wall_s": plain["wall_s"]})
        res["policies"][name] = rows
    return res


def profile_table(res: dict) -> str:
    lines = [f"figure 16: one lockstep step, µs per step per process (cProfile over the loop; "
             f"{res['steps']} steps, median of {len(next(iter(res['policies'].values())))} "
             "rounds)",
             f"  raw UDP round trip: spinning {res['raw_udp_spin']['us_per_round_trip']:.1f} µs,"
             f" blocking {res['raw_udp_block']['us_per_round_trip']:.1f} µs",
             f"  {'policy':<9} {'process':<11} {'wait':>8} {'sendto':>8} {'recvfrom':>9} "
             f"{'python':>8} {'total':>8} {'sends/step':>10}"]
    for name, rows in res["policies"].items():
        for proc in ("vehicle", "controller"):
            cells = [r["split"][proc] for r in rows if proc in r["split"]]
            if not cells:
                continue

            def med(k):
                return _median_spread([c[k] for c in cells])["median"]
            lines.append(f"  {name:<9} {proc:<11} {med('wait_us'):8.1f} {med('send_us'):8.1f} "
                         f"{med('recv_us'):9.1f} {med('python_us'):8.1f} {med('total_us'):8.1f} "
                         f"{med('send_calls_per_step'):10.2f}")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--json", metavar="OUT", help="also write the figures as JSON")
    ap.add_argument("--quick", action="store_true", help="tiny configuration (for the tests)")
    ap.add_argument("--baseline", default=BASELINE,
                    help=f"commit whose source is 'today' (default {BASELINE}; 'none' to skip)")
    ap.add_argument("--sensors-baseline", default=SENSORS_BASELINE,
                    help="commit whose plain-Python sensor model and filter are figure 12's "
                         f"baseline (default {SENSORS_BASELINE}; 'none' to skip)")
    ap.add_argument("--flight-child", metavar="SPEC", help=argparse.SUPPRESS)
    ap.add_argument("--only", choices=("run", "profile"), default=None,
                    help="run: only issue 16's figures (a whole quadftc run from command to "
                         "exit, the flight loop, the raw round trip, PX4 at 250 Hz, the spin "
                         "policies; a few minutes); profile: figure 16, one lockstep step's time "
                         "per process (waits, socket calls, the rest), per spin policy")
    ap.add_argument("--rounds", type=int, default=3, help="--only run/profile: rounds per figure")
    ap.add_argument("--loop-steps", type=int, default=None,
                    help="--only run/profile: steps of each loop-rate flight (default 20000)")
    ap.add_argument("--flight-steps", type=int, default=None,
                    help="--only run: steps of the whole-run flight (default: all 100 s)")
    ap.add_argument("--run-baseline", default=RUN_BASELINE,
                    help=f"--only run: commit whose source is 'today' (default {RUN_BASELINE})")
    a = ap.parse_args(argv)
    if a.flight_child:
        print(json.dumps(flight_child(json.loads(a.flight_child))))
        return 0
    if a.only == "profile":
        with tempfile.TemporaryDirectory(prefix="quadftc-bench-") as tmp:
            res = {"machine": machine(), "load_before": os.getloadavg(),
                   "profile": profile_figures(Path(tmp), a.loop_steps or 20000,
                                              max(1, a.rounds))}
            res["load_after"] = os.getloadavg()
        print(profile_table(res["profile"]))
        print(f"  load average before {res['load_before'][0]:.2f}, after "
              f"{res['load_after'][0]:.2f} ({os.cpu_count()} CPUs)")
        if a.json:
            Path(a.json).write_text(json.dumps(res, indent=2))
        return 0
    if a.only == "run":
        with tempfile.TemporaryDirectory(prefix="quadftc-bench-") as tmp:
            res = {"machine": machine(), "quick": a.quick,
                   "run": run_figures(Path(tmp), max(1, a.rounds), a.quick, a.run_baseline,
                                      a.loop_steps, a.flight_steps)}
        print(run_table(res["run"]))
        if a.json:
            Path(a.json).write_text(json.dumps(res, indent=2))
        return 0
    q = a.quick
    t_start = time.perf_counter()
    res = {"machine": machine(), "quick": q}
    stages = res["stages_s"] = []

    def stage(name, fn, *args, **kw):
        t0 = time.perf_counter()
        print(f"[bench] {name} ...", file=sys.stderr, flush=True)
        res[name] = fn(*args, **kw)
        stages.append((name, time.perf_counter() - t0))
        return res[name]

    with tempfile.TemporaryDirectory(prefix="quadftc-bench-") as tmp:
        work = Path(tmp)
        stage("raw_udp", raw_udp_round_trip, 0.3 if q else 2.0)
        stage("raw_udp_spin", raw_udp_round_trip, 0.3 if q else 2.0, spin=True)
        base = None if a.baseline == "none" else extract_baseline(a.baseline, work)
        res["baseline"] = a.baseline if base is not None else None
        stage("compile", compile_figures, work, base, 1 if q else 3, cold=not q)
        stage("in_process", in_process, 0.5 if q else 100.0)
        stage("controller", controller_steps, 300 if q else 20000)
        stage("compiled", compiled_steps, 300 if q else 20000)
        stage("jit_off", other_source, ROOT, {"in_process": 0.2 if q else 2.0,
                                               "controller": 100 if q else 2000}, True)
        if base is not None:
            stage("today", other_source, base, {"in_process": 0.5 if q else 20.0,
                                                "controller": 300 if q else 20000})
        stage("rigid_body", rigid_body_figures, 300 if q else 20000, 0.5 if q else 100.0)
        stage("sensors", sensor_steps, 300 if q else 20000)
        sbase = None if a.sensors_baseline == "none" else \
            extract_baseline(a.sensors_baseline, work)
        if sbase is not None:
            stage("sensors_before", lambda: other_source(
                sbase, {"sensors": 300 if q else 20000})["sensors"])
        stage("mcap", mcap_figures, 600 if q else 50000)
        full = SCENARIO
        steps = 400 if q else None          # None: the whole 100 s
        stage("lockstep_recorded", lockstep, full, work, "vehicle", steps, report=True)
        stage("lockstep_unrecorded", lockstep, full, work, "off", steps)
        if base is not None:
            t0 = time.perf_counter()
            print("[bench] lockstep today ...", file=sys.stderr, flush=True)
            res["today"]["lockstep_recorded"] = lockstep(full, work, "vehicle", steps,
                                                         source=base)
            res["today"]["lockstep_unrecorded"] = lockstep(full, work, "off", steps, source=base)
            stages.append(("lockstep_today", time.perf_counter() - t0))
        # one thing changed back at a time, short flights, each right after a reference flight
        # of the current code (the pair sees the same machine)
        ab = 400 if q else 10000
        for key, kw in (("pymavlink", dict(codec="pymavlink")), ("full", dict(record="full")),
                        ("nospin", dict(spin_us=0.0))):
            t0 = time.perf_counter()
            print(f"[bench] A/B {key} ...", file=sys.stderr, flush=True)
            ref = lockstep(full, work, "vehicle", ab)
            var = lockstep(full, work, kw.pop("record", "vehicle"), ab, **kw)
            res[f"ab_{key}"] = {"before": var, "now": ref}
            stages.append((f"ab_{key}", time.perf_counter() - t0))
        stage("realtime", realtime_pace, full, work, 1.0 if q else 10.0)
        foxglove_figures(res, stages, full, work, ab, pairs=1 if q else 2)
        # 11 fault campaigns: local pool vs Dask (sized from (4): about 20 s of work each)
        stage("campaign", campaign_figures, q, res["in_process"]["real_time_factor"])
        # memory: a 1-minute flight and a long one, recording on
        short_s = 1.0 if q else 60.0
        rtf = res["lockstep_recorded"]["real_time_factor"]
        left = BUDGET_S - (time.perf_counter() - t_start) - short_s / max(rtf, 0.1) - 10.0
        long_s = 2.0 if q else max(2 * short_s, min(600.0, round(left * rtf * 0.7 / 10) * 10))
        t0 = time.perf_counter()
        print(f"[bench] memory: {short_s:g} s vs {long_s:g} s of flight ...", file=sys.stderr,
              flush=True)
        long_path = scenario_copy(max(long_s, 60.0), work)   # the faults (22, 52 s) fit
        res["memory"] = {"short": lockstep(long_path, work, "vehicle", int(short_s * 1000)),
                         "long": lockstep(long_path, work, "vehicle", int(long_s * 1000))}
        res["memory"]["short"]["sim_s"] = short_s
        res["memory"]["long"]["sim_s"] = long_s
        stages.append(("memory", time.perf_counter() - t0))
    res["total_s"] = time.perf_counter() - t_start
    stages.append(("total", res["total_s"]))
    print(table(res))
    if a.json:
        Path(a.json).write_text(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
