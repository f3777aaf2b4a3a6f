"""Shared by the tests that fly the SITL: a short lockstep scenario, flights, comparisons, ports."""
import json
import socket

import numpy as np

from mcap.reader import make_reader

from quadftc_sitl.recording.logtools import check
from quadftc_sitl.link.run import flight_counts

SCENARIO = """
name = "robust"
duration_s = {duration}
dt_s = 0.001
vehicle = "{vehicle}"
[reference]
altitude_m = 10.0
roll  = {{ amplitude_rad = 0.2,  frequency_hz = 0.1,  phase_rad = 0.0 }}
pitch = {{ amplitude_rad = 0.15, frequency_hz = 0.07, phase_rad = 1.0472 }}
yaw   = {{ amplitude_rad = 0.3,  frequency_hz = 0.04, phase_rad = 0.0 }}
[uncertainty]
inertia_mismatch = 0.10
[disturbance]
offset_rad_s2 = [0.1, 0.1, 0.1]
[[fault]]
t_s = {fault_t}
motor = 4
loss = 0.2
"""


def write_scenario(d, duration=1.0, fault_t=0.5, name="robust.toml"):
    from quadftc_sitl.core.vehicle import DEFAULT_VEHICLE
    path = d / name
    path.write_text(SCENARIO.format(vehicle=DEFAULT_VEHICLE.as_posix(), duration=duration,
                                    fault_t=fault_t))
    return path


def channel_counts(path) -> dict[str, int]:
    """Messages per topic, from the file's summary."""
    return check(path).channel_counts


def read_topics(path, topics) -> dict[str, list[tuple[int, dict]]]:
    """The JSON messages of ``topics``, in log-time order: topic -> [(log_time_ns, obj)]."""
    out: dict[str, list] = {t: [] for t in topics}
    with open(path, "rb") as f:
        for _schema, ch, msg in make_reader(f).iter_messages(topics=list(topics),
                                                             log_time_order=True):
            out[ch.topic].append((msg.log_time, json.loads(msg.data)))
    return out


def metadata(path) -> dict[str, dict[str, str]]:
    with open(path, "rb") as f:
        return {m.name: dict(m.metadata) for m in make_reader(f).iter_metadata()}


def stats_of(mcap):
    return {k: json.loads(v) for k, v in metadata(mcap)["quadftc.link.stats"].items()}


def assert_same_flight(a, b):
    """Lockstep: the same trajectory to the bit (tolerance 0)."""
    for f in ("t", "attitude", "reference", "error", "motors", "losses"):
        assert np.array_equal(getattr(a, f), getattr(b, f)), f
    assert a.internals.keys() == b.internals.keys()
    for k in a.internals:
        assert np.array_equal(a.internals[k], b.internals[k]), k


def assert_recording_complete(mcap):
    """Every frame a process counted (of those whose frames are recorded) is in the file."""
    counts = channel_counts(mcap)
    raw = {t: n for t, n in counts.items() if t.endswith("/raw")}
    assert raw == flight_counts(stats_of(mcap))


def free_udp_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port
