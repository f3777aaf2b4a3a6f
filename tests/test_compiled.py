"""The compiled flight core against the same source run as plain Python (NUMBA_DISABLE_JIT=1),
determinism, and refusal of what compiled code must never be handed."""
import math
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from quadftc_sitl.controllers import LAWS, AxisModel, make_law
from quadftc_sitl.core.faults import FaultEvent, FaultSchedule
from quadftc_sitl.scenario import DEFAULT_SCENARIO, load_scenario
from quadftc_sitl.sim import simulate

REPO = Path(__file__).resolve().parents[1]
STEPS = 1500   # 1.5 s: the reaching phase and two faults (moved to 0.5 s and 1.0 s)

FLY = """
import json, sys
from dataclasses import replace
import numpy as np
from quadftc_sitl.core.faults import FaultEvent, FaultSchedule
from quadftc_sitl.scenario import DEFAULT_SCENARIO, load_scenario
from quadftc_sitl.sim import simulate
sc = load_scenario(DEFAULT_SCENARIO)
sc = replace(sc, faults=FaultSchedule((FaultEvent(0.5, 4, 0.2), FaultEvent(1.0, 3, 0.25))))
log = simulate(sc, sys.argv[1], steps=int(sys.argv[2]))
np.save(sys.argv[3], np.concatenate([log.attitude, log.motors, log.internals["s"]], axis=1))
"""


def scenario2_early_faults():
    """Scenario 2 (mismatch, disturbance, motor 4 then motor 3 losing effectiveness) with its
    faults moved into the first 1.5 s, so a short flight sees them."""
    sc = load_scenario(DEFAULT_SCENARIO)
    return replace(sc, faults=FaultSchedule((FaultEvent(0.5, 4, 0.2),
                                             FaultEvent(1.0, 3, 0.25))))


