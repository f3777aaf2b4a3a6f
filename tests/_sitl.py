"""Shared by the tests that fly the SITL: a short lockstep scenario, flights, comparisons, ports."""
import json
import select
import socket
import subprocess
import sys
import time

import numpy as np

from mcap.reader import make_reader

from quadftc_sitl.recording.logtools import check
from quadftc_sitl.app.run import flight_counts

# the tests' flight: the paper's reference signals, a model mismatch and a disturbance
SCENARIO_HEAD = """
name = "{name}"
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
"""


def scenario_text(name="robust", duration=1.0, faults=((0.5, 4, 0.2),)) -> str:
    """The tests' scenario TOML; ``faults``: (t_s, motor, loss[, end_s]) each."""
    from quadftc_sitl.vehicle_file import DEFAULT_VEHICLE
    out = SCENARIO_HEAD.format(name=name, duration=duration, vehicle=DEFAULT_VEHICLE.as_posix())
    for t_s, motor, loss, *end in faults:
        out += f"[[fault]]\nt_s = {t_s}\nmotor = {motor}\nloss = {loss}\n"
        if end:
            out += f"end_s = {end[0]}\n"
    return out


def write_scenario(d, duration=1.0, fault_t=0.5, name="robust.toml"):
    path = d / name
    path.write_text(scenario_text("robust", duration, ((fault_t, 4, 0.2),)))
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


# -- processes and receiving: one helper each -----------------------------------------------
CLI = [sys.executable, "-m", "quadftc_sitl.cli"]


def start_vehicle(*args, sim="udpin:127.0.0.1:0", gcs="none", cmd="none", realtime=False,
                  quiet=True, env=None, stderr=None):
    """A ``quadftc vehicle`` process; returns (process, {link: url}) once it is READY. Extra
    ``args`` go on its command line."""
    v = subprocess.Popen([*CLI, "vehicle", "--sim", sim, "--gcs", gcs, "--cmd", cmd,
                          *(["--realtime"] if realtime else []), *(["--quiet"] if quiet else []),
                          *args], stdout=subprocess.PIPE, text=True, env=env, stderr=stderr)
    return v, ready_urls(v, "vehicle")


# a cold numba cache compiles for ~20 s on a quiet 2-core machine before a node is READY
READY_TIMEOUT_S = 180.0


def ready_urls(proc, what="process", timeout=READY_TIMEOUT_S) -> dict[str, str]:
    """The ``READY link=url ...`` line a node prints once its sockets are bound, as a dict;
    the process is killed and the test fails if it prints something else, ends, or says
    nothing for ``timeout`` seconds (a stuck start fails instead of hanging the suite)."""
    ready, _, _ = select.select([proc.stdout], [], [], timeout)
    line = proc.stdout.readline() if ready else None
    if line is None or not line.startswith("READY"):
        proc.kill()
        raise RuntimeError(f"{what} did not start: " + (
            f"nothing on stdout in {timeout:g} s" if line is None else repr(line)))
    return dict(kv.split("=", 1) for kv in line.split()[1:])


def wait_line(stream, needle: str, timeout: float, what: str = "process") -> str:
    """Read ``stream`` (a child's pipe) line by line until one contains ``needle``; that line.
    Fails if the child says nothing for ``timeout`` seconds or closes the pipe first."""
    end = time.monotonic() + timeout
    seen = []
    while True:
        left = end - time.monotonic()
        ready = select.select([stream], [], [], max(left, 0))[0] if left > 0 else []
        line = stream.readline() if ready else None
        if not line:
            raise AssertionError(f"{what} never said {needle!r} "
                                 f"({'nothing' if line is None else 'its pipe closed'} "
                                 f"in {timeout:g} s; it said: {seen[-5:]})")
        if needle in line:
            return line
        seen.append(line.rstrip())


