"""``quadftc run``: fly a scenario end to end over MAVLink, one flight per law.

For each law: start the vehicle and the controller as separate OS processes, drive the
scenario from a ground-station script (the fault schedule as MAV_CMD_INJECT_FAILURE, landed at
its step with SIM_PAUSE_AT + MAV_CMD_DO_PAUSE_CONTINUE), record every frame of every link to
``OUT/<scenario>/<law>.mcap``, stop both, then print the comparison table and write figures
(``analysis.compare.report``) from FlightLogs rebuilt from the MCAP files.

Recording is off the lockstep critical path: each child appends every frame it sends and
receives (and the controller its per-step row, binary), undecoded, in blocks of 64 KiB or
20 ms, to its own file of the flight's spool (``recording/spool.py``: ``<law>.mcap.spool/``,
one file per source, opened here and inherited), so nothing in this process wakes while the
lockstep pair flies on the two cores; only the children's hello and stats records come over
their Unix socket, and the vehicle's sim time is read from the tap state it shares with this
process (an inherited file, mapped by both). After the flight (and on Ctrl-C/SIGTERM) the
spool is replayed through the FlightRecorder: the decoded JSON channels, Foxglove's channels,
the indexes; the file is the one decoding in flight wrote. With ``--live`` the children send
every record over the socket and a collector thread per child decodes them as they come (the
live server serves what it decodes). After a SIGKILL ``quadftc log recover`` rebuilds the
flight from its spool.

Start-up: the vehicle's listening sockets are bound here and inherited, so both children start
at once, before this process imports anything heavy; the phases' wall times are in the
``quadftc.link.stats`` metadata (``timing``).
"""
from __future__ import annotations

import json
import os
import platform
import signal
import socket
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

from ..link.driver import DriverError, GroundScript, RESULT_NAMES
from ..link.options import LinkOptions, OptionError, add_run_link_args, child_args
from ..core.tap_layout import T_SIM
from ..link.transport import (DIRS, K_FRAME, K_HELLO, K_STATS, LINKS, REC_HEADER,
                              TAP_STATE_WORDS, bind_for_child)

# What goes into the MCAP (every frame is counted either way; the counts are in the
# quadftc.link.stats metadata, so a test can still see that every frame sent arrived):
#   vehicle  every frame of every link as the vehicle and the driver saw them, the
#            controller's internals; the controller's side of the sim link counted only
#   full     also the controller's side of the sim link (both ends of every sim frame)
#   off      no frames and no internals (the speed of the bare loop); metadata and stats only
RECORD_LEVELS = ("vehicle", "full", "off")
# The lockstep busy-poll of both processes before they block, µs. Measured on 2 cores (tools/
# bench.py --only run, the spin policies): spinning through the whole wait (5 ms is longer
# than any lockstep answer) was the fastest, recorded and unrecorded, ahead of a 200 µs spin
# then block, and blocking was slowest (a blocked process's wake-up costs as much as a step).
# Since the recorder no longer decodes while flying, nothing else needs those two cores. More
# cores: the same (each spinner keeps its core; the rest of the machine is untouched).
SPIN_US = 5000.0
# set by the first SIGINT/SIGTERM (install_interrupt_handlers): the driver stops at its next
# wait, the children (which had the signal too, or get SIGTERM) stop, the file is finished
INTERRUPTED = threading.Event()
# How long a node may take from its start to its READY line. ``run_flights`` compiles the flight
# core in this process before any node starts, so a node only loads it from the cache (1-3 s,
# ~10 s on a loaded machine); the limit is far above that so it cannot race a node that has to
# compile after all (a cache it cannot read: 17-26 s on a quiet 2-core machine, 35-100 s seen
# loaded). A node that dies is reported at once, whatever the limit.
READY_TIMEOUT_S = 300.0
# the trailing derive reads the spool this often (s): a few hundred records each time
TRAIL_INTERVAL_S = 0.01


