"""In-process flight: plant and flight controller assembled from a scenario, and flown.

Above ``core/`` (plant, wire, mixer) and ``controllers/`` (laws, flight controller): this is where
a scenario becomes a plant and a controller. Each step k (t = k dt): fault events due by t take
effect; the plant's state goes through the wire model (what HIL_STATE_QUATERNION carries); the
flight controller answers motor commands, which go through the wire model again (what
HIL_ACTUATOR_CONTROLS carries); the plant integrates one step. The two-process SITL does exactly
this over UDP, calling :func:`vehicle_observation`, :func:`controller_step` and
:func:`vehicle_step`; :func:`simulate` runs the same compiled functions in one compiled loop
(``controllers/closedloop.py``) for a built-in law, or a Python loop over the three functions for a
plain-Python law, so both give the same trajectory.
"""
from __future__ import annotations

import os
import subprocess
import sys
import tempfile

import numpy as np

from .controllers import AxisModel, make_law
from .controllers.closedloop import (C_REFUSED_COMMANDS, C_REFUSED_STATES, C_STEPS,
                                     flight_arrays)
from .controllers.flight import FlightController
from .core import jit, wire
from .core import plant as core_plant
from .core.jit import entry
from .core.plant import Plant
from .core.vehicle import Mixer
from .core.wire import (HilState, Observation, body_rates_to_euler, decode_motors,
                        decode_state_into_obs, encode_motors, euler_to_quaternion,
                        observation_of, quaternion_to_euler)
from .logrow import FlightLog
from .scenario import Scenario

PROGRESS_EVERY = 5000   # steps between progress(k, n) calls


def ensure_compiled() -> None:
    """Load (or, on a cold cache, compile, saying so on stderr) the flight core."""
    from .controllers import LAWS
    from .controllers import closedloop, flight
    from .core import plant, reference_jit, wire
    sentinels = [plant.plant_step, plant.encode_plant_into, wire.decode_state_into,
                 wire.euler_rates_into,
                 wire.encode_controls_into, wire.decode_controls_into, reference_jit.reference_into,
                 flight.flight_output, plant.vehicle_state_frame, plant.vehicle_controls_frame,
                 wire.pack_state_frame, wire.pack_controls_frame, wire.parse_state_frame,
                 wire.parse_controls_frame, wire.frame_into, wire.record_into,
                 closedloop.state_frame_in, closedloop.controls_frame_out]
    for cls in LAWS.values():
        sentinels += [cls.step, cls.internals_into, cls.fly, cls.frame]
    jit.warm("core", sentinels, _warm_up)


def _warm_up(stage=lambda label: None, processes: int | None = None) -> None:
    """Every compiled function once, on a cold cache (``stage(label)`` after each part: the
    progress of a cold compile). On two cores in two processes at once, each compiling its
    own part into the one cache, the second one (:func:`warm_part`) started first:

    ============================  =============================================================
    here                          second process
    ============================  =============================================================
    the wire functions both       (starting)
    sides call (frames, records)
    the controller's side: one    the vehicle's side: the plant's step (both plant models), its
    law of each law module        state, its two frame functions
    through the shells, the
    controller's frame halves
    the laws of half the law      the laws of the other modules: each one's flight loop
    modules: each one's flight    (``fly``) and frame function (``frame``)
    loop and frame function
    ============================  =============================================================

    Numba keeps a function's compiled specialisations in one index file per function, which
    two processes adding different specialisations would race on; so what the two compile at
    once is disjoint but for a few small wire functions, which have one specialisation each
    (``core/jit.py``, ``_Dispatcher``): if both compile one, both write the same entry. The laws
    of one module go to one process (their helpers, such as ``nftsmc.surface``, take one
    specialisation per law). The laws' flight loops call the plant's step, so they wait for
    the vehicle's side to be in the cache. With no core free (one core, or a loaded machine:
    :func:`_free_cores`; ``processes`` = 1 or 2 decides instead), or if the second process
    cannot start or fails, all of it here, one part after the other.
    """
    from .controllers import LAWS
    jit.assume_warm("core")   # (ensure_compiled in simulate() below: not this again)
    groups: dict[str, list[str]] = {}
    for name, cls in LAWS.items():
        groups.setdefault(cls.step.__module__, []).append(name)
    mine, theirs = _split(list(groups.values()))
    if processes is None:
        processes = 2 if _free_cores() >= 0.5 else 1
    child = _start_warm_child(theirs) if processes > 1 and theirs else None
    if child is None:
        mine, theirs = mine + theirs, []
    _warm_wire()
    for names in groups.values():
        _warm_controller_side(names[0])
    if child is None or not _child_says(child, "vehicle"):
        _warm_vehicle_side()
        if child is not None:   # it failed: its laws here too
            mine, theirs, child = mine + theirs, [], _ended(child)
    stage("core")
    for name in mine:
        _warm_law(name)
        stage(name)
    if child is not None:
        if not _child_says(child, "done"):
            _ended(child)
            for name in theirs:
                _warm_law(name)
        else:
            child.wait()
        stage(" ".join(theirs))


