"""Metrics on synthetic logs with known answers; report(); a short end-to-end comparison."""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from quadftc_sitl.analysis import metrics  # noqa: E402
from quadftc_sitl.analysis.compare import fly, report  # noqa: E402
from quadftc_sitl.logrow import FlightLog  # noqa: E402
from quadftc_sitl.scenario import SCENARIO_DIR, load_scenario  # noqa: E402

DT = 0.001


def synth(err, motors=None, t_end=10.0, onsets=(), law="x"):
    t = np.arange(0.0, t_end + DT / 2, DT)
    e = np.column_stack([err(t)] * 3) if callable(err) else err
    u = np.full((len(t), 4), 500.0) if motors is None else motors(t)
    z = np.zeros((len(t), 3))
    return FlightLog(law, "synthetic", t, z + e, z, e, u, np.zeros((len(t), 4)), {},
                     list(onsets))


def test_rmse_of_sine():
    a, f = 0.02, 0.5
    log = synth(lambda t: a * np.sin(2 * np.pi * f * t), t_end=10.0)
    m = metrics.flight_metrics(log, skip_s=0.0)
    (w,) = m["windows"]
    assert w["label"] == "fault-free"
    for x in w["rmse"]:
        assert x == pytest.approx(a / math.sqrt(2), rel=1e-3)
    for x in w["max_abs"]:
        assert x == pytest.approx(a, rel=1e-6)


def test_windows_and_skip():
    ws = metrics.windows(100.0, [52.0, 22.0], skip_s=5.0)
    assert [(w.label, w.t0, w.t1) for w in ws] == [
        ("pre-fault", 5.0, 22.0), ("after t=22s", 22.0, 52.0), ("after t=52s", 52.0, 100.0)]
    # the skipped transient is not in the pre-fault numbers
    log = synth(lambda t: np.where(t < 5.0, 1.0, 0.001), t_end=20.0, onsets=[15.0])
    m = metrics.flight_metrics(log, skip_s=5.0)
    assert m["windows"][0]["max_abs"][0] == pytest.approx(0.001)


def test_recovery_time_of_decay():
    onset, tau, a, band = 2.0, 0.3, 0.1, 0.01
    err = lambda t: np.where(t < onset, 0.0, a * np.exp(-(t - onset) / tau))  # noqa: E731
    log = synth(err, t_end=8.0, onsets=[onset])
    m = metrics.flight_metrics(log, skip_s=0.0, band_rad=band)
    w = m["windows"][1]
    expect = tau * math.log(a / band)
    for r in w["recovery_s"]:
        assert r == pytest.approx(expect, abs=2 * DT)


def test_recovery_not_recovered_and_never_left():
    log = synth(lambda t: np.where(t < 2.0, 0.0, 0.05), t_end=5.0, onsets=[2.0])
    assert metrics.flight_metrics(log, skip_s=0.0)["windows"][1]["recovery_s"] == [None] * 3
    log = synth(lambda t: 0.001 * np.ones_like(t), t_end=5.0, onsets=[2.0])
    assert metrics.flight_metrics(log, skip_s=0.0)["windows"][1]["recovery_s"] == [0.0] * 3


def test_effort_known_answers():
    # motor 1 a square wave 500 +- 10 switching every 0.5 s, t = 0..10 s inclusive:
    # 20 jumps of 20 (at 0.5, 1.0, ..., 10.0 s) in 10 s -> 40 /s
    def u(t):
        out = np.full((len(t), 4), 500.0)
        out[:, 0] = 500.0 + 10.0 * np.where(np.floor(t / 0.5) % 2 == 0, 1.0, -1.0)
        return out
    log = synth(lambda t: 0 * t, motors=u, t_end=10.0)
    ef = metrics.effort(log.t, log.motors, 0.0, 1200.0)
    assert ef["tv_per_s"][0] == pytest.approx(20 * 20 / 10.0, rel=1e-3)
    assert ef["tv_per_s"][1:] == [0.0, 0.0, 0.0]
    assert ef["tv_per_s_total"] == pytest.approx(ef["tv_per_s"][0])
    assert ef["rms"][1] == pytest.approx(500.0)
    assert ef["rms_dev"][0] == pytest.approx(10.0, rel=1e-3)
    assert ef["sat_frac"] == 0.0