class RecorderSink:
    """Everything that reaches the recording goes through here (thread-safe).

    ``spool`` (a directory, ``recording.spool``): while flying, records are appended raw to one
    file per source and decoded into the FlightRecorder after the flight (:meth:`derive`);
    ``inline``: decoded into the FlightRecorder as they arrive (``--live`` serves what it
    decodes; a test records both ways at once to compare them)."""

    def __init__(self, rec, spool=None, inline: bool = True, trail: bool = False,
                 vehicle_state=None):
        self.rec = rec
        self.lock = threading.Lock()
        self.vehicle_state = vehicle_state   # the vehicle's tap state, shared (Flight._spawn)
        self.hello: dict[str, dict] = {}
        self.stats: dict[str, dict] = {}
        self.hello_event = threading.Condition(self.lock)
        self.errors: list[str] = []
        self.spool_dir = spool
        self.inline = inline or spool is None
        self.spools: dict = {}
        self.derive_s = 0.0
        self.precoded = 0   # records whose JSON the derive's second process made
        self.closed: set[str] = set()   # sources that will write no more (collector at EOF)
        self.deriver = None
        self.trail = trail and not self.inline   # derive while flying, at the lowest priority
        self.trailed = 0                         # records derived while flying
        self.trail_cpu_s = 0.0
        self._trailer: threading.Thread | None = None
        self._finishing = threading.Event()
        if spool is not None:   # the children write their own files unless decoded here
            from ..recording.spool import SpoolFile
            self.spools = {p: SpoolFile(Path(spool) / f"{p}.rec")
                           for p in (("vehicle", "controller", "driver") if self.inline
                                     else ("driver",))}

    @property
    def sim_ns(self) -> int:
        """The vehicle's latest sim time (its last frame's), as its tap state says."""
        st = self.vehicle_state
        return struct.unpack_from("<q", st, 8 * T_SIM)[0] if st is not None else 0

    def frame(self, link: int, direction: int, data: bytes, sim_ns: int,
              wall_ns: int | None = None) -> None:
        with self.lock:
            if wall_ns is None:   # stamped under the lock: the trailing derive's bound (below)
                wall_ns = time.time_ns()
            if self.spools:
                self.spools["driver"].record(K_FRAME, link, direction, sim_ns, wall_ns, data)
            if self.inline:
                self.rec.frame(LINKS[link], DIRS[direction], data, sim_ns, wall_ns)

    def start(self) -> None:
        """Start deriving the spool while the flight flies (``trail``): a thread at the lowest
        CPU priority (SCHED_IDLE), so it takes a core the lockstep pair leaves idle and is
        preempted by either of them at once; what it has not done when the flight ends,
        :meth:`derive` does. (It still shares the driver's GIL with the collectors.)"""
        if not self.trail or self.spool_dir is None:
            return
        from ..recording.spool import Deriver
        self.deriver = Deriver(self.spool_dir, self.rec)
        self._trailer = threading.Thread(target=self._trail, name="derive-trailing",
                                         daemon=True)
        self._trailer.start()

    def _trail(self) -> None:
        tid = threading.get_native_id()
        try:   # this thread only; SCHED_IDLE: any waking process preempts it at once
            os.sched_setscheduler(tid, os.SCHED_IDLE, os.sched_param(0))
        except (OSError, AttributeError):
            try:
                os.setpriority(os.PRIO_PROCESS, tid, 19)
            except (OSError, AttributeError):
                pass
        d = self.deriver
        try:
            while not self._finishing.wait(TRAIL_INTERVAL_S):
                with self.lock:   # the driver's records are appended under this lock (the
                    # children's files may end in a record half written: read keeps it for later)
                    d.read(closed=set(self.closed), bounds={"driver": time.time_ns()})
                self.trailed += d.emit()
        except Exception as e:   # the spool stays; derive() says so
            self.errors.append(f"deriving while flying: {e!r}")
            self.deriver = None
        finally:
            self.trail_cpu_s = time.thread_time()   # this thread's CPU (on the idle core)

    def derive(self) -> None:
        """The spool into the FlightRecorder (decoded channels, Foxglove channels), then the
        spool is removed. Nothing to do when recording inline only."""
        if self.spool_dir is None:
            return
        for f in self.spools.values():
            f.close()
        if not self.inline:
            from ..recording.spool import derive
            t0 = time.perf_counter()
            if self._trailer is not None:
                self._finishing.set()
                self._trailer.join()
                if self.deriver is None:   # failed while flying: keep the spool for recover
                    self.keep_spool = True
                    raise RuntimeError("; ".join(self.errors[-1:]))
                with self.lock:
                    self.deriver.read()   # every source finished: the rest, in the same order
                self.deriver.emit()
            else:
                with self.lock:   # over two processes when it pays (recording/spool.py)
                    self.precoded = derive(self.spool_dir, self.rec)["precoded"]
            self.derive_s = time.perf_counter() - t0
        if not getattr(self, "keep_spool", False):
            import shutil
            shutil.rmtree(self.spool_dir, ignore_errors=True)


class SinkTap:
    """The driver's tap, what its Endpoint calls of a ``Tap``: frames go straight to the
    recording (same process), counted here (no record block: so no compiled core, nor numba,
    in the driver)."""

    def __init__(self, sink: RecorderSink, frames: bool = True):
        self.sink, self.frames = sink, frames
        self.counts: dict[tuple[int, int], int] = {}

    def count(self, link: int, direction: int) -> None:
        key = (link, direction)
        self.counts[key] = self.counts.get(key, 0) + 1

    def counts_by_name(self) -> dict[str, int]:
        return {f"{LINKS[lk]}/{DIRS[d]}": n for (lk, d), n in sorted(self.counts.items())}

    def frame(self, link, direction, sim_ns, data) -> None:
        self.count(link, direction)
        if self.frames:
            self.sink.frame(link, direction, data, self.sink.sim_ns)