def _split(groups: list[list[str]]) -> tuple[list[str], list[str]]:
    """Whole groups of laws for here and for the second process, their counts balanced."""
    here: list[str] = []
    there: list[str] = []
    for g in sorted(groups, key=len, reverse=True):
        (here if len(here) <= len(there) else there).extend(g)
    return here, there


def _free_cores() -> float:
    """This process's cores less the work on them: the idle share of the CPUs over a 0.2 s
    sample of ``/proc/stat`` (Linux), else the load average. The second compiling process is
    started with half a core free or more: on the shared 2-core VM two processes took 21-31 s
    against one's 52-62 s at load 1.0-1.4, as long at 1.7, and longer at 3.4-4.7
    (docs/benchmark.md, "The cold compile again"). The load average lags by a minute: right
    after a benchmark it said 1.5 on an idle machine, and one process took 37 s against two's
    20 s; the sample sees the machine as it is."""
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:   # not Linux
        cores = os.cpu_count() or 1
    idle = _idle_cpus()
    if idle is not None:
        return min(cores, idle)
    try:
        load = os.getloadavg()[0]
    except (AttributeError, OSError):
        load = 0.0
    return cores - load


def _idle_cpus(seconds: float = 0.2) -> float | None:
    """How many of the machine's CPUs were idle over ``seconds`` (``/proc/stat``'s first
    line: idle + iowait of the total), None where there is no ``/proc/stat``."""
    import time

    def sample():
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:9]]
        return v[3] + v[4], sum(v)

    try:
        i0, t0 = sample()
        time.sleep(seconds)
        i1, t1 = sample()
    except (OSError, ValueError, IndexError):
        return None
    if t1 <= t0:
        return None
    return (i1 - i0) / (t1 - t0) * (os.cpu_count() or 1)


def _start_warm_child(names: list[str]):
    """The second process of a cold compile (:func:`warm_part`), or None if it cannot start.
    It compiles into the same cache: the directory follows from the same source and
    environment (``core/jitcache.py``)."""
    code = f"from quadftc_sitl.sim import warm_part; warm_part({names!r})"
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))   # this very package
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        p for p in (root, os.environ.get("PYTHONPATH")) if p))
    err = tempfile.TemporaryFile("w+")   # not a pipe: nobody reads it while it runs
    try:
        child = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.DEVNULL,
                                 stdout=subprocess.PIPE, stderr=err, text=True, env=env)
    except OSError:
        err.close()
        return None
    child.err_file = err
    return child


def _child_says(child, word: str) -> bool:
    """Wait for the second process's line ``word`` (a part of it done); False if it ended
    first (it failed: what it said on stderr is shown)."""
    for line in child.stdout:
        if line.strip() == word:
            return True
    child.wait()
    child.err_file.seek(0)
    err = child.err_file.read()
    print(f"\nquadftc: the second compiling process failed ({child.returncode}): "
          f"{err.strip()[-300:]}; compiling its part here", file=sys.stderr, flush=True)
    return False


def _ended(child) -> None:
    if child.poll() is None:
        child.kill()
    child.wait()
    return None


def warm_part(names: list[str]) -> None:
    """The second process of a cold compile (:func:`_warm_up`): the vehicle's side, then the
    laws ``names``, saying ``vehicle`` and ``done`` on stdout as each part is in the cache."""
    jit.assume_warm("core")   # simulate()'s ensure_compiled must not compile the whole again
    _warm_vehicle_side()
    print("vehicle", flush=True)
    for name in names:
        _warm_law(name)
    print("done", flush=True)


