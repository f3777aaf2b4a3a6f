"""Two-process lockstep SITL (real processes, real UDP on 127.0.0.1): equals sim.simulate,
faults land at their step, two runs are identical, and the MCAP holds every frame both ways."""
import json

import numpy as np
import pytest

from quadftc_sitl.sim import simulate
from _sitl import channel_counts, metadata, read_topics, scenario_text
from quadftc_sitl.app.run import flight_counts, run_flights
from quadftc_sitl.scenario import load_scenario

# motor 4's fault ends mid-step: it takes effect on the first step starting at or after it
FAULTS = ((0.5, 4, 0.2, 0.8004), (0.5, 2, 0.1))


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    d = tmp_path_factory.mktemp("lockstep")
    path = d / "linktest.toml"
    path.write_text(scenario_text("linktest", 1.0, FAULTS))
    out = {}
    for run, record in (("a", "vehicle"), ("b", "full")):   # b: both ends of the sim link
        r = run_flights(str(path), ["nn_anftsmc"], out=str(d / run), gcs="none", quiet=True,
                        progress=False, report=False, record=record)
        out[run] = r
    return load_scenario(path), out


def test_matches_in_process_simulation(flights):
    sc, out = flights
    ref = simulate(sc, "nn_anftsmc")
    log = out["a"]["logs"]["nn_anftsmc"]
    assert log.attitude.shape == ref.attitude.shape == (1000, 3)
    assert np.max(np.abs(log.attitude - ref.attitude)) <= 1e-9
    # what we aim for, and get: the same functions in the same order, bit for bit
    assert np.array_equal(log.attitude, ref.attitude)
    assert np.array_equal(log.motors, ref.motors)
    assert np.array_equal(log.losses, ref.losses)
    for k in ref.internals:
        assert np.array_equal(log.internals[k], ref.internals[k]), k


def test_faults_land_at_their_step(flights):
    sc, out = flights
    log = out["a"]["logs"]["nn_anftsmc"]
    assert tuple(log.losses[499]) == (0.0, 0.0, 0.0, 0.0)
    assert tuple(log.losses[500]) == (0.0, 0.1, 0.0, 0.2)
    assert tuple(log.losses[800]) == (0.0, 0.1, 0.0, 0.2)     # 0.800 < 0.8004
    assert tuple(log.losses[801]) == (0.0, 0.1, 0.0, 0.0)
    mcap = out["a"]["results"]["nn_anftsmc"]["mcap"]
    recs = [d for _, d in read_topics(mcap, ["/vehicle/faults"])["/vehicle/faults"]]
    assert [(r["step"], r["loss"]) for r in recs] == [
        (0, [0, 0, 0, 0]), (500, [0, 0, 0, 0.2]), (500, [0, 0.1, 0, 0.2]), (801, [0, 0.1, 0, 0])]


def test_two_runs_identical(flights):
    _, out = flights
    a, b = out["a"]["logs"]["nn_anftsmc"], out["b"]["logs"]["nn_anftsmc"]
    for f in ("t", "attitude", "reference", "error", "motors", "losses"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f
    for k in a.internals:
        assert np.array_equal(a.internals[k], b.internals[k]), k


@pytest.mark.parametrize("run", ["a", "b"])
def test_mcap_holds_every_frame(flights, run):
    _, out = flights
    mcap = out[run]["results"]["nn_anftsmc"]["mcap"]
    counts = channel_counts(mcap)
    stats = {k: json.loads(v) for k, v in metadata(mcap)["quadftc.link.stats"].items()}
    reported = flight_counts(stats)
    raw = {t: n for t, n in counts.items() if t.endswith("/raw")}
    assert raw == reported
    # every frame sent on the sim link arrived: the vehicle's side is recorded, the
    # controller's counted (run b, --record full: recorded too); the driver link both ends
    both = flight_counts(stats, all_counted=True)
    assert both["/sim/tx/raw"] == both["/sim_ctl/rx/raw"]
    # (a controller HEARTBEAT may still be in flight when both processes stop)
    assert 0 <= both["/sim_ctl/tx/raw"] - both["/sim/rx/raw"] <= 1
    assert both["/cmd/tx/raw"] == both["/driver/rx/raw"]
    assert both["/cmd/rx/raw"] == both["/driver/tx/raw"]
    recorded = ("/sim/tx/raw", "/sim/rx/raw", "/cmd/rx/raw", "/cmd/tx/raw", "/driver/tx/raw",
                "/driver/rx/raw") + (("/sim_ctl/tx/raw", "/sim_ctl/rx/raw") if run == "b" else ())
    for t in recorded:
        assert raw.get(t, 0) > 0, t
    if run == "a":
        assert "/sim_ctl/tx/raw" not in raw and both["/sim_ctl/rx/raw"] >= 1000
    assert counts["/sim/tx/HIL_STATE_QUATERNION"] >= 1000
    assert counts["/controller/internals"] == 1000
    assert stats["vehicle"]["steps"] == 1000 and stats["controller"]["steps"] == 1000
    md = metadata(mcap)["quadftc.run"]
    assert md["law"] == "nn_anftsmc" and md["mode"] == "lockstep"