class Collector(threading.Thread):
    """Reads one child's record stream to EOF: its hello and stats records (all that comes
    while the child writes its own spool file) or, inline, every record, written into the
    FlightRecorder (and with ``keep_spool`` appended to the child's spool file as well)."""

    def __init__(self, sock: socket.socket, process: str, sink: RecorderSink):
        super().__init__(name=f"collect-{process}", daemon=True)
        self.sock, self.process, self.sink = sock, process, sink
        self.frames = 0
        self.cpu_s = 0.0

    def run(self) -> None:
        from ..recording.spool import RecordApplier
        sink = self.sink
        applier = RecordApplier(sink.rec) if sink.inline else None
        spool = sink.spools.get(self.process)
        buf = bytearray()
        hl = REC_HEADER.size
        unpack = REC_HEADER.unpack_from
        try:
            while True:
                chunk = self.sock.recv(1 << 20)
                if not chunk:
                    break
                buf += chunk
                off, n = 0, len(buf)
                with sink.lock:
                    while n - off >= hl:
                        kind, link, d, t_ns, wall_ns, ln = unpack(buf, off)
                        if n - off - hl < ln:
                            break
                        start = off + hl
                        off = start + ln
                        if kind == K_FRAME:
                            self.frames += 1
                        elif kind == K_HELLO:
                            sink.hello[self.process] = json.loads(buf[start:off])
                            sink.hello_event.notify_all()
                        elif kind == K_STATS:
                            sink.stats[self.process] = json.loads(buf[start:off])
                        if applier is not None:
                            applier.apply(kind, link, d, t_ns, wall_ns, buf[start:off])
                    if spool is not None:
                        spool.write(bytes(buf[:off]))
                del buf[:off]
        except Exception as e:   # keep what was recorded; say what went wrong
            sink.errors.append(f"{self.process} collector: {e!r}")
        finally:
            self.cpu_s = time.thread_time()   # this thread's CPU: the recorder's cost
            with sink.lock:
                sink.closed.add(self.process)
                sink.hello_event.notify_all()


def git_revision() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, timeout=5, cwd=Path(__file__).parent).stdout.strip()
    except Exception:
        return ""


def pause_points(scenario, steps: int):
    """[(step, [events at that step in schedule order])], ending with (steps, [])."""
    dt = scenario.dt_s
    by_step: dict[int, list] = {}
    for e in scenario.faults.events:
        k = min(_first_step_at(e.t_s, dt), steps)
        if k < steps:
            by_step.setdefault(k, []).append(e)
    pts = sorted(by_step.items())
    return pts + [(steps, [])]


def _first_step_at(t_s: float, dt: float) -> int:
    import math
    # the very comparison sim.simulate makes: event.t_s <= k * dt + 1e-9
    k = max(0, int(math.floor(t_s / dt)) - 2)
    while not t_s <= k * dt + 1e-9:
        k += 1
    return k


