"""A vehicle out of control: its telemetry stays in MAVLink's ranges, and the table says "lost".

The plant's Euler state (Eq. 8) is never wrapped: a tumbling vehicle's roll runs to tens of
radians. What goes on the wire is wrapped there (``core.wire.attitude_ned``), floats stay finite
float32, integers are clamped to their fields. Checked on the functions with states far out of
range, then on a real flight over UDP (``quadftc run``, two processes) with motor 4 off on the
paper vehicle: every frame of the MCAP decoded and every field checked, every JSON channel
(decoded MAVLink and Foxglove's) finite with unit quaternions, and the run's table saying
"lost control at t = X s (reason)".
"""
from __future__ import annotations

import json
import math
import subprocess

import numpy as np
import pytest
from mcap.reader import make_reader
from pymavlink.dialects.v20 import common as mavlink

from quadftc_sitl.core import wire
from quadftc_sitl.vehicle_file import DEFAULT_VEHICLE

from _sitl import CLI, free_udp_port

PI = math.pi


def _rot(r, p, y):
    """Body -> NED rotation matrix of ZYX angles (through the quaternion, no shared code with
    attitude_ned's arithmetic)."""
    w, x, yq, z = wire.euler_to_quaternion(r, p, y)
    return np.array([
        [1 - 2 * (yq * yq + z * z), 2 * (x * yq - w * z), 2 * (x * z + w * yq)],
        [2 * (x * yq + w * z), 1 - 2 * (x * x + z * z), 2 * (yq * z - w * x)],
        [2 * (x * z - w * yq), 2 * (yq * z + w * x), 1 - 2 * (x * x + yq * yq)]])


@pytest.mark.parametrize("phi,theta,psi", [
    (23.0, 0.1, -0.2),            # rolled over three and a half times (MAVSDK's 1318 degrees)
    (0.3, 2.0, 0.5),              # pitched past vertical (theta paper = -pitch NED)
    (-0.3, -1.9, 40.0),
    (7.5, 12.0, -13.0),
    (PI, -PI / 2, -PI),           # on the boundaries
    (1e6, -3e5, 2e4),
])
def test_attitude_ned_in_range_and_same_rotation(phi, theta, psi):
    r, p, y = wire.attitude_ned((0, 0, 0, phi, theta, psi))
    assert -PI <= r <= PI and -PI / 2 <= p <= PI / 2 and -PI <= y <= PI
    # the same rotation as the state's (what HIL_STATE_QUATERNION carries)
    tol = 1e-12 * max(1.0, abs(phi), abs(theta), abs(psi))
    assert np.allclose(_rot(r, p, y), _rot(phi, -theta, -psi), atol=tol)


def test_attitude_ned_in_range_is_the_state_itself():
    """A vehicle in control (|angles| well inside) gets its state's angles bit for bit."""
    for s in [(0.1, -0.2, 0.3), (-1.2, 1.5, -3.1), (PI, 0.0, -PI)]:
        assert wire.attitude_ned((0, 0, 0, *s)) == (s[0], -s[1], -s[2])


def test_encode_state_far_out_of_range_is_valid():
    """A state no vehicle in control has: 400 rad/s, 1e40 rad/s, 10,000 km away, 1000 m/s:
    HIL_STATE_QUATERNION still packs (pymavlink) with finite floats and clamped integers."""
    s = np.array([1e10, -1e10, -1e9, 23.0, 2.0, 40.0, 1e3, -1e3, 5e3, 400.0, 1e40, -1e40])
    h = wire.encode_state(123, s, -1e6)
    assert all(math.isfinite(v) for v in (*h.attitude_quaternion, h.rollspeed, h.pitchspeed,
                                           h.yawspeed))
    assert abs(sum(q * q for q in h.attitude_quaternion) - 1) < 1e-6
    assert abs(h.lat) <= 900000000 and abs(h.lon) <= 1800000000
    assert (h.vx, h.vy, h.vz) == (32767, 32767, -32768)
    m = mavlink.MAVLink_hil_state_quaternion_message(*h.fields())
    m.pack(mavlink.MAVLink(None, 1, 1))   # struct.pack raises on anything out of range