def _frame_buffers():
    u8, i64 = np.uint8, np.int64
    return (np.zeros(wire.MAV_MAX_FRAME, u8), np.zeros(1 << 16, u8),
            np.zeros(wire.T_COUNTS + 10, i64), np.zeros(256, u8), np.zeros(wire.N_HDR, i64))


def _warm_wire() -> None:
    """The wire functions both sides' frame functions call (with the types they call them
    with; what a frame holds does not matter to a compile)."""
    buf, block, tap, pay, h = _frame_buffers()
    wire.record_into(block, tap, 0, 0, 0, 0, 0, buf, 0)
    wire.frame_into(block, tap, True, 0, 0, 0, 0, buf, 0)
    wire.check_frame(buf, 0, 0, 0, 0, pay, h)
    wire.finish_frame(buf, 0, 1, 0, 0, 0, 0)
    wire.decode_controls_into(np.zeros(wire.N_CONTROLS), 4, 0.0, 1.0, False, np.zeros(4))
    wire.f32(0.0)


def _warm_controller_side(name: str) -> None:
    """The law ``name``'s step and internals through the controller's shells, the shared
    controller code they call, and the controller process's frame halves (link/controller_node.py
    FrameSteps: ``state_frame_in``, ``controls_frame_out``)."""
    from .controllers.closedloop import controls_frame_out, frame_scratch, state_frame_in
    from .controllers.flight import lag_compensate_into
    from .scenario import DEFAULT_SCENARIO, load_scenario
    sc = load_scenario(DEFAULT_SCENARIO)
    fc = assemble_controller(sc, name, "tuned")
    controller_step(fc, HilState(0, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0, 0, 0, 0, 0, 0))
    fc.law.internals()
    buf, block, tap, _, _ = _frame_buffers()
    wire.euler_rates_into(fc.obs)          # the rigid body's rates (the flight loops call it)
    lag_compensate_into(fc.const.lead, np.zeros(3), fc.lead)
    s = frame_scratch(len(fc.law.INTERNALS))
    tu = state_frame_in(buf, 0, s)
    controls_frame_out(fc.const, tu, 0.0, buf, 0, buf, (0, 0, 0, 0, 0), s, block, tap,
                       (True, True), 0)
    fc.reset()


def _warm_vehicle_side() -> None:
    """The plant's step (one function for both plant models), its state through the wire
    model, and the vehicle process's two frame functions (link/simlink.py HalfSteps)."""
    from .core.faults_jit import set_loss
    from .scenario import DEFAULT_SCENARIO, load_scenario
    plant = assemble_plant(load_scenario(DEFAULT_SCENARIO))
    vehicle_step(plant, (0.0,) * 16)
    vehicle_observation(plant)
    set_loss(plant.arrays.loss, 0, 0.0)        # what only the flight loops call of the plant
    core_plant.time_usec_of(0, plant.dt)
    buf, block, tap, pay, h = _frame_buffers()
    f, i = np.zeros(7), np.zeros(wire.N_INTS, np.int64)
    wire.pack_state_frame(buf, pay, 0, 0, 0, 0, f, i)
    core_plant.vehicle_state_frame(plant.const, plant.arrays, 0, 0, 0, 0, f, i, pay, buf,
                                   block, tap, True, 0, 0, 0)
    core_plant.vehicle_controls_frame(plant.const, plant.arrays, 0, buf, 0, 0, pay, h,
                                      np.zeros(wire.N_CONTROLS), np.zeros(4), block, tap, True, 0,
                                      0, 0)
    wire.parse_controls_frame(buf, 0, pay, h, np.zeros(wire.N_CONTROLS))


def _warm_law(name: str) -> None:
    """The law ``name``'s own compiled functions: its flight loop (a tiny flight), its step and
    internals (if not done yet) and its frame function, as FrameSteps calls it."""
    from .controllers.closedloop import frame_scratch
    from .scenario import DEFAULT_SCENARIO, load_scenario
    sc = load_scenario(DEFAULT_SCENARIO)
    simulate(sc, name, steps=2)
    fc = assemble_controller(sc, name, "tuned")
    law = fc.law
    controller_step(fc, HilState(0, (1.0, 0.0, 0.0, 0.0), 0.0, 0.0, 0.0, 0, 0, 0, 0, 0, 0))
    law.internals()
    tx, block, tap, _, _ = _frame_buffers()
    s = frame_scratch(len(law.INTERNALS))
    type(law).frame((law.g, law.model, law.dt, law.torque_limit, law.state),
                    (fc.const, fc.ref_offsets, fc.ref_sines, fc.lead), tx, 0, tx,
                    (0, 0, 0, 0, 0), s, block, tap, (True, True), 0)


