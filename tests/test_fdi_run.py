"""The motor FDI and the supervisor through the whole SITL (issue 18): ``quadftc run
motor_loss_hover`` (its scenario file says ``[fdi] mode = "supervise"``) over UDP lockstep and
over PX4's TCP protocol, recorded; the rows' FDI fields, the STATUSTEXT naming the motor, the
Foxglove scene marking it, the report's table and figure, all from the MCAP (real processes,
real sockets on 127.0.0.1)."""
import argparse
import json
import subprocess
import sys

import numpy as np
import pytest

from _sitl import metadata, read_topics
from quadftc_sitl.app.run import Flight, run_flights
from quadftc_sitl.cliargs import UsageError, fdi_of
from quadftc_sitl.logrow import FDI_KEYS
from quadftc_sitl.recording.flightlog import load_flight

STEPS = 2300   # the fault at 2.0 s, 0.3 s flown past it


def _texts(mcap) -> list[str]:
    return [m["message"] for _, m in read_topics(mcap, ["/log"])["/log"]]


def _link_texts(mcap, topic="/sim/rx/STATUSTEXT") -> list[str]:
    """The STATUSTEXTs as the vehicle received them on the sim link, chunks joined."""
    out, parts = [], {}
    for _, m in read_topics(mcap, [topic])[topic]:
        if not m.get("id"):
            out.append(m["text"])
            continue
        parts.setdefault(m["id"], []).append(m["text"])
        if len(m["text"].encode()) < 50:
            out.append("".join(parts.pop(m["id"])))
    return out