def test_report_json_and_figures(tmp_path):
    logs = {"a": synth(lambda t: 0.01 * np.sin(t), t_end=6.0, onsets=[3.0], law="a"),
            "b": synth(lambda t: 0.02 * np.sin(t), t_end=6.0, onsets=[3.0], law="b")}
    out = report(None, logs, tmp_path / "fig", tmp_path / "r.json", stream=None, skip_s=1.0)
    data = json.loads((tmp_path / "r.json").read_text())
    assert data["onsets"] == [3.0]
    assert data["laws"]["a"]["windows"] == out["laws"]["a"]["windows"]
    assert data["laws"]["a"] == json.loads(json.dumps(
        metrics.flight_metrics(logs["a"], [3.0], 1.0)
        | {"law": "a", "outcome": {"status": "ok", "reason": None, "t_loss_s": None}}))
    for p in out["figures"]:
        assert Path(p).stat().st_size > 1000


def _tumbling(t_end=6.0, t_flip=4.0):
    """Error small until ``t_flip``, then the roll runs away (a vehicle flipping)."""
    t = np.arange(0.0, t_end + DT / 2, DT)
    e = np.zeros((len(t), 3)) + 0.001
    e[:, 0] = np.where(t < t_flip, 0.001, 0.001 + 5.0 * (t - t_flip))
    z = np.zeros((len(t), 3))
    return FlightLog("lost", "synthetic", t, e.copy(), z, e, np.full((len(t), 4), 1200.0),
                     np.zeros((len(t), 4)), {}, [3.0])


def test_lost_law_table_says_when_and_why(tmp_path):
    """The campaigns' criteria judge the table's flights: a law that flipped the vehicle gets
    one line, "lost control at t = X s (reason)", and "lost" in every side-by-side column
    (never the "lowest" mark); the law that kept control gets its numbers."""
    import io
    from quadftc_sitl.analysis.outcome import judge
    from quadftc_sitl.analysis.outcome import Criteria
    logs = {"a": synth(lambda t: 0.01 * np.sin(t), t_end=6.0, onsets=[3.0], law="a"),
            "lost": _tumbling()}
    buf = io.StringIO()
    out = report(None, logs, tmp_path / "fig", tmp_path / "r.json", stream=buf, skip_s=1.0,
                 u_limits=(0.0, 1200.0))
    text = buf.getvalue()
    crit = Criteria(skip_s=1.0)
    status, reason, i = judge(logs["lost"], crit, [3.0])
    assert status == "lost" and reason.startswith("tilt")
    t_loss = float(logs["lost"].t[i])
    assert 4.19 < t_loss < 4.21   # |roll| = 1 rad at t = 4 + 0.999/5 s
    o = out["laws"]["lost"]["outcome"]
    assert o == {"status": "lost", "reason": reason, "t_loss_s": t_loss}
    assert out["laws"]["a"]["outcome"]["status"] == "ok"
    line = f"lost control at t = {t_loss:.3f} s ({reason})"
    assert text.count(line) == 2   # the law's table and the line under the side-by-side
    side = text.split("side by side:")[1]
    rows = [r for r in side.splitlines() if "mrad" in r or "1/s" in r]
    assert rows and all(r.split()[-1] == "lost" for r in rows)
    assert all("*" not in r.split()[-1] for r in rows)
    law_a = text.split("lost  [synthetic]")[0]
    assert "RMSE" in law_a and "pre-fault" in law_a
    data = json.loads((tmp_path / "r.json").read_text())
    assert data["laws"]["lost"]["outcome"]["status"] == "lost"
    assert data["criteria"] == {"skip_s": 1.0, "recovery_s": 3.0, "attitude_error_rad": 0.2,
                                "tilt_rad": 1.0, "degraded_tilt_rad": 0.5,
                                "degraded_tilt_max_rad": math.pi / 2, "altitude_band_m": 1.0,
                                "gyro_range_rad_s": math.radians(2000.0)}