def test_encode_state_of_a_flyable_state_is_unchanged():
    """The saturation never touches a flyable state: the wire values are the float32 and
    integer rounding they always were (the flight is bit-identical)."""
    s = np.array([1.0, -2.0, 10.0, 0.1, -0.05, 0.3, 0.5, -0.2, 0.1, 0.01, -0.02, 0.03])
    h = wire.encode_state(1000, s, 9.81)
    q = wire.euler_to_quaternion(s[3], -s[4], -s[5])
    assert h.attitude_quaternion == tuple(float(np.float32(v)) for v in q)
    assert (h.rollspeed, h.pitchspeed, h.yawspeed) == tuple(
        float(np.float32(v)) for v in (s[9], -s[10], -s[11]))
    assert h.lat == round((wire.HOME_LAT_DEG + s[0] * wire._DEG_PER_M_NORTH) * 1e7)


# -- every field of every frame ----------------------------------------------------------------

ANGLE_RANGES = {   # (message, field): [lo, hi], MAVLink common.xml's ranges
    ("ATTITUDE", "roll"): (-PI, PI), ("ATTITUDE", "pitch"): (-PI / 2, PI / 2),
    ("ATTITUDE", "yaw"): (-PI, PI),
}
CDEG_HEADINGS = {("GLOBAL_POSITION_INT", "hdg"), ("HIL_GPS", "cog"), ("GPS_RAW_INT", "cog")}
LATLON = {"lat": 900000000, "lon": 1800000000}
QUATERNIONS = {("HIL_STATE_QUATERNION", "attitude_quaternion"), ("ATTITUDE_TARGET", "q")}


def check_message(m, where: str) -> list[str]:
    """Every field of one decoded message against MAVLink's ranges; the problems found."""
    bad = []
    name = m.get_type()
    if name == "BAD_DATA":
        return [f"{where}: undecodable frame"]
    for f in m.get_fieldnames():
        v = getattr(m, f)
        vals = v if isinstance(v, (list, tuple)) else [v]
        for x in vals:
            if isinstance(x, float) and not math.isfinite(x):
                # MAVLink's "unknown" NaN is for fields sent by commands, never for telemetry
                if not (name in ("COMMAND_LONG", "COMMAND_INT") and f.startswith("param")):
                    bad.append(f"{where} {name}.{f} = {x}")
        if (name, f) in ANGLE_RANGES:
            lo, hi = ANGLE_RANGES[(name, f)]
            if not lo <= v <= hi:
                bad.append(f"{where} {name}.{f} = {v} outside [{lo:.4f}, {hi:.4f}]")
        if (name, f) in CDEG_HEADINGS and not (0 <= v <= 35999 or v == 65535):
            bad.append(f"{where} {name}.{f} = {v} outside 0..35999 (65535 unknown)")
        if f in LATLON and name in ("HIL_STATE_QUATERNION", "GLOBAL_POSITION_INT", "HIL_GPS") \
                and abs(v) > LATLON[f]:
            bad.append(f"{where} {name}.{f} = {v}")
        if (name, f) in QUATERNIONS and abs(sum(x * x for x in v) - 1) > 1e-5:
            bad.append(f"{where} {name}.{f} = {v} not unit")
    if name == "ATTITUDE_QUATERNION":
        n = m.q1 ** 2 + m.q2 ** 2 + m.q3 ** 2 + m.q4 ** 2
        if abs(n - 1) > 1e-5:
            bad.append(f"{where} ATTITUDE_QUATERNION not unit: {n}")
    if name == "HIL_ACTUATOR_CONTROLS" and not all(-1 <= c <= 1 for c in m.controls):
        bad.append(f"{where} HIL_ACTUATOR_CONTROLS.controls = {m.controls}")
    return bad


def _no_constants(c):
    raise ValueError(f"JSON with {c}")