@pytest.fixture(scope="module")
def udp_flight(tmp_path_factory):
    """The CLI as a user types it: no --fdi, the scenario's mode applies."""
    d = tmp_path_factory.mktemp("fdirun")
    r = subprocess.run([sys.executable, "-m", "quadftc_sitl.cli", "run", "motor_loss_hover",
                        "--law", "nn_anftsmc", "--preset", "paper", "--steps", str(STEPS),
                        "--gcs", "none", "--out", str(d), "--quiet", "--figures",
                        str(d / "fig")], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    return d / "motor_loss_hover" / "nn_anftsmc.mcap", r.stdout


@pytest.fixture(scope="module")
def px4_flight(tmp_path_factory):
    d = tmp_path_factory.mktemp("fdipx4")
    r = run_flights("motor_loss_hover", ["nn_anftsmc"], "paper", out=str(d), gcs="none",
                    steps=STEPS, quiet=True, progress=False, report=False, px4="estimate",
                    fdi="supervise")
    return r["results"]["nn_anftsmc"]["mcap"]


@pytest.fixture(scope="module")
def px4_fused_flight(tmp_path_factory):
    """--px4 with the autopilot's climb rate fused from the accelerometer and the GPS."""
    d = tmp_path_factory.mktemp("fdipx4fused")
    before = Flight.controller_args
    Flight.controller_args = ("--climb-source", "fused")
    try:
        r = run_flights("motor_loss_hover", ["nn_anftsmc"], "paper", out=str(d), gcs="none",
                        steps=STEPS, quiet=True, progress=False, report=False, px4="estimate",
                        fdi="supervise")
    finally:
        Flight.controller_args = before
    return r["results"]["nn_anftsmc"]["mcap"]


def _check_fdi_rows(mcap, max_delay_s):
    log, _, _ = load_flight(mcap)
    f = log.extra["fdi"]
    assert set(f) == set(FDI_KEYS)
    t = log.t
    pre, post = t < 2.0, t >= 2.0
    assert (f["fdi_motor"][pre] == 0).all() and (f["fdi_mode"][pre] == 0).all()
    assert np.abs(f["fdi_estimate"][pre]).max() < 0.25   # the detection threshold
    hit = np.flatnonzero(f["fdi_motor"] != 0)
    assert hit.size and f["fdi_motor"][hit[0]] == 1, "motor 1 declared"
    assert 0.0 < t[hit[0]] - 2.0 <= max_delay_s
    assert (f["fdi_motor"][hit[0]:] == 1).all()
    assert f["fdi_mode"][-1] == 2   # complete loss: past the bound, relaxed hover
    assert abs(f["fdi_onset_s"][-1] - 2.0) < max_delay_s
    # declared on its own estimate, past the 0.25 threshold
    assert f["fdi_estimate"][hit[0], 0] >= 0.25 and f["fdi_loss"][hit[0]] >= 0.25
    # the spin builds up about the thrust axis once the yaw is let go
    spin = np.linalg.norm(f["body_rates"], axis=1)
    assert spin[pre].max() < 0.5 < spin[-1]
    assert abs(f["altitude_m"][0] - 10.0) < 0.1 and f["altitude_m"][post].min() < 10.0
    return log


@pytest.mark.slow
def test_run_records_the_fdi_over_udp(udp_flight):
    mcap, stdout = udp_flight
    assert metadata(mcap)["quadftc.run"]["fdi"] == "supervise"
    _check_fdi_rows(mcap, 0.1)
    texts = _texts(mcap)
    assert any(x.startswith("FDI: motor 1 failed") for x in texts), texts
    assert any("relaxed hover" in x for x in texts)
    assert [x for x in _link_texts(mcap) if x.startswith("FDI")] == \
        [x for x in texts if x.startswith("FDI")]   # relayed as sent
    assert not any(x.startswith(f"FDI: motor {m} failed") for m in (2, 3, 4) for x in texts)
    # the per-motor estimates on the link as a ground station reads them
    nvf = read_topics(mcap, ["/sim/rx/NAMED_VALUE_FLOAT"])["/sim/rx/NAMED_VALUE_FLOAT"]
    assert {m["name"] for _, m in nvf} >= {"fdi_m1", "fdi_m2", "fdi_m3", "fdi_m4"}
    # the report printed the FDI table and wrote the figure
    assert "| nn_anftsmc | 1 | 1 |" in stdout and "relaxed hover" in stdout, stdout
    assert (mcap.parent.parent / "fig" / "motor_loss_hover_fdi.png").stat().st_size > 10_000


@pytest.mark.slow
def test_the_scene_marks_the_declared_motor(udp_flight):
    mcap, _ = udp_flight
    scenes = read_topics(mcap, ["/vehicle/scene"])["/vehicle/scene"]
    marked = [(ns, e) for ns, s in scenes for e in s["entities"]
              if e["id"] == "vehicle" and e["texts"]]
    unmarked = [ns for ns, s in scenes for e in s["entities"]
                if e["id"] == "vehicle" and not e["texts"]]
    assert marked and unmarked and max(unmarked) < min(ns for ns, _ in marked)
    ns, e = marked[-1]
    assert e["texts"][0]["text"] == "FDI: motor 1 failed, relaxed hover"
    meta = {kv["key"]: kv["value"] for kv in e["metadata"]}
    assert meta["fdi_motor"] == "1" and meta["fdi_mode"] == "2"
    ring = e["cylinders"][-1]   # over rotor 1's position
    assert ring["color"]["r"] == 1.0 and ring["color"]["b"] == 1.0
    assert (ring["pose"]["position"]["x"], ring["pose"]["position"]["y"]) == \
        (e["cylinders"][0]["pose"]["position"]["x"], e["cylinders"][0]["pose"]["position"]["y"])
    from test_foxglove import _check_message, check_plot_paths, first_messages, layout_panels
    _check_message("foxglove.SceneUpdate", json.dumps(scenes[-1][1]).encode())
    assert check_plot_paths(layout_panels(), first_messages(mcap), fdi=True) == 5


@pytest.mark.slow
def test_run_px4_flies_the_fdi_on_what_the_autopilot_sees(px4_flight):
    assert metadata(px4_flight)["quadftc.run"]["protocol"].startswith("px4-tcp")
    # the estimator's attitude and the gyro at the sensor rate: slower than on the truth
    _check_fdi_rows(px4_flight, 0.2)
    # on the sim link as the autopilot sent it (vehicle --px4 does not relay the autopilot's
    # frames to its ground stations: no /log entry)
    texts = _link_texts(px4_flight)
    assert any(x.startswith("FDI: motor 1 failed") for x in texts), texts
    assert not any(x.startswith(f"FDI: motor {m} failed") for m in (2, 3, 4) for x in texts)


@pytest.mark.slow
def test_px4_fused_climb_rate_detects_the_loss_as_fast_as_the_truth(px4_fused_flight,
                                                                     px4_flight):
    """The GPS climb rate at 10 Hz holds the FDI's vertical residual until the next fix
    (~0.11 s); fused with the accelerometer it is as fresh as the IMU: the detection within
    50 ms, as on the truth (25 ms), and earlier than on the GPS alone."""
    fused = _check_fdi_rows(px4_fused_flight, 0.05)
    gps = _check_fdi_rows(px4_flight, 0.2)

    def delay(log):
        f = log.extra["fdi"]
        return log.t[np.flatnonzero(f["fdi_motor"] != 0)[0]] - 2.0
    assert delay(fused) < delay(gps) - 0.03, (delay(fused), delay(gps))


def test_fdi_flag_overrides_the_scenario():
    assert fdi_of(argparse.Namespace(fdi=None), "supervise") == "supervise"
    assert fdi_of(argparse.Namespace(fdi="off"), "supervise") == "off"
    assert fdi_of(argparse.Namespace(fdi="watch"), "off") == "watch"
    with pytest.raises(UsageError, match="--fdi: unknown mode 'yes'"):
        fdi_of(argparse.Namespace(fdi="yes"), "off")


def test_bad_fdi_is_refused_on_one_line():
    r = subprocess.run([sys.executable, "-m", "quadftc_sitl.cli", "run", "motor_loss_hover",
                        "--fdi", "always"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines() == [
        "quadftc run: error: --fdi: unknown mode 'always' (known: off, watch, supervise)"]