def assemble_controller(scenario: Scenario, law: str, preset: str = "tuned",
                        **overrides) -> FlightController:
    """The controller :func:`build_controller` returns, its compiled steps not yet loaded
    (they load on its first step): for loops that load them themselves (``px4sim``)."""
    v = scenario.vehicle
    model = AxisModel.of(v.inertia_kg_m2, v.drag[3:])
    lim = Mixer(v).torque_limit
    attitude_law = make_law(law, model, scenario.dt_s, preset, torque_limit=lim, **overrides)
    return FlightController(attitude_law, v, scenario.reference)


def assemble_plant(scenario: Scenario) -> Plant:
    """The plant :func:`build_plant` returns, its compiled steps not yet loaded."""
    return Plant(scenario.plant_vehicle(), scenario.dt_s, scenario.disturbance,
                 scenario.initial_attitude_rad, scenario.reference.altitude_m)


def build_controller(scenario: Scenario, law: str, preset: str = "tuned",
                     **overrides) -> FlightController:
    """The controller side: a law on the *nominal* model (the controller does not know faults
    or the inertia mismatch), the shared altitude hold and the mixer."""
    ensure_compiled()
    fc = assemble_controller(scenario, law, preset, **overrides)
    # one step and a reset: numba loads the compiled steps now (~1 s), not on the first state
    # a link process answers (a real-time flight would count that pause as a lost link)
    controller_step(fc, vehicle_observation(assemble_plant(scenario)))
    fc.reset()
    quaternion_to_euler(euler_to_quaternion(0.0, 0.0, 0.0))   # setpoints, attitude targets
    fc.reference.at(0.0)
    return fc


def build_plant(scenario: Scenario) -> Plant:
    ensure_compiled()
    plant = assemble_plant(scenario)
    spare = assemble_plant(scenario)   # load the compiled steps now, as above
    vehicle_observation(spare)
    vehicle_step(spare, (0.0,) * 16)
    spare.faults.set(0, 0.0)
    spare.mixer.saturate(spare.last_u)
    euler_to_quaternion(0.0, 0.0, 0.0)
    return plant


# -- one step, split the way the two-process SITL splits it ------------------------------------
# The vehicle process (link/vehicle_node.py) and the controller process (link/controller_node.py)
# call exactly these, in this order, so a flight over UDP equals ``simulate`` to the bit.

def vehicle_observation(plant: Plant) -> HilState:
    """Vehicle side, before step k: the truth state as HIL_STATE_QUATERNION carries it."""
    return plant.hil_state()


def controller_step(fc: FlightController, hil: HilState) -> tuple[Observation, tuple]:
    """Controller side: HIL_STATE_QUATERNION fields -> (observation, HIL_ACTUATOR_CONTROLS
    controls, 16 float32 values). Steps the law once. ValueError for an unusable state."""
    decode_state_into_obs(hil, fc.obs)
    if fc.const.body_rates:
        body_rates_to_euler(fc.obs)
    u = fc.update_array()
    v = fc.vehicle
    return observation_of(fc.obs), encode_motors(u, v.u_min, v.u_max,
                                                 v.command_map == "speed")


def vehicle_step(plant: Plant, controls):
    """Vehicle side, step k: decode the controls and integrate one step. An unusable command
    (NaN, inf, outside [0, 1]) is refused and counted; the plant holds the last good one.
    Returns the motor commands taken, or None if the command was refused."""
    v = plant.vehicle
    u = decode_motors(controls, v.u_min, v.u_max, speed=v.command_map == "speed")
    if u is None:
        plant.accept(None)   # counts the refusal in plant.rejected_commands
    plant.step(u)
    return u


