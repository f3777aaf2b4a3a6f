"""Dead processes (real processes, real UDP on 127.0.0.1, SIGKILL).

Controller killed mid-flight: the vehicle notices after --ctl-timeout-ms (default 0.5 s) of
silence, says so (STATUSTEXT "Controller lost", HEARTBEAT system_status CRITICAL in lockstep,
EMERGENCY in real time), holds the simulation (lockstep) or flies on hover thrust with zero
torque (real time); a new controller process reconnects and the flight resumes (ACTIVE).
Vehicle killed: the controller keeps waiting (alive, idle), and when a vehicle comes back on
the same port it flies again (the controller resets its law for the new flight)."""
import math
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time

import pytest
from pymavlink.dialects.v20 import common as M

from _sitl import free_udp_port, ready_urls, wait_line

pytestmark = [pytest.mark.slow, pytest.mark.realtime]

CLI = [sys.executable, "-m", "quadftc_sitl.cli"]


class Gcs(threading.Thread):
    """A ground station on a UDP port: every message with its arrival time (monotonic)."""

    def __init__(self):
        super().__init__(daemon=True)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.2)
        self.port = self.sock.getsockname()[1]
        self.msgs: list = []
        self.lock = threading.Lock()
        self.stop = False
        self.start()

    def run(self):
        rx = M.MAVLink(None)
        rx.robust_parsing = True
        while not self.stop:
            try:
                data, _ = self.sock.recvfrom(65536)
            except socket.timeout:
                continue
            except OSError:
                return
            now = time.monotonic()
            with self.lock:
                for m in rx.parse_buffer(data) or []:
                    if m.get_msgId() >= 0:
                        self.msgs.append((now, m))

    def wait(self, type_, cond=lambda m: True, after=0.0, timeout=5.0):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self.lock:
                for t, m in self.msgs:
                    if t >= after and m.get_type() == type_ and cond(m):
                        return t, m
            time.sleep(0.01)
        return None, None

    def wait_count(self, type_, n, after, timeout=10.0):
        """Until ``n`` messages of ``type_`` arrived after ``after``: the vehicle's own stream
        (ATTITUDE at 25 Hz of wall time) as the clock of an observation window."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            with self.lock:
                got = sum(1 for t, m in self.msgs if t >= after and m.get_type() == type_)
            if got >= n:
                return
            time.sleep(0.01)
        raise AssertionError(f"fewer than {n} {type_} in {timeout:g} s")

    def count_between(self, type_, first, last) -> int:
        """How many ``type_`` messages arrived between messages ``first`` and ``last``."""
        with self.lock:
            ms = [m for _, m in self.msgs]
        i = next(k for k, m in enumerate(ms) if m is first)
        j = next(k for k, m in enumerate(ms) if m is last)
        return sum(1 for m in ms[i + 1:j] if m.get_type() == type_)

    def sim_ms(self, after):
        """The newest ATTITUDE.time_boot_ms (simulated ms) received after ``after``."""
        t, m = self.wait("ATTITUDE", after=after, timeout=2.0)
        with self.lock:
            vals = [m.time_boot_ms for t, m in self.msgs if t >= after
                    and m.get_type() == "ATTITUDE"]
        return vals[-1] if vals else None

    def close(self):
        self.stop = True
        self.sock.close()


def _vehicle(gcs_port, sim="udpin:127.0.0.1:0", realtime=False):
    v = subprocess.Popen([*CLI, "vehicle", "--sim", sim, "--gcs",
                          f"udpout:127.0.0.1:{gcs_port}", "--cmd", "none", "--quiet",
                          *(["--realtime"] if realtime else [])],
                         stdout=subprocess.PIPE, text=True)
    urls = ready_urls(v, "vehicle")
    return v, urls["sim"].replace("udpin:", "udpout:")


def _controller(sim, quiet=True):
    """A controller process; not ``quiet``: its log lines on a pipe (``.stderr``)."""
    return subprocess.Popen([*CLI, "controller", "--law", "nn_anftsmc", "--sim", sim,
                             *(["--quiet"] if quiet else [])], stdout=subprocess.DEVNULL,
                            stderr=None if quiet else subprocess.PIPE, text=True)


def _flying(gcs, after, above_ms, timeout=120.0):   # a hang guard: a cold start is slow
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        ms = gcs.sim_ms(after)
        if ms is not None and ms > above_ms:
            return ms
        time.sleep(0.05)
    raise AssertionError(f"not flying past {above_ms} ms")


def _status(m):
    return m.system_status


@pytest.mark.parametrize("realtime", [False, True], ids=["lockstep", "realtime"])
def test_controller_killed_failsafe_and_reconnect(realtime):
    gcs = Gcs()
    v, sim = _vehicle(gcs.port, realtime=realtime)
    c = _controller(sim)
    c2 = None
    try:
        t0 = time.monotonic()
        _flying(gcs, t0, 300)
        _, hb = gcs.wait("HEARTBEAT", cond=lambda m: m.get_srcSystem() == 1, after=t0)
        assert hb.system_status == M.MAV_STATE_ACTIVE
        c.send_signal(signal.SIGKILL)
        c.wait()
        t_kill = time.monotonic()
        t_lost, st = gcs.wait("STATUSTEXT", lambda m: m.text.startswith("Controller lost"),
                              after=t_kill, timeout=3.0)
        assert st is not None
        # The silence as the vehicle itself measured it (its own clock, so neither this test's
        # polling nor the machine's load on the ground-station thread counts): never before the
        # 0.5 s timeout, and at a housekeeping pass (every 5 ms) soon after it, not at some
        # later event. The upper bound only fails if the vehicle process itself stalls 0.5 s.
        silent = float(re.search(r"no frame for ([0-9.]+)s", st.text).group(1))
        assert 0.5 <= silent < 0.5 + 0.5, st.text
        want = M.MAV_STATE_EMERGENCY if realtime else M.MAV_STATE_CRITICAL
        t_hb, hb = gcs.wait("HEARTBEAT", lambda m: m.get_srcSystem() == 1, after=t_lost,
                            timeout=1.5)
        assert hb is not None and hb.system_status == want
        # said at once, not at the next 1 Hz heartbeat: counted in the vehicle's own 25 Hz
        # ATTITUDE stream, at most a couple of them between the STATUSTEXT and this HEARTBEAT
        # (the next regular heartbeat would come about 25 ATTITUDEs later)
        assert gcs.count_between("ATTITUDE", st, hb) <= 2
        a = gcs.sim_ms(t_lost)
        # the simulated time the vehicle says it noticed at: lockstep holds right there
        # (ATTITUDE.time_boot_ms is simulated ms), real time flies on past it
        t_said_ms = round(float(re.search(r"at t=([0-9.]+)s", st.text).group(1)) * 1000)
        assert a == t_said_ms if not realtime else a >= t_said_ms
        t_a = time.monotonic()
        gcs.wait_count("ATTITUDE", 10, after=t_a)          # 0.4 s of the vehicle's stream
        b = gcs.sim_ms(t_a)
        if realtime:
            assert b > a                                   # flying on, on the failsafe
            _, att = gcs.wait("ATTITUDE", after=time.monotonic() - 0.1)
            assert math.isfinite(att.roll) and math.isfinite(att.pitch)
        else:
            assert b == a                                  # lockstep holds and waits
        c2 = _controller(sim)
        t_new = time.monotonic()
        t_back, st = gcs.wait("STATUSTEXT", lambda m: m.text.startswith("Controller reconnected"),
                              after=t_new, timeout=120.0)   # a new process: its start
        assert st is not None
        _, hb = gcs.wait("HEARTBEAT", lambda m: m.get_srcSystem() == 1
                         and m.system_status == M.MAV_STATE_ACTIVE, after=t_back, timeout=1.5)
        assert hb is not None
        _flying(gcs, t_back, b + 200)                      # and the flight goes on
        assert v.poll() is None
    finally:
        for p in (c, c2):
            if p is not None and p.poll() is None:
                p.terminate()
                p.wait(timeout=10)
        v.terminate()
        assert v.wait(timeout=10) == 0
        gcs.close()


def _cpu_s(pid):
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="/proc")
def test_vehicle_killed_controller_waits_and_resumes():
    gcs = Gcs()
    port = free_udp_port()
    v, sim = _vehicle(gcs.port, sim=f"udpin:127.0.0.1:{port}")
    c = _controller(sim, quiet=False)
    v2 = None
    try:
        t0 = time.monotonic()
        _flying(gcs, t0, 300)
        v.send_signal(signal.SIGKILL)
        v.wait()
        wait_line(c.stderr, "vehicle lost", 10.0, "controller")   # it counts the vehicle lost
        cpu0 = _cpu_s(c.pid)
        time.sleep(1.0)                                    # the window its CPU is measured over
        cpu = _cpu_s(c.pid) - cpu0
        assert c.poll() is None                            # alive ...
        assert cpu < 0.2, cpu                              # ... and idle (no busy error loop)
        v2, _ = _vehicle(gcs.port, sim=f"udpin:127.0.0.1:{port}")
        t1 = time.monotonic()
        _, st = gcs.wait("STATUSTEXT", lambda m: m.text.startswith("new flight"), after=t1,
                         timeout=120.0)
        assert st is not None                              # the controller reset its law
        _flying(gcs, t1, 300)
        _, hb = gcs.wait("HEARTBEAT", cond=lambda m: m.get_srcSystem() == 1, after=t1)
        assert hb.system_status == M.MAV_STATE_ACTIVE
    finally:
        for p in (v2, c):
            if p is not None and p.poll() is None:
                p.terminate()
                assert p.wait(timeout=10) == 0
        gcs.close()
