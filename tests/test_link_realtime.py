"""Real-time mode keeps pace within 5 % over 10 s (10 s of simulated time at speed 1).

The pace is measured on the vehicle's
own frames in the MCAP (log_time = sim time, publish_time = wall time of sending), first to last
HIL_STATE_QUATERNION, so process start-up is not counted."""
import json

from _sitl import metadata
from quadftc_sitl.link.run import run_flights
from quadftc_sitl.recording.logtools import iter_frames

SCENARIO = """
name = "rt"
duration_s = 10.0
dt_s = 0.001
vehicle = "{vehicle}"
[reference]
altitude_m = 10.0
roll  = {{ amplitude_rad = 0.2,  frequency_hz = 0.1,  phase_rad = 0.0 }}
"""


def test_realtime_keeps_pace(tmp_path):
    from quadftc_sitl.core.vehicle import DEFAULT_VEHICLE
    path = tmp_path / "rt.toml"
    path.write_text(SCENARIO.format(vehicle=DEFAULT_VEHICLE.as_posix()))
    speed = 1.0
    r = run_flights(str(path), ["smc"], out=str(tmp_path), realtime=True, speed=speed,
                    gcs="none", quiet=True, progress=False, report=False)
    mcap = r["results"]["smc"]["mcap"]
    first = last = None
    for log_t, pub_t, _, _, raw in iter_frames(mcap, "sim", "tx"):
        if raw[0] != 0xFD or int.from_bytes(raw[7:10], "little") != 115:
            continue   # HIL_STATE_QUATERNION only (not the PARAM_REQUEST_LIST sent while paused)
        if first is None:
            first = (log_t, pub_t)
        last = (log_t, pub_t)
    sim_s = (last[0] - first[0]) * 1e-9
    wall_s = (last[1] - first[1]) * 1e-9
    assert sim_s > 9.9
    assert abs(sim_s / wall_s / speed - 1) < 0.05, (sim_s, wall_s)
    stats = {k: json.loads(v) for k, v in metadata(mcap)["quadftc.link.stats"].items()}
    v = stats["vehicle"]
    assert v["steps"] == 10000
    # late answers are counted and published (how many depends on the machine's load)
    assert 0 <= v["late"] <= v["steps"]
    assert metadata(mcap)["quadftc.run"]["mode"] == "realtime"