class Flight:
    """One law on one scenario: two child processes, the driver, the recorder."""

    link_options: LinkOptions | None = None   # signing, impairment, timeouts (link/options.py)
    well_known = True   # Foxglove's 3D/Log channels in the recording (off: tools/bench.py's A/B)
    # decode every record into the MCAP while flying (today's way before the spool; always with
    # --live, which serves what it decodes); keep_spool: also keep the raw spool (tests)
    inline = False
    keep_spool = False
    # derive the spool while flying (a SCHED_IDLE thread) instead of all of it after the
    # flight. Off: on 2 cores the derive is the bound either way (~60 µs of one core a step
    # against the compiled loop's ~55 µs), and deriving beside the loop slowed the recorded loop
    # from 18k to 11k steps/s for the same whole-run time (docs/benchmark.md, session 3)
    trail = False
    spin_by_process = None   # lockstep busy-poll per process, µs (default: spin_us for both)
    controller_args: tuple = ()   # more flags for the controller (tools/fdi_mavlink.py: --px4's
    # --alt-source)

    def __init__(self, scenario_path: Path, scenario, law: str, preset: str, out: Path,
                 realtime: bool = False, speed: float = 1.0, gcs: str = "none",
                 steps: int | None = None, quiet: bool = False, progress: bool = True,
                 spin_us: float = None, record: str = "vehicle", live=None,
                 px4: str | None = None, fdi: str | None = None):
        # px4 "estimate" / "truth": the pair speaks PX4's simulator protocol over TCP (the
        # vehicle listens on a free port, the autopilot flies on its filter or the truth)
        if px4 not in (None, "estimate", "truth"):
            raise ValueError(f"px4 must be None, 'estimate' or 'truth', got {px4!r}")
        if px4 is not None and realtime:
            raise ValueError("--px4 flies in lockstep only (no --realtime)")
        self.px4 = px4
        # the motor FDI (--fdi): None = the scenario's [fdi] mode, which the controller reads
        self.fdi = fdi
        self.scenario_path, self.scenario, self.law, self.preset = scenario_path, scenario, \
            law, preset
        self.out, self.realtime, self.speed, self.gcs = out, realtime, speed, gcs
        # scenario None: loaded in fly() while the children start, and ``out`` is then the
        # directory the scenario's own directory goes in
        self.steps = steps
        self.quiet, self.show_progress = quiet, progress
        spin_us = SPIN_US if spin_us is None else spin_us
        self.spin = ["--spin-us", repr(0.0 if realtime else float(spin_us))]
        if record not in RECORD_LEVELS:
            raise ValueError(f"record must be one of {RECORD_LEVELS}, got {record!r}")
        self.record = record
        off = record == "off"
        if self.spin_by_process:   # {"vehicle": us, "controller": us} (tools/bench.py)
            self.spin_of = {k: ["--spin-us", repr(float(v))]
                            for k, v in self.spin_by_process.items()}
        else:
            self.spin_of = {"vehicle": self.spin, "controller": self.spin}
        self.record_flags = {
            "vehicle": ["--no-record-frames"] if off else [],
            "controller": ([] if record == "full" else ["--no-record-frames"])
            + (["--no-record-internals"] if off else [])}
        self.live = live   # a recording.live.LiveServer, or None
        self.procs: dict[str, subprocess.Popen] = {}
        self.collectors: list[Collector] = []
        self.result: dict = {}

    def _spawn(self, process: str, argv: list[str], fds=()) -> subprocess.Popen:
        """One child, given its record socket, its tap state (a file both map: the vehicle's
        sim time is read from it here) and, unless its records are decoded here while flying,
        its spool file to append to."""
        import mmap
        import tempfile
        parent, child = socket.socketpair(socket.AF_UNIX, socket.SOCK_STREAM)
        parent.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        state = tempfile.TemporaryFile()   # unlinked: gone with the last process that maps it
        state.truncate(8 * TAP_STATE_WORDS)
        self.tap_states[process] = mmap.mmap(state.fileno(), 8 * TAP_STATE_WORDS)
        own = [child.fileno(), state.fileno()]
        cmd = [sys.executable, "-m", "quadftc_sitl.cli", *argv, "--record-fd",
               str(child.fileno()), "--tap-state-fd", str(state.fileno())]
        if self.spool is not None and not self.inline_recording:
            spool = os.open(Path(self.spool) / f"{process}.rec",
                            os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
            own.append(spool)
            cmd += ["--spool-fd", str(spool)]
        cmd += child_args(process, self.link_options)
        if self.quiet:
            cmd.append("--quiet")
        try:
            p = subprocess.Popen(cmd, pass_fds=(*own, *fds), stdout=subprocess.DEVNULL,
                                 stdin=subprocess.DEVNULL)
        finally:
            child.close()
            state.close()
            for fd in own[2:]:
                os.close(fd)
        self.socks[process] = parent
        self.procs[process] = p
        return p

    def _wait_hello(self, process: str, timeout: float = READY_TIMEOUT_S) -> dict:
        end = time.monotonic() + timeout
        with self.sink.lock:
            while process not in self.sink.hello:
                if self.procs[process].poll() is not None:
                    raise DriverError(f"{process} process exited with code "
                                      f"{self.procs[process].returncode} before it was ready")
                left = end - time.monotonic()
                if left <= 0:
                    raise DriverError(f"{process} process not ready after {timeout:g} s")
                self.sink.hello_event.wait(min(left, 0.2))
            return self.sink.hello[process]

    def _children_alive(self) -> bool:
        return all(p.poll() is None for p in self.procs.values())

    def _progress(self, force: bool = False) -> None:
        now = time.monotonic()
        if not self.show_progress or (not force and now < self._next_progress):
            return
        self._next_progress = now + 0.5
        t = self.sink.sim_ns * 1e-9
        wall = now - self.t_start
        rtf = t / wall if wall > 0 else 0.0
        end = "\n" if force or not sys.stderr.isatty() else ""
        print(f"\r[{self.law}] sim {t:8.2f} / {self.steps * self.scenario.dt_s:.2f} s   "
              f"wall {wall:7.2f} s   x{rtf:6.2f} real time ", end=end, file=sys.stderr,
              flush=True)

    def _start_children(self) -> None:
        """Both children at once, before this process loads anything heavy (the scenario
        loader imports numba): their start-up, the longest part of a short run, overlaps ours.
        The vehicle's listening sockets are bound here and inherited, so both ports are known
        before the vehicle runs; the record streams wait in their socket buffers until the
        collectors start."""
        mode = ["--realtime", "--speed", repr(self.speed)] if self.realtime else []
        sim_sock, sim_url = bind_for_child("tcpin:127.0.0.1:0" if self.px4
                                           else "udpin:127.0.0.1:0")
        cmd_sock, cmd_url = bind_for_child("udpin:127.0.0.1:0")
        bound = (sim_sock, cmd_sock)
        try:
            sim = ["--px4", sim_url] if self.px4 else ["--sim", sim_url]
            self._spawn("vehicle", ["vehicle", "--scenario", str(self.scenario_path),
                                    *sim, "--gcs", self.gcs, "--cmd", cmd_url,
                                    "--start-paused", *mode, *self.spin_of["vehicle"],
                                    *self.record_flags["vehicle"],
                                    "--bound", f"{sim_url}={sim_sock.fileno()}",
                                    "--bound", f"{cmd_url}={cmd_sock.fileno()}"],
                        fds=tuple(x.fileno() for x in bound))
        finally:
            for x in bound:
                x.close()
        sim = ["--px4", sim_url.replace("tcpin:", "tcp:"), "--state", self.px4] \
            if self.px4 else ["--sim", sim_url.replace("udpin:", "udpout:")]
        self._spawn("controller", ["controller", "--law", self.law, "--preset", self.preset,
                                   "--scenario", str(self.scenario_path), *sim,
                                   *self.spin_of["controller"],
                                   *self.record_flags["controller"],
                                   *(["--fdi", self.fdi] if self.fdi is not None else []),
                                   *self.controller_args])

    def fly(self) -> Path:
        self.procs, self.socks, self.collectors, self.tap_states = {}, {}, [], {}
        # wall time of each phase (s from the start of fly), in the stats: where a run's time
        # outside its flight loop goes
        self.t0 = time.monotonic()
        self.timing: dict[str, float] = {}
        from ..recording.spool import open_spool
        # the records are decoded here while flying (--live serves what it decodes; keep_spool:
        # a test records both ways), else each child appends them to its spool file, made now
        self.inline_recording = self.inline or self.live is not None
        try:
            if self.scenario is None:   # named now, loaded while the children start
                from ..scenario_path import scenario_name
                name = scenario_name(self.scenario_path)
                self.out = self.out / name
            self.out.mkdir(parents=True, exist_ok=True)
            path = self.out / f"{self.law}.mcap"
            self.spool = open_spool(path) if self.record != "off" and (
                not self.inline_recording or self.keep_spool) else None
            self._start_children()
            if self.scenario is None:
                from ..scenario import load_scenario
                self.scenario = load_scenario(self.scenario_path)
                if self.scenario.name != name:
                    raise DriverError(f"{self.scenario_path}: its name changed while it was "
                                      f"read ({name!r}, then {self.scenario.name!r})")
            sc = self.scenario
            self.steps = sc.steps if self.steps is None else min(self.steps, sc.steps)
            from ..recording.recorder import FlightRecorder
            from ..recording.wellknown import motors_of
            rec = FlightRecorder(path, flush_interval_s=1.0,
                                 motors=motors_of(sc.vehicle) if self.well_known else None,
                                 live=self.live)
        except BaseException:
            self._stop(None)
            raise
        if self.live is not None:
            self.live.reset(rec.schemas)
        self.sink = RecorderSink(rec, self.spool, self.inline_recording, trail=self.trail,
                                 vehicle_state=self.tap_states.get("vehicle"))
        self.sink.keep_spool = self.keep_spool
        driver = None
        try:
            rec.add_attachment(Path(sc.path).name, sc.source.encode(), "application/toml")
            rec.add_attachment("vehicle.toml", sc.vehicle.source.encode(), "application/toml")
            from ..recording.topics import FAULTS_SCHEMA, FAULTS_TOPIC
            rec.declare_json(FAULTS_TOPIC, FAULTS_SCHEMA)
            for process, sock in self.socks.items():
                c = Collector(sock, process, self.sink)
                c.start()
                self.collectors.append(c)
            self.sink.start()
            self._mark("recorder_open")
            urls = self._wait_hello("vehicle")["urls"]
            self._mark("vehicle_ready")
            self._wait_hello("controller")
            self._mark("controller_ready")
            rec.add_metadata("quadftc.run", {
                "scenario": sc.name, "scenario_path": str(self.scenario_path), "law": self.law,
                "preset": self.preset, "mode": "realtime" if self.realtime else "lockstep",
                "protocol": f"px4-tcp ({self.px4})" if self.px4 else "udp",
                "fdi": self.fdi if self.fdi is not None else sc.fdi,
                "speed": self.speed, "spin_us": self.spin[1], "record": self.record,
                "dt_s": sc.dt_s, "steps": self.steps,
                "duration_s": self.steps * sc.dt_s, "gcs": self.gcs,
                "vehicle_urls": json.dumps(urls), "git": git_revision(),
                "python": platform.python_version(), "platform": platform.platform()})
            driver = GroundScript(urls["cmd"].replace("udpin:", "udpout:"),
                                  SinkTap(self.sink, frames=self.record != "off"),
                                  sim_ns=lambda: self.sink.sim_ns)
            driver.abort = lambda: INTERRUPTED.is_set() or not self._children_alive()
            lo = self.link_options or LinkOptions()
            key = lo.key()   # the file's, or $QUADFTC_SIGNING_KEY (the children inherit it)
            if key is not None:
                from ..link import signing
                signing.enable(driver.ep.mav, key, driver.ep.link)
            rec.add_metadata("quadftc.link.options", lo.summary())   # never the key
            driver.wait_heartbeat()
            self._mark("heartbeat")
            try:
                self.result = self._drive(driver)
            except DriverError:
                died = self._died()
                if died is None or INTERRUPTED.is_set():
                    raise
                # the file is finished below all the same: say who stopped the flight, when
                raise DriverError(f"{died} at t = {self.sink.sim_ns * 1e-9:.3f} s; {path} "
                                  "holds the flight up to there") from None
            self._mark("flown")
        finally:
            self._stop(driver)
            self._finish_record(rec)
        return path

    def _died(self) -> str | None:
        """Which child ended while flying, and how (None: both alive)."""
        for name, p in self.procs.items():
            rc = p.poll()
            if rc is not None:
                if rc < 0:
                    try:
                        how = signal.Signals(-rc).name
                    except ValueError:
                        how = f"signal {-rc}"
                    return f"the {name} process was killed ({how})"
                return f"the {name} process exited with code {rc}"
        return None

    def _mark(self, what: str) -> None:
        self.timing[what] = round(time.monotonic() - self.t0, 4)

    def _drive(self, d: GroundScript) -> dict:
        sc = self.scenario
        dt = sc.dt_s
        injected = []
        self.t_start = time.monotonic()
        self._next_progress = 0.0
        current = 0
        for step, events in pause_points(sc, self.steps):
            if step != current:
                d.param_set("SIM_PAUSE_AT", step * dt)
                res, texts = d.command(193, (1,))
                if res != 0:
                    raise DriverError(f"DO_PAUSE_CONTINUE refused: {RESULT_NAMES.get(res)} "
                                      f"{texts}")
                d.wait_paused(step, self._progress)
                current = step
            for ev in events:
                res, texts = d.inject(ev)
                if res != 0:
                    raise DriverError(f"fault {ev} refused: {RESULT_NAMES.get(res)} {texts}")
                injected.append({"t_s": ev.t_s, "step": step, "motor": ev.motor,
                                 "loss": ev.loss})
        wall = time.monotonic() - self.t_start
        self._progress(force=True)
        return {"wall_s": wall, "sim_s": self.steps * dt,
                "rtf": self.steps * dt / wall if wall > 0 else 0.0,
                "steps_per_s": self.steps / wall if wall > 0 else 0.0, "injected": injected}

    def _stop(self, driver) -> None:
        for p in self.procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in self.procs.values():
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()
        self._mark("children_exited")
        for c in self.collectors:
            c.join(timeout=30)
        self.driver_frames_recorded = self.record != "off"
        if driver is not None:
            self.driver_counts = driver.ep.tap.counts_by_name()
            driver.close()
        else:
            self.driver_counts = {}

    def _finish_record(self, rec) -> None:
        try:
            try:
                self.sink.derive()
            except Exception as e:   # the spool stays for log recover; say so
                self.sink.errors.append(f"deriving the decoded channels: {e!r}")
            self._mark("derived")
            st = {"vehicle": self.sink.stats.get("vehicle", {}),
                  "controller": self.sink.stats.get("controller", {}),
                  "driver": {"counts": self.driver_counts,
                             "frames_recorded": self.driver_frames_recorded},
                  "run": self.result,
                  "collector_cpu_s": {c.process: round(c.cpu_s, 4) for c in self.collectors},
                  "derive_s": round(self.sink.derive_s, 4),   # after the flight
                  "derive_precoded": self.sink.precoded,      # ... JSON by its 2nd process
                  "derive_trailed": self.sink.trailed,        # records derived while flying
                  "derive_trail_cpu_s": round(self.sink.trail_cpu_s, 4),   # ... and its CPU
                  "timing": self.timing,
                  "errors": self.sink.errors,
                  "exit_codes": {k: p.returncode for k, p in self.procs.items()}}
            self.stats = st
            with self.sink.lock:
                if not rec.closed:
                    if self.live is not None:
                        st["live"] = self.live.stats()
                    rec.add_metadata("quadftc.link.stats",
                                     {k: json.dumps(v) for k, v in st.items()})
        finally:
            with self.sink.lock:
                rec.close()
            self._mark("closed")


def flight_counts(stats: dict, all_counted: bool = False) -> dict[str, int]:
    """Frames per MCAP raw topic as the processes counted them (vehicle, controller, driver),
    of the processes whose frames were recorded (``all_counted``: of every process)."""
    out = {}
    for proc in ("vehicle", "controller", "driver"):
        st = stats.get(proc, {})
        if not all_counted and not st.get("frames_recorded", True):
            continue
        for k, n in st.get("counts", {}).items():
            link, d = k.split("/")
            out[f"/{link}/{d}/raw"] = out.get(f"/{link}/{d}/raw", 0) + n
    return out


def run_flights(scenario_arg, laws, preset="tuned", out="flights", realtime=False, speed=1.0,
                gcs="none", steps=None, quiet=False, progress=True, report=True,
                spin_us=None, record="vehicle", link_options: LinkOptions | None = None,
                live=None, px4: str | None = None, load_logs: bool = True,
                figures=True, fdi: str | None = None) -> dict:
    """Fly ``laws`` on a scenario, one pair of nodes each; the report (unless ``report`` is
    false) with its figures in ``figures`` (True: OUT/<scenario>/, None: no figures).
    ``load_logs=False`` (``quadftc run --no-report``): the flights' FlightLogs are not read
    back (``logs`` is empty). ``fdi``: off / watch / supervise, None = the scenario's."""
    # nothing heavy is imported before the first flight's children are started (Flight.fly)
    from ..scenario_path import resolve_scenario
    path = resolve_scenario(scenario_arg)
    sc = None if path.is_file() else _load(path)   # a missing file: its clear error, now
    root = Path(out)
    logs, results = {}, {}
    # a cold cache is compiled here, once, with its progress on stderr, before any node
    # starts: the nodes then only load it, well inside READY_TIMEOUT_S. A warm one is asked
    # without numba, so the nodes start at once (their start is the run's fixed cost)
    from ..core.jitcache import cache_is_warm
    if not cache_is_warm():
        from ..sim import ensure_compiled
        ensure_compiled()
    for law in laws:
        f = Flight(path, sc, law, preset, root if sc is None else root / sc.name,
                   realtime, speed, gcs, steps, quiet, progress, spin_us, record, live, px4,
                   fdi)
        if link_options is not None:
            f.link_options = link_options
        mcap = f.fly()
        sc, out_dir = f.scenario, f.out
        st = f.stats
        if INTERRUPTED.is_set():
            raise KeyboardInterrupt
        v = st["vehicle"]
        results[law] = {"mcap": str(mcap), **f.result,
                        "vehicle": {k: v.get(k) for k in ("steps", "resends", "stale", "late",
                                                          "refused")}}
        if progress:
            print(f"[{law}] {mcap}: {f.result.get('steps_per_s', 0):.0f} steps/s, "
                  f"resends {v.get('resends')}, late {v.get('late')}, refused "
                  f"{v.get('refused')}", file=sys.stderr, flush=True)
        if record != "off" and load_logs:   # no internals recorded: no FlightLog
            from ..recording.flightlog import load_flight
            logs[law] = load_flight(mcap)[0]
    if report and logs:
        from ..analysis import compare
        fig_dir = out_dir if figures is True else figures
        compare.report(sc, logs, out_dir=fig_dir, json_path=out_dir / "comparison.json")
    return {"scenario": sc, "logs": logs, "results": results, "out_dir": out_dir}


def _load(path):
    from ..scenario import load_scenario
    return load_scenario(path)


def register(sub) -> None:
    from ..cliargs import add_figures, add_laws, add_preset, add_scenario
    p = sub.add_parser("run", help="fly a scenario end to end over MAVLink/UDP",
                       description=__doc__.split("\n\n")[0])
    add_scenario(p)
    add_laws(p)
    add_preset(p)
    p.add_argument("--realtime", action="store_true", help="pace by the wall clock")
    p.add_argument("--speed", type=float, default=None,
                   help="real-time factor (implies --realtime)")
    p.add_argument("--out", default="flights", metavar="DIR",
                   help="output directory: OUT/<scenario>/<law>.mcap, the table's JSON and the "
                        "figures (default flights)")
    add_figures(p, "OUT/<scenario>/")
    p.add_argument("--gcs", default="udpout:127.0.0.1:14550",
                   help="the vehicle's ground-station link, to watch a flight in QGC "
                        "(default udpout:127.0.0.1:14550; 'none')")
    p.add_argument("--steps", type=int, default=None, help="fly only this many steps")
    p.add_argument("--no-report", action="store_true", help="skip the table and figures")
    p.add_argument("--spin-us", type=float, default=SPIN_US,
                   help=f"lockstep busy-poll before blocking, both processes (default "
                        f"{SPIN_US:g} us: spinning through the wait, the fastest on 2 cores; "
                        "0: block at once, no busy core, slowest)")
    p.add_argument("--record", default="vehicle", choices=RECORD_LEVELS,
                   help="vehicle (default): every frame as the vehicle and the driver saw "
                        "them, and the controller's internals; full: also the controller's "
                        "side of the sim link; off: counts and metadata only (no report)")
    p.add_argument("--quiet", action="store_true", help="children's log lines off")
    p.add_argument("--px4", nargs="?", const="estimate", default=None,
                   choices=("estimate", "truth"),
                   help="fly the pair over PX4's simulator protocol on TCP (vehicle --px4 on a "
                        "free port, controller --px4 on its estimator, or 'truth'); lockstep "
                        "only; the recorded attitude is the truth either way")
    p.add_argument("--live", nargs="?", const="127.0.0.1:8765", default=None,
                   metavar="HOST:PORT",
                   help="also serve the flight to Foxglove over its WebSocket protocol "
                        "(default 127.0.0.1:8765): the recording's channels, thinned to 20 Hz "
                        "of simulated time, and the 3D/Log channels; never slows the flight")
    from ..cliargs import add_fdi
    add_fdi(p, "the scenario's [fdi] mode (off if it has none; motor_loss_hover*: supervise)")
    add_run_link_args(p)
    p.set_defaults(func=main)


def main(args) -> int:
    from ..cliargs import check_laws, check_preset, fdi_of, figures_of, laws_of, scenario_of
    from ..core.laws import BUILTIN_TITLES
    if args.law and all(x in BUILTIN_TITLES for x in args.law):
        # built-in names need no registry: it imports numba (~0.4-0.8 s of CPU here that the
        # two children, starting at the same time, would wait for on two cores)
        laws = tuple(args.law)
    else:
        from ..controllers import LAWS
        laws = tuple(laws_of(args, LAWS))
        check_laws(laws)
    check_preset(args.preset)
    fdi_of(args, "off")   # a bad --fdi is refused before anything starts
    scenario = scenario_of(args)
    realtime = args.realtime or args.speed is not None
    if args.px4 and realtime:
        print("quadftc run: --px4 flies in lockstep only (no --realtime/--speed)",
              file=sys.stderr)
        return 2
    speed = 1.0 if args.speed is None else args.speed
    if not 0.01 <= speed <= 1000:
        print("quadftc run: --speed must be in [0.01, 1000]", file=sys.stderr)
        return 2
    try:
        Flight.link_options = LinkOptions.from_args(args)
    except (OptionError, ValueError) as e:
        print(f"quadftc run: {e}", file=sys.stderr)
        return 2

    live = None
    if args.live is not None:
        from ..recording.live import LiveServer
        try:
            live = LiveServer(args.live)
        except Exception as e:   # a bad address, a port in use
            print(f"quadftc run: {e}" if str(e).startswith("--live") else
                  f"quadftc run: --live {args.live}: {e}", file=sys.stderr)
            return 2
    interrupted = install_interrupt_handlers("quadftc run")
    try:
        run_flights(scenario, laws, args.preset, args.out, realtime, speed, args.gcs,
                    args.steps, args.quiet, True, not args.no_report, args.spin_us,
                    args.record, live=live, px4=args.px4, load_logs=not args.no_report,
                    figures=figures_of(args, True), fdi=args.fdi)
    except DriverError as e:
        if interrupted():
            print("quadftc run: interrupted; the flight file is complete", file=sys.stderr)
            return 130
        print(f"quadftc run: error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("quadftc run: interrupted; the flight file is complete", file=sys.stderr)
        return 130
    finally:
        if live is not None:
            live.close()
    return 0


def install_interrupt_handlers(prog: str):
    """SIGINT/SIGTERM set :data:`INTERRUPTED` (nothing is raised at a random point, so the
    recorder is never cut in the middle of a write); the flight stops at the driver's next wait
    and its MCAP is finished.  Later signals only say so: a second Ctrl-C, or ``timeout -s INT``
    re-sending a signal the child already had, never costs the file.  SIGQUIT (Ctrl-\\) still
    kills at once.  Returns ``interrupted() -> bool``."""
    INTERRUPTED.clear()

    def handler(signum, frame):
        if not INTERRUPTED.is_set():
            INTERRUPTED.set()
            print(f"\n{prog}: interrupted: stopping the flight and finishing its file "
                  f"(a few seconds; Ctrl-\\ kills)", file=sys.stderr, flush=True)
            return
        print(f"{prog}: still finishing the flight file, please wait", file=sys.stderr,
              flush=True)

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
    return INTERRUPTED.is_set
