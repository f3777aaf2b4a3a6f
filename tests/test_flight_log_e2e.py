"""The flight log end to end, on real `quadftc run` flights (two processes, UDP on 127.0.0.1):
the report from the logs alone equals the live run's, and a SIGKILLed run is recovered."""
import json
import signal
import subprocess
import sys
import time

import pytest

from _sitl import quadftc_imports, write_scenario
from quadftc_sitl import cli
from quadftc_sitl.recording.logtools import LogError, check

pytestmark = pytest.mark.slow

def _scenario(tmp_path, duration):
    """The shared short scenario with its fault at 5.5 s (the comparison skips the first 5 s)."""
    return write_scenario(tmp_path, duration=duration, fault_t=5.5, name="e2e.toml")


def test_report_from_logs_equals_live_run(tmp_path, capsys):
    """6.5 s flights (the comparison skips the first 5 s), a fault at 5.5 s, two laws."""
    sc = _scenario(tmp_path, 6.5)
    out = tmp_path / "flights"
    assert cli.main(["run", str(sc), "--law", "smc,nn_anftsmc", "--out", str(out),
                     "--gcs", "none", "--quiet"]) == 0
    live = json.loads((out / "robust" / "comparison.json").read_text())
    mcaps = [out / "robust" / "smc.mcap", out / "robust" / "nn_anftsmc.mcap"]
    capsys.readouterr()   # the run's own table
    assert cli.main(["report", *map(str, mcaps), "--json", str(tmp_path / "r.json")]) == 0
    from_logs = json.loads((tmp_path / "r.json").read_text())
    table = capsys.readouterr().out
    assert set(live["laws"]) == {"smc", "nn_anftsmc"}
    assert from_logs["laws"] == live["laws"]
    assert from_logs["onsets"] == live["onsets"] == [5.5]
    # and the numbers are real: the post-fault window has a finite RMSE for both laws
    for law in ("smc", "nn_anftsmc"):
        post = live["laws"][law]["windows"][-1]["rmse"]
        assert all(v is not None and v > 0 for v in post), (law, post)
    # the same report in a fresh interpreter loads no compiler and no law (and says the same)
    r, code, compiled = quadftc_imports("report", *mcaps, "--json", tmp_path / "r.json")
    assert code == 0, r.stderr
    assert compiled == [], compiled
    assert r.stdout == table
    assert json.loads((tmp_path / "r.json").read_text()) == from_logs
    # and the other flight-log commands that need none
    for argv in (["log", "check", mcaps[0]], ["export", mcaps[0], "--csv", tmp_path / "csv",
                                               "--tlog", tmp_path / "smc.tlog"]):
        r, code, compiled = quadftc_imports(*argv)
        assert code == 0 and compiled == [], (argv, code, compiled, r.stderr[-500:])
    assert len(list((tmp_path / "csv").glob("*.csv"))) > 3


def test_sigkilled_run_is_recovered(tmp_path):
    """SIGKILL `quadftc run` mid-flight: the children go with it, the file is unfinished but
    everything up to the last flush (<= ~1 s of wall time) is recovered into a complete file."""
    sc = _scenario(tmp_path, 100.0)
    out = tmp_path / "flights"
    proc = subprocess.Popen([sys.executable, "-m", "quadftc_sitl.cli", "run", str(sc), "--law",
                             "smc", "--out", str(out), "--gcs", "none", "--quiet",
                             "--no-report"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    mcap = out / "robust" / "smc.mcap"
    # while flying the records go to the flight's spool (recording/spool.py), raw
    spooled = out / "robust" / "smc.mcap.spool" / "vehicle.rec"
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and (not spooled.exists()
                                           or spooled.stat().st_size < 300_000):
        time.sleep(0.1)
    size = mcap.stat().st_size
    while time.monotonic() < deadline and mcap.stat().st_size < size + 200_000:
        time.sleep(0.05)  # a few more chunks written: it is flying, not stuck at the start
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=10)
    assert mcap.exists() and spooled.stat().st_size >= 300_000
    with pytest.raises(LogError):
        check(mcap)   # unfinished: no summary, no footer
    rc = cli.main(["log", "check", str(mcap)])
    assert rc == 1    # unfinished but readable
    rec = tmp_path / "recovered.mcap"
    assert cli.main(["log", "recover", str(mcap), "-o", str(rec)]) == 0
    res = check(rec)
    assert res.complete and res.indexed
    counts = res.channel_counts
    steps = counts.get("/controller/internals", 0)
    assert steps >= 1000, counts          # seconds of simulated flight survived
    # the vehicle's frames and the controller's rows come in two streams, each flushed on its
    # own (64 KiB or 20 ms), so at the kill either may be up to a few hundred steps ahead
    assert abs(counts.get("/sim/tx/HIL_STATE_QUATERNION", 0) - steps) <= 500, counts
    assert abs(counts.get("/sim/rx/HIL_ACTUATOR_CONTROLS", 0) - steps) <= 500, counts
    # the children did not outlive the killed run (parent-death handling: they check every
    # 0.5 s and exit on their own; waited for, not timed, so a loaded machine does not fail it)
    deadline = time.monotonic() + 10
    while True:
        ps = subprocess.run(["pgrep", "-f", str(sc)], capture_output=True, text=True)
        if ps.stdout.strip() == "" or time.monotonic() > deadline:
            break
        time.sleep(0.1)
    assert ps.stdout.strip() == "", ps.stdout


def test_quadftc_topics_have_schemas_that_validate(tmp_path):
    """/controller/internals and /vehicle/faults carry a JSON Schema (Foxglove plots
    `/controller/internals.s[0]` from it) and every message of a real flight validates."""
    import jsonschema
    from mcap.reader import make_reader
    sc = _scenario(tmp_path, 6.0)
    out = tmp_path / "flights"
    assert cli.main(["run", str(sc), "--law", "nn_anftsmc", "--out", str(out), "--gcs", "none",
                     "--quiet", "--no-report", "--steps", "600"]) == 0
    seen = {}
    with open(out / "robust" / "nn_anftsmc.mcap", "rb") as f:
        for schema, ch, msg in make_reader(f).iter_messages(
                topics=["/controller/internals", "/vehicle/faults"]):
            assert schema is not None and schema.encoding == "jsonschema", ch.topic
            js = json.loads(schema.data)
            jsonschema.validate(json.loads(msg.data), js)
            seen[ch.topic] = seen.get(ch.topic, 0) + 1
            assert js["properties"]["t_s"]["type"] == "number"
    assert seen["/controller/internals"] == 600 and seen["/vehicle/faults"] >= 1