def start_controller(sim_url, *args, law="nn_anftsmc", quiet=True):
    """A ``quadftc controller`` process talking to the vehicle whose sim link is ``sim_url``
    (the vehicle's ``udpin`` URL is turned into the controller's ``udpout``)."""
    return subprocess.Popen([*CLI, "controller", "--law", law, "--sim",
                             sim_url.replace("udpin:", "udpout:"),
                             *(["--quiet"] if quiet else []), *args],
                            stdout=subprocess.DEVNULL)


def recv(conn, type_, timeout=3.0, cond=lambda m: True):
    """The first message of ``type_`` (a name or a list) satisfying ``cond`` on a pymavlink
    connection within ``timeout`` seconds, else None."""
    end = time.monotonic() + timeout
    while True:
        left = end - time.monotonic()
        if left <= 0:
            return None
        m = conn.recv_match(type=type_, blocking=True, timeout=min(left, 0.2))
        if m is not None and cond(m):
            return m


def drain(conn):
    """Drop what a pymavlink connection has received so far (answers come after this)."""
    while conn.recv_match(blocking=False) is not None:
        pass


def command(conn, cmd, *params, confirmation=0, target=(1, 1)):
    """Send COMMAND_LONG (missing parameters 0)."""
    p = [float(x) for x in params] + [0.0] * (7 - len(params))
    conn.mav.command_long_send(*target, cmd, confirmation, *p)


def udp_sockets(ports) -> dict[int, tuple[int, int]]:
    """The kernel's view of the local UDP sockets at ``ports``: port ->
    (bytes queued unread, datagrams dropped because the receive buffer was full), from
    /proc/net/udp. What tests wait on ("every datagram has been read") instead of a sleep."""
    want = {f"{host}:{p:04X}": p for p in ports for host in ("0100007F", "00000000")}
    out = {}
    with open("/proc/net/udp") as f:
        next(f)
        for line in f:
            cols = line.split()
            if cols[1] in want:
                out[want[cols[1]]] = (int(cols[4].split(":")[1], 16), int(cols[12]))
    return out


def wait_read(ports, timeout=60.0, pump=lambda: time.sleep(0.02)) -> dict[int, int]:
    """Wait until the sockets at ``ports`` have no datagram queued (their process read them
    all); returns port -> datagrams the kernel dropped. ``pump()`` is called while waiting."""
    end = time.monotonic() + timeout
    while True:
        st = udp_sockets(ports)
        if all(q == 0 for q, _ in st.values()) or time.monotonic() > end:
            assert all(q == 0 for q, _ in st.values()), f"still unread after {timeout} s: {st}"
            return {p: d for p, (_, d) in st.items()}
        pump()


# what a command loads: ``quadftc ARGV`` in a fresh interpreter, then the modules it imported
_IMPORTS_PROBE = """
import runpy, sys
sys.argv = ["quadftc"] + sys.argv[1:]
code = 0
try:
    runpy.run_module("quadftc_sitl.cli", run_name="__main__")
except SystemExit as e:
    code = e.code
sys.stdout.flush()
print("\\nIMPORTED", code, " ".join(sorted(sys.modules)), file=sys.stderr)
"""
# a flight log's command needs none of these: the compiler, the laws, the in-process flight
COMPILED = ("numba", "quadftc_sitl.controllers", "quadftc_sitl.sim", "quadftc_sitl.core.jit")


def quadftc_imports(*argv, timeout=120, **kw):
    """``(CompletedProcess, exit code, [modules of COMPILED it imported])`` of ``quadftc
    ARGV`` run in a fresh interpreter (its stderr without the probe's last line)."""
    r = subprocess.run([sys.executable, "-c", _IMPORTS_PROBE, *map(str, argv)],
                       capture_output=True, text=True, timeout=timeout, **kw)
    err, _, last = r.stderr.rpartition("\nIMPORTED ")
    assert last, r.stderr[-2000:]   # the probe's line: the command ended without killing it
    code, *mods = last.split()
    r.stderr = err
    bad = [m for m in mods if m == COMPILED[0] or m.startswith(COMPILED[0] + ".")
           or m.startswith(COMPILED[1:])]
    return r, int(code) if code.lstrip("-").isdigit() else code, bad