def _events(scenario: Scenario):
    ev = scenario.faults.events
    return (np.array([e.t_s for e in ev], dtype=np.float64),
            np.array([e.motor for e in ev], dtype=np.int64),
            np.array([e.loss for e in ev], dtype=np.float64))


def simulate(scenario: Scenario, law: str, preset: str = "tuned", steps: int | None = None,
             progress=None, stop=None, **overrides) -> FlightLog:
    """Fly ``scenario`` with ``law`` (a registered name or ``package.module:Class``) in process.
    ``steps`` shortens the flight (tests); ``progress(k, n)`` is called every few thousand steps.
    ``stop(out, k0, k1)``, if given, is called after each piece of steps k0..k1-1 has been flown
    (``out``: the :class:`FlightArrays` being filled); it returns None to go on or a step
    i in [k0, k1) to end the flight there (the log then holds steps 0..i): a campaign stops a
    flight once it is lost. ``extra`` of the log holds the flight's counters (refused
    commands/states)."""
    ensure_compiled()
    fc = assemble_controller(scenario, law, preset, **overrides)
    plant = assemble_plant(scenario)
    n = scenario.steps if steps is None else max(0, min(steps, scenario.steps))
    lw = fc.law
    out = flight_arrays(n, len(lw.INTERNALS))
    if lw.compiled:
        args = ((lw.g, lw.model, lw.dt, lw.torque_limit, lw.state),
                (fc.const, fc.ref_offsets, fc.ref_sines, fc.lead), (plant.const, plant.arrays),
                _events(scenario))
        fly = entry(type(lw).fly, *args, 0, 0, out, key=type(lw))
        k = 0
        pieces = progress is not None or stop is not None
        while k < n:
            k1 = min(n, k + PROGRESS_EVERY) if pieces else n
            if progress is not None:
                progress(k, n)
            got = fly(*args, k, k1, out)
            if stop is not None and got > k:
                i = stop(out, k, got)
                if i is not None:
                    n = int(i) + 1
                    break
            if got < k1:
                n = got
                break
            k = k1
    else:
        n = _python_loop(scenario, fc, plant, n, out, progress, stop)
    c = out.counters
    return FlightLog(lw.name, scenario.name, out.t[:n], out.attitude[:n], out.reference[:n],
                     out.error[:n], out.motors[:n], out.losses[:n],
                     {name: out.internals[:n, i, :] for i, name in enumerate(lw.INTERNALS)},
                     scenario.faults.onsets(),
                     {"refused_commands": int(c[C_REFUSED_COMMANDS]),
                      "refused_states": int(c[C_REFUSED_STATES])})


def land_faults(plant, events, ei: int, t: float) -> int:
    """Apply every scheduled fault event due by time ``t`` from index ``ei``; the next index."""
    while ei < len(events) and events[ei].t_s <= t + 1e-9:
        plant.faults.set(events[ei].motor, events[ei].loss)
        ei += 1
    return ei


def _python_loop(scenario, fc, plant, n, out, progress, stop=None) -> int:
    """The same steps as the compiled loop, for a plain-Python law (slower, same functions)."""
    events = list(scenario.faults.events)
    ei = 0
    names = fc.law.INTERNALS
    for k in range(n):
        t = k * scenario.dt_s
        ei = land_faults(plant, events, ei, t)
        hil = vehicle_observation(plant)
        obs, controls = controller_step(fc, hil)   # a law's bad output: ValueError, said so
        out.losses[k] = plant.faults.loss
        u_wire = vehicle_step(plant, controls)
        if u_wire is None:
            out.counters[C_REFUSED_COMMANDS] += 1
        st = fc.last
        out.t[k] = t
        out.attitude[k] = obs.attitude
        out.reference[k] = st.reference
        out.error[k] = st.error
        out.torques[k] = st.torques
        out.thrust[k] = st.thrust
        out.motors[k] = plant.arrays.last_u
        ints = fc.law.internals()
        for i, name in enumerate(names):
            out.internals[k, i] = ints[name]
        out.counters[C_STEPS] += 1
        if progress is not None and k % PROGRESS_EVERY == 0:
            progress(k, n)
        if stop is not None and ((k + 1) % PROGRESS_EVERY == 0 or k + 1 == n):
            i = stop(out, (k // PROGRESS_EVERY) * PROGRESS_EVERY, k + 1)
            if i is not None:
                return int(i) + 1
    return n
