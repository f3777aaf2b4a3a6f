"""Bring your own law: the worked example of docs/own_law.md (plain Python, outside the package)
flies in process and over MAVLink (real processes, UDP on 127.0.0.1), bit for bit the same; an
installed package's entry point names a law too; bad specs are refused clearly."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from quadftc_sitl.controllers import ENTRY_POINT_GROUP, LawError, law_class
from quadftc_sitl.scenario import load_scenario
from quadftc_sitl.sim import simulate

REPO = Path(__file__).resolve().parents[1]
EXAMPLES = REPO / "docs" / "examples"
SPEC = "my_pid_law:ComputedTorquePID"


@pytest.fixture
def examples_on_path(monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))
    old = os.environ.get("PYTHONPATH")
    monkeypatch.setenv("PYTHONPATH", str(EXAMPLES) + (os.pathsep + old if old else ""))


@pytest.mark.slow
def test_own_law_in_process_and_over_udp(examples_on_path, tmp_path):
    from _sitl import scenario_text
    from test_link_lockstep import FAULTS
    from quadftc_sitl.app.run import run_flights
    path = tmp_path / "own.toml"
    path.write_text(scenario_text("linktest", 1.0, FAULTS))
    sc = load_scenario(path)
    log = simulate(sc, SPEC)
    assert log.law == "ct_pid" and log.attitude.shape == (1000, 3)
    assert set(log.internals) == {"s", "e_int"}
    # The example puts its three poles at -20 rad/s: from the 0.13 rad initial pitch error, the
    # model's error at 0.3 s is 0.13 (1 + 6 + 18) e^-6 = 0.008 rad; allow 0.02 for the 10 %
    # inertia mismatch and d_k. After the faults at 0.5 s (motors 4 and 2): bounded, and the
    # integral brings it back within 0.03 rad by 0.7 s.
    err = np.abs(log.error)
    assert np.isfinite(log.attitude).all()
    assert err[300:500].max() < 0.02
    assert err[500:].max() < 0.1
    assert err[700:800].max() < 0.03
    r = run_flights(str(path), [SPEC], out=str(tmp_path / "out"), gcs="none", quiet=True,
                    progress=False, report=False)
    udp = r["logs"][SPEC]
    assert np.array_equal(udp.attitude, log.attitude)
    assert np.array_equal(udp.motors, log.motors)
    assert np.array_equal(udp.internals["s"], log.internals["s"])


def test_entry_point_names_a_law(examples_on_path, tmp_path, monkeypatch):
    """An installed distribution declaring [quadftc_sitl.laws] ct_pid = my_pid_law:... (a real
    dist-info directory on sys.path, which is what pip install writes)."""
    d = tmp_path / "my_laws-0.1.dist-info"
    d.mkdir()
    (d / "METADATA").write_text("Metadata-Version: 2.1\nName: my-laws\nVersion: 0.1\n")
    (d / "entry_points.txt").write_text(f"[{ENTRY_POINT_GROUP}]\nct_pid = {SPEC}\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    cls = law_class("ct_pid")
    assert cls.__name__ == "ComputedTorquePID" and cls.title == "CT-PID"


@pytest.mark.parametrize("spec", ["no_such_law", "no_such_module:X", "json:dumps",
                                  "my_pid_law:Nope", "nocolon."])
def test_bad_law_refused(examples_on_path, spec):
    with pytest.raises(LawError):
        law_class(spec)


def test_controller_cli_refuses_unknown_law():
    r = subprocess.run([sys.executable, "-m", "quadftc_sitl.cli", "controller", "--law",
                        "no_such_module:Law"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "cannot import no_such_module" in r.stderr


def test_python_law_bad_output_refused(vehicle):
    """A plain-Python law returning the wrong thing gets a clear error, never reaches compiled
    code; NaN torques become 0 (no NaN at a motor)."""
    import math
    from quadftc_sitl.controllers import AttitudeLaw, AxisModel
    from quadftc_sitl.controllers.flight import FlightController
    from quadftc_sitl.core.reference import HoldReference
    from quadftc_sitl.core.wire import Observation

    class Bad(AttitudeLaw):
        name, title = "bad", "Bad"
        out = (1.0, 2.0)

        def reset(self):
            pass

        def update(self, *a):
            return self.out

        def internals(self):
            return {}

    law = Bad(AxisModel.of(vehicle.inertia_kg_m2, vehicle.drag[3:]), 0.001)
    fc = FlightController(law, vehicle, HoldReference((0.0, 0.0, 0.0), 10.0))
    obs = Observation(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 10.0, 0.0)
    for bad in ((1.0, 2.0), ("a", 1, 2), None, (1.0, 2.0, 3.0, 4.0)):
        law.out = bad
        with pytest.raises(ValueError, match="three torques"):
            fc.update(obs)
    law.out = (math.nan, math.inf, -math.inf)
    u = fc.update(obs)
    assert all(math.isfinite(v) for v in u)
    assert fc.last.torques == (0.0, 0.0, 0.0)   # non-finite torques are dropped, not clipped