@pytest.mark.parametrize("law", ["nn_anftsmc", "smc"])
def test_compiled_equals_plain_python(tmp_path, law):
    """The same source, compiled and under NUMBA_DISABLE_JIT=1 (another process): the same
    scenario-2 trajectory within 1e-9 rad (compiled code may not round like the interpreter's
    math calls in the last bit; anything more would be a second, different model)."""
    out = tmp_path / "plain.npy"
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    r = subprocess.run([sys.executable, "-c", FLY, law, str(STEPS), str(out)], env=env,
                       capture_output=True, text=True, timeout=300, cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert "compiling" not in r.stderr      # nothing to compile with the JIT off
    plain = np.load(out)
    log = simulate(scenario2_early_faults(), law, steps=STEPS)
    comp = np.concatenate([log.attitude, log.motors, log.internals["s"]], axis=1)
    assert plain.shape == comp.shape == (STEPS, 10)
    assert np.max(np.abs(plain[:, :3] - comp[:, :3])) <= 1e-9
    assert np.max(np.abs(plain[:, 3:7] - comp[:, 3:7])) <= 1e-6    # motor units ~500
    assert np.max(np.abs(comp[:, :3])) > 0.05                      # it did fly a manoeuvre
    assert log.losses[600, 3] == 0.2 and log.losses[1200, 2] == 0.25


def test_two_runs_bit_identical():
    sc = scenario2_early_faults()
    a, b = simulate(sc, "nn_anftsmc", steps=STEPS), simulate(sc, "nn_anftsmc", steps=STEPS)
    assert np.array_equal(a.attitude, b.attitude) and np.array_equal(a.motors, b.motors)
    for k in a.internals:
        assert np.array_equal(a.internals[k], b.internals[k])


@pytest.mark.parametrize("name", list(LAWS))
def test_law_refuses_non_finite_inputs(vehicle, name):
    law = make_law(name, AxisModel.of(vehicle.inertia_kg_m2, vehicle.drag[3:]), 0.001)
    before = law.internals()
    for bad in (math.nan, math.inf, -math.inf):
        with pytest.raises(ValueError):
            law.update(0.0, (bad, 0.0, 0.0), (0.0,) * 3, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3)
        with pytest.raises(ValueError):
            law.update(0.0, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3, (0.0,) * 3, (0.0, bad, 0.0))
    assert law.internals() == before      # nothing reached the compiled step


def test_wire_never_sends_nan_motor():
    from quadftc_sitl.core import wire
    c = wire.encode_motors((math.nan, -1.0, 2000.0, 600.0), 0.0, 1200.0)
    assert c[:4] == (0.0, 0.0, 1.0, 0.5)


def test_wire_rounds_like_python():
    """Integer fields: round half to even like Python's round(), then clamp (int16 / int32)."""
    from quadftc_sitl.core import wire
    s = [0.0] * 12
    for v, want in ((0.125, 12), (0.135, 14), (-0.125, -12), (400.0, 32767), (-400.0, -32768)):
        s[6] = v   # x' in m/s -> vx in cm/s
        assert wire.encode_state(0, s).vx == max(-32768, min(32767, round(v * 100))) == want


LAYERING = """
import sys
import quadftc_sitl.core.dynamics, quadftc_sitl.core.faults, quadftc_sitl.core.plant
import quadftc_sitl.core.reference, quadftc_sitl.core.vehicle, quadftc_sitl.core.wire
import quadftc_sitl.core.sensors
bad = [m for m in sys.modules if m.startswith(("quadftc_sitl.controllers", "quadftc_sitl.scenario",
                                               "quadftc_sitl.sim", "quadftc_sitl.config",
                                               "quadftc_sitl.vehicle_file", "quadftc_sitl.link"))]
print(",".join(bad))
"""


def test_core_imports_nothing_above_it():
    """core/ (plant, wire, mixer, faults) imports neither the laws, nor the scenario and file
    layers, nor the link: the assembly is quadftc_sitl/sim.py."""
    r = subprocess.run([sys.executable, "-c", LAYERING], capture_output=True, text=True,
                       timeout=120, cwd=REPO)
    assert r.returncode == 0, r.stderr
    assert r.stdout.strip() == ""


def test_compiled_once_per_argument_type_not_per_constant():
    """core/jit.py's njit: a compiled caller passing constants (module constants, literals)
    gets one specialisation of the callee per argument type, as a call from Python does; numba's
    own dispatcher compiles one per constant value (record_into was compiled six times)."""
    import numba
    from numba.core.registry import CPUDispatcher

    from quadftc_sitl.core.jit import JIT_DISABLED, njit
    if JIT_DISABLED:
        pytest.skip("plain Python: nothing is compiled")
    K = 7

    @njit(cache=False)
    def put(buf, k, v):
        buf[k] = v

    @njit(cache=False)
    def caller(buf):
        put(buf, 0, 1)
        put(buf, 1, K)
        put(buf, 2, 2)

    buf = np.zeros(4, np.int64)
    caller(buf)
    put(buf, 3, 3)
    assert buf.tolist() == [1, 7, 2, 3]
    assert len(put.signatures) == 1, put.signatures

    @numba.njit(cache=False)
    def put_numba(buf, k, v):
        buf[k] = v

    @numba.njit(cache=False)
    def caller_numba(buf):
        put_numba(buf, 0, 1)
        put_numba(buf, 1, 2)

    caller_numba(buf)
    assert isinstance(put_numba, CPUDispatcher) and len(put_numba.signatures) == 2, \
        "numba's dispatcher no longer specialises on constants: core/jit.py's _Dispatcher can go"


COLD = """
import sys
from quadftc_sitl import sim
sim._warm_up(processes=int(sys.argv[1]))
"""

COMPILES = """
from numba.core import event
n = []
class Count(event.Listener):
    def on_start(self, e):
        n.append(e.data["dispatcher"].py_func.__qualname__)
    def on_end(self, e):
        pass
event.register("numba:compile", Count())
from quadftc_sitl import sim
sim._warm_up(processes=1)
print(sorted(set(n)))
"""


@pytest.mark.slow
def test_cold_compile_in_two_processes_fills_the_cache(tmp_path):
    """sim._warm_up's two processes (each compiling its part into one fresh cache at once)
    leave a cache from which every compiled function loads: the whole warm-up again in one
    process compiles nothing, and every law flies from it bit for bit as from the usual
    cache."""
    if os.environ.get("NUMBA_DISABLE_JIT", "0") not in ("", "0"):
        pytest.skip("plain Python: nothing is compiled")
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "cache"))
    subprocess.run([sys.executable, "-c", COLD, "2"], env=env, check=True, timeout=600)
    p = subprocess.run([sys.executable, "-c", COMPILES], env=env, check=True, timeout=600,
                       capture_output=True, text=True)
    compiled = [q for q in eval(p.stdout.strip().splitlines()[-1])
                if not q.startswith(("ol_", "_ol_", "impl"))]   # numba's own, never cached
    assert compiled == [], compiled
    sc = scenario2_early_faults()
    for law in LAWS:
        out = tmp_path / f"{law}.npy"
        subprocess.run([sys.executable, "-c", FLY, law, "300", str(out)], env=env, check=True,
                       timeout=300)
        log = simulate(sc, law, steps=300)
        here = np.concatenate([log.attitude, log.motors, log.internals["s"]], axis=1)
        assert np.array_equal(np.load(out), here), law


def test_idle_cpus_sees_a_busy_core():
    """The cold compile's choice of one or two processes reads the machine's idle CPUs from a
    short /proc/stat sample: a process spinning on a core takes (about) one off it."""
    import time

    from quadftc_sitl.sim import _idle_cpus
    n = os.cpu_count() or 1
    idle = _idle_cpus()
    if idle is None:
        pytest.skip("no /proc/stat here")
    assert 0.0 <= idle <= n + 1e-9
    burner = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        time.sleep(0.3)   # started and spinning
        busy = _idle_cpus(0.5)
    finally:
        burner.kill()
        burner.wait()
    assert busy <= n - 0.7, (busy, n)