def _numbers(obj):
    if isinstance(obj, bool):
        return
    if isinstance(obj, (int, float)):
        yield obj
    elif isinstance(obj, dict):
        for v in obj.values():
            yield from _numbers(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _numbers(v)


FLIP = """
name = "flip"
description = "motor 4 off at 0.2 s: no law holds the paper vehicle"
duration_s = {duration}
dt_s = 0.001
vehicle = "{vehicle}"
[reference]
altitude_m = 10.0
[[fault]]
t_s = 0.2
motor = 4
loss = 1.0
"""


@pytest.fixture(scope="module")
def flipped(tmp_path_factory):
    d = tmp_path_factory.mktemp("flip")
    sc = d / "flip.toml"
    # 1.5 s: it rolls over by about 0.45 s (in process: |roll| > 3 rad at 0.444 s), then a
    # second of ground-station attitude from a tumbling vehicle. Paced (--speed 2: half a
    # second of wall time after the roll-over): the telemetry stream runs on the wall clock
    # (ATTITUDE at 25 Hz), and lockstep flies that second in a few tens of milliseconds.
    sc.write_text(FLIP.format(duration=1.5, vehicle=DEFAULT_VEHICLE.as_posix()))
    port = free_udp_port()   # the ground-station link: telemetry goes out (nobody listens)
    r = subprocess.run([*CLI, "run", str(sc), "--law", "smc", "--out", str(d / "out"),
                        "--gcs", f"udpout:127.0.0.1:{port}", "--quiet", "--no-figures",
                        "--speed", "2"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    return {"stdout": r.stdout, "mcap": d / "out" / "flip" / "smc.mcap",
            "json": d / "out" / "flip" / "comparison.json"}


def test_flipped_flight_every_frame_in_range(flipped):
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    counts: dict[str, int] = {}
    bad: list[str] = []
    roll_truth = []   # (t, roll) from the sim link's ground truth: did it tumble?
    att_times = []
    with open(flipped["mcap"], "rb") as f:
        for _s, ch, msg in make_reader(f).iter_messages(log_time_order=True):
            if ch.topic.endswith("/raw"):
                for m in parser.parse_buffer(msg.data) or []:
                    where = f"{ch.topic} t={msg.log_time * 1e-9:.3f}"
                    bad += check_message(m, where)
                    counts[m.get_type()] = counts.get(m.get_type(), 0) + 1
                    if m.get_type() == "HIL_STATE_QUATERNION" and ch.topic == "/sim/tx/raw":
                        roll_truth.append((msg.log_time * 1e-9,
                                           wire.quaternion_to_euler(m.attitude_quaternion)[0]))
                    if m.get_type() == "ATTITUDE":
                        att_times.append(msg.log_time * 1e-9)
                continue
            obj = json.loads(msg.data, parse_constant=_no_constants)
            if not all(math.isfinite(x) for x in _numbers(obj)):
                bad.append(f"{ch.topic}: non-finite number")
            if ch.topic in ("/tf", "/vehicle/pose"):
                q = obj["rotation"] if ch.topic == "/tf" else obj["pose"]["orientation"]
                n = sum(q[k] ** 2 for k in "xyzw")
                if abs(n - 1) > 1e-5:
                    bad.append(f"{ch.topic} t={msg.log_time * 1e-9:.3f}: |q|^2 = {n}")
            if ch.topic.endswith("/ATTITUDE"):
                if not (abs(obj["roll"]) <= PI and abs(obj["pitch"]) <= PI / 2
                        and abs(obj["yaw"]) <= PI):
                    bad.append(f"{ch.topic}: {obj}")
    assert not bad, bad[:20]
    # the test means something: the vehicle tumbled (its roll went through ±π, so the plant's
    # unwrapped roll left [-π, π]) and ground-station attitude went out after that
    r = np.array(roll_truth)
    jumps = np.flatnonzero(np.abs(np.diff(r[:, 1])) > PI)
    assert len(jumps), "the vehicle never rolled over"
    t_over = r[jumps[0] + 1, 0]
    assert sum(t > t_over for t in att_times) >= 3, (t_over, att_times[-5:])
    for k in ("ATTITUDE", "ATTITUDE_QUATERNION", "GLOBAL_POSITION_INT", "HIL_STATE_QUATERNION",
              "HIL_ACTUATOR_CONTROLS", "LOCAL_POSITION_NED"):
        assert counts.get(k, 0) > 0, (k, counts)


def test_flipped_flight_table_says_lost(flipped):
    """``quadftc run``'s table: one line, when and why, by the campaigns' criteria."""
    out = flipped["stdout"]
    data = json.loads(flipped["json"].read_text())
    o = data["laws"]["smc"]["outcome"]
    assert o["status"] == "lost" and o["reason"].startswith("tilt")
    assert 0.2 < o["t_loss_s"] < 1.0
    assert f"lost control at t = {o['t_loss_s']:.3f} s ({o['reason']})" in out
    table = out.split("SMC  [flip]")[1].split("side by side:")[0]
    assert "RMSE" not in table and "lost control at t =" in table