def _short_scenario(tmp_path, fault_t=2.0, duration=10.0):
    """Scenario 1 shortened: only its first fault (M4 loses 20 %), moved to ``fault_t``."""
    src = (SCENARIO_DIR / "scenario1.toml").read_text()
    vehicle = (REPO / "vehicles" / "nguyen2020.toml").as_posix()
    src = src.replace("duration_s = 100.0", f"duration_s = {duration}")
    src = src.replace('vehicle = "../vehicles/nguyen2020.toml"', f'vehicle = "{vehicle}"')
    src = src.split("[[fault]]\nt_s = 52.0")[0].replace("t_s = 22.0", f"t_s = {fault_t}")
    p = tmp_path / "short.toml"
    p.write_text(src)
    sc = load_scenario(p)
    assert sc.faults.onsets() == [fault_t]
    return sc


def test_end_to_end_proposed_beats_smc_after_fault(tmp_path):
    """M4 -20 % at 2 s, 10 s in all, tuned gains: the proposed law's post-fault RMSE (mean of
    the three axes, and roll and pitch each) is below SMC's.

    Honest caveats, asserted too so they cannot drift silently: the proposed law's *peak* error
    right after the fault is larger than SMC's (its adaptation needs ~0.3 s to learn the
    ~70 rad/s² bias that SMC's high switching gain rejects at once); it wins on RMSE because SMC
    keeps a steady offset. On yaw SMC's RMSE is lower here (see docs/results.md)."""
    sc = _short_scenario(tmp_path)
    logs = fly(sc, ("nn_anftsmc", "smc"), "tuned", stream=None)
    out = report(sc, logs, None, None, stream=None, skip_s=1.0)
    pf = {k: np.array(metrics.post_fault_rmse(v)) for k, v in out["laws"].items()}
    assert np.isfinite(pf["nn_anftsmc"]).all() and np.isfinite(pf["smc"]).all()
    assert pf["nn_anftsmc"].mean() < pf["smc"].mean(), pf
    assert (pf["nn_anftsmc"][:2] < pf["smc"][:2]).all(), pf
    peak = {k: max(v["windows"][-1]["max_abs"]) for k, v in out["laws"].items()}
    assert peak["nn_anftsmc"] > peak["smc"], peak


def test_report_json_on_a_flight_shorter_than_the_skip(tmp_path, root):
    """A flight shorter than the pre-fault skip has empty windows: null in JSON, not a crash."""
    import json as _json
    from quadftc_sitl.analysis.compare import report
    from quadftc_sitl.sim import simulate
    from quadftc_sitl.scenario import load_scenario
    sc = load_scenario(root / "scenarios" / "nominal.toml")
    logs = {"smc": simulate(sc, "smc", steps=300)}
    out = tmp_path / "r.json"
    report(sc, logs, json_path=out, stream=None)
    data = _json.loads(out.read_text())
    assert "smc" in data["laws"]


def test_parallel_fly_equals_serial(root):
    import numpy as _np
    from quadftc_sitl.analysis.compare import fly
    from quadftc_sitl.scenario import load_scenario
    sc = load_scenario(root / "scenarios" / "scenario1.toml")
    a = fly(sc, ["smc", "nn_anftsmc"], steps=400, stream=None, jobs=1)
    b = fly(sc, ["smc", "nn_anftsmc"], steps=400, stream=None, jobs=2)
    assert list(b) == ["smc", "nn_anftsmc"]
    for k in a:
        assert _np.array_equal(a[k].attitude, b[k].attitude) and _np.array_equal(a[k].motors, b[k].motors)
