"""In-process flight: plant and flight controller in one loop, no network.

Each step k (t = k dt): fault events due by t take effect; the plant's state goes through the
wire model (``wire.encode_state`` / ``decode_state``, what HIL_STATE_QUATERNION carries); the
flight controller answers motor commands, which go through ``wire.encode_motors`` /
``decode_motors`` (what HIL_ACTUATOR_CONTROLS carries); the plant integrates one step. The
two-process SITL does exactly this over UDP, so both give the same trajectory.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..controllers import AxisModel, make_law
from ..controllers.flight import FlightController
from ..scenario import Scenario
from .plant import Plant
from .vehicle import Mixer
from .wire import (HilState, Observation, decode_motors, decode_state, encode_motors,
                   encode_state)


@dataclass
class FlightLog:
    """A flight as arrays (one row per step): what the comparison, figures and tests read."""
    law: str
    scenario: str
    t: np.ndarray
    attitude: np.ndarray        # (n, 3) rad, paper frame
    reference: np.ndarray       # (n, 3)
    error: np.ndarray           # (n, 3) wrapped
    motors: np.ndarray          # (n, 4) commanded (as the plant received them)
    losses: np.ndarray          # (n, 4) in force
    internals: dict[str, np.ndarray] = field(default_factory=dict)   # name -> (n, 3)
    fault_times: list[float] = field(default_factory=list)
    extra: dict = field(default_factory=dict)


class FlightLogBuilder:
    """Collects the in-process loop's per-step rows into a :class:`FlightLog` (a flown SITL
    flight is rebuilt from its MCAP by ``recording.flightlog.load_flight`` instead)."""

    def __init__(self):
        self.t, self.att, self.ref, self.err, self.u, self.loss = [], [], [], [], [], []
        self.internals: dict[str, list] = {}

    def add(self, t, att, ref, err, u, loss, internals):
        self.t.append(t)
        self.att.append(att)
        self.ref.append(ref)
        self.err.append(err)
        self.u.append(u)
        self.loss.append(loss)
        for k, v in internals.items():
            self.internals.setdefault(k, []).append(v)

    def finish(self, law: str, scenario: Scenario) -> FlightLog:
        return FlightLog(law, scenario.name, np.array(self.t), np.array(self.att),
                         np.array(self.ref), np.array(self.err), np.array(self.u),
                         np.array(self.loss),
                         {k: np.array(v) for k, v in self.internals.items()},
                         scenario.faults.onsets())


def build_controller(scenario: Scenario, law: str, preset: str = "tuned",
                     **overrides) -> FlightController:
    """The controller side: a law on the *nominal* model (the controller does not know faults
    or the inertia mismatch), the shared altitude hold and the mixer."""
    v = scenario.vehicle
    model = AxisModel(v.inertia_kg_m2, v.drag[3:])
    lim = Mixer(v).torque_limit
    attitude_law = make_law(law, model, scenario.dt_s, preset, torque_limit=lim, **overrides)
    return FlightController(attitude_law, v, scenario.reference)


def build_plant(scenario: Scenario) -> Plant:
    return Plant(scenario.plant_vehicle(), scenario.dt_s, scenario.disturbance,
                 scenario.initial_attitude_rad, scenario.reference.altitude_m)


# -- one step, split the way the two-process SITL splits it ------------------------------------
# The vehicle process (link/vehicle_node.py) and the controller process (link/controller_node.py)
# call exactly these, in this order, so a flight over UDP equals ``simulate`` to the bit.

def vehicle_observation(plant: Plant) -> HilState:
    """Vehicle side, before step k: the truth state as HIL_STATE_QUATERNION carries it."""
    return encode_state(plant.time_usec, plant.state, plant.specific_force_z())


def controller_step(fc: FlightController, hil: HilState) -> tuple[Observation, tuple]:
    """Controller side: HIL_STATE_QUATERNION fields -> (observation, HIL_ACTUATOR_CONTROLS
    controls, 16 float32 values). Steps the law once."""
    obs = decode_state(hil)
    u = fc.update(obs)
    v = fc.vehicle
    return obs, encode_motors(u, v.u_min, v.u_max, v.command_map == "speed")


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


def simulate(scenario: Scenario, law: str, preset: str = "tuned", steps: int | None = None,
             progress=None, **overrides) -> FlightLog:
    """Fly ``scenario`` with ``law`` in process. ``steps`` shortens the flight (tests)."""
    fc = build_controller(scenario, law, preset, **overrides)
    plant = build_plant(scenario)
    n = scenario.steps if steps is None else min(steps, scenario.steps)
    events = list(scenario.faults.events)
    ei = 0
    rec = FlightLogBuilder()
    for k in range(n):
        t = k * scenario.dt_s
        while ei < len(events) and events[ei].t_s <= t + 1e-9:
            plant.faults.set(events[ei].motor, events[ei].loss)
            ei += 1
        hil = vehicle_observation(plant)
        obs, controls = controller_step(fc, hil)
        loss = plant.faults.snapshot()
        u_wire = vehicle_step(plant, controls)   # the commands as the plant received them
        st = fc.last
        rec.add(t, obs.attitude, st.reference, st.error, u_wire, loss, fc.law.internals())
        if progress is not None and k % 5000 == 0:
            progress(k, n)
    return rec.finish(law, scenario)
