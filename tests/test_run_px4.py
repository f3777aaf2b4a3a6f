"""``quadftc run --px4``: the PX4-mode pair (vehicle --px4 listening on a free TCP port,
controller --px4 connecting) driven through a scenario by the ground-station script, recorded
to MCAP like a UDP flight, the FlightLog rebuilt from it (real processes, real TCP/UDP on
127.0.0.1)."""
import json

import numpy as np
import pytest

from _sitl import channel_counts, metadata
from quadftc_sitl.app.run import flight_counts, run_flights
from quadftc_sitl.scenario import load_scenario
from quadftc_sitl.sim import simulate
from _sitl import scenario_text
from test_link_lockstep import FAULTS

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def px4_flights(tmp_path_factory):
    d = tmp_path_factory.mktemp("runpx4")
    path = d / "linktest.toml"
    path.write_text(scenario_text("linktest", 1.0, FAULTS))
    out = {}
    for state in ("truth", "estimate"):
        out[state] = run_flights(str(path), ["nn_anftsmc"], out=str(d / state), gcs="none",
                                 quiet=True, progress=False, report=False, px4=state)
    return load_scenario(path), out


@pytest.mark.parametrize("state", ["truth", "estimate"])
def test_flies_the_scenario_and_faults_land_on_their_step(px4_flights, state):
    sc, out = px4_flights
    log = out[state]["logs"]["nn_anftsmc"]
    assert len(log.t) == 1000
    # the fault schedule as MAVLink commands: on at 0.5 s (step 500), motor 4 off at 0.8004
    assert log.losses[499, 3] == 0.0 and log.losses[500, 3] == 0.2 and log.losses[500, 1] == 0.1
    assert log.losses[800, 3] == 0.2 and log.losses[801, 3] == 0.0
    injected = out[state]["results"]["nn_anftsmc"]["injected"]
    assert [e["step"] for e in injected] == [500, 500, 801]
    # the recorded attitude is the truth: close to the in-process flight of the same scenario
    # (the PX4 link's observation differs: altitude from its first sample, and the filter)
    ref = simulate(sc, "nn_anftsmc", steps=1000)
    tol = 2e-3 if state == "truth" else 2e-2
    assert np.max(np.abs(log.attitude - ref.attitude)) < tol
    assert np.max(np.abs(log.error[300:])) < 0.05     # after the reaching phase
    est = log.internals["estimate"]
    if state == "truth":
        np.testing.assert_allclose(est, log.attitude, atol=1e-6)   # float32 on the wire
    else:
        assert 0 < np.max(np.abs(est - log.attitude)) < 0.05


@pytest.mark.parametrize("state", ["truth", "estimate"])
def test_mcap_holds_every_tcp_frame(px4_flights, state):
    _, out = px4_flights
    mcap = out[state]["results"]["nn_anftsmc"]["mcap"]
    counts = channel_counts(mcap)
    stats = {k: json.loads(v) for k, v in metadata(mcap)["quadftc.link.stats"].items()}
    raw = {t: n for t, n in counts.items() if t.endswith("/raw")}
    assert raw == flight_counts(stats)
    both = flight_counts(stats, all_counted=True)
    assert both["/sim/tx/raw"] == both["/sim_ctl/rx/raw"]
    assert counts["/sim/tx/HIL_SENSOR"] == 1000 and counts["/sim/tx/HIL_STATE_QUATERNION"] == 1000
    assert counts["/sim/rx/HIL_ACTUATOR_CONTROLS"] >= 1000
    assert counts["/controller/internals"] == 1000
    assert stats["controller"]["mode"] == "px4" and stats["controller"]["state"] == state
    assert stats["controller"]["held"] == 0 and stats["vehicle"]["steps"] == 1000
    assert metadata(mcap)["quadftc.run"]["protocol"] == f"px4-tcp ({state})"


def test_refuses_realtime(tmp_path):
    from quadftc_sitl.cli import main
    assert main(["run", "--px4", "--realtime", "--steps", "10", "--out", str(tmp_path)]) == 2


def test_autopilot_exits_with_its_parent():
    """An autopilot whose parent died (a killed 'quadftc run') does not retry its connection
    forever: it exits, as the UDP controller does."""
    import os
    import subprocess
    import sys
    import time
    import socket
    with socket.socket() as s:   # a TCP port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    # the parent exits as soon as its child says READY (printed once its parent watch is set up
    # and before it first tries to connect): a wait on the child, not a guess at its start time
    spawn = ("import subprocess, sys; p = subprocess.Popen([sys.executable, '-m', "
             "'quadftc_sitl.cli', 'controller', '--law', 'smc', '--px4', "
             f"'tcp:127.0.0.1:{port}', '--quiet'], stdout=subprocess.PIPE, "
             "stderr=subprocess.DEVNULL, text=True); "
             "print(p.pid, p.stdout.readline().strip(), flush=True)")
    r = subprocess.run([sys.executable, "-c", spawn], capture_output=True, text=True, timeout=240)
    pid = int(r.stdout.split()[0])
    assert r.stdout.split()[1].startswith("READY"), r.stdout
    end = time.monotonic() + 20
    while time.monotonic() < end:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return
        time.sleep(0.1)
    os.kill(pid, 9)
    raise AssertionError("the autopilot outlived its parent by 20 s")
