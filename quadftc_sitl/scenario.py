"""Scenario files (``scenarios/*.toml``): reference, faults, uncertainty, duration.

Example (see ``scenarios/scenario1.toml``)::

    name = "scenario1"
    duration_s = 100.0
    dt_s = 0.001
    vehicle = "../vehicles/nguyen2020.toml"      # relative to this file
    [reference]
    altitude_m = 10.0
    roll  = [{ amplitude_rad = 0.2, frequency_hz = 0.1, phase_rad = 0.0 }]
    [uncertainty]
    inertia_mismatch = 0.1                      # plant inertia = (1 + this) × model
    [disturbance]
    offset_rad_s2 = [0.1, 0.1, 0.1]             # d_k of Eq. 10
    [[fault]]
    t_s = 22.0
    motor = 4
    loss = 0.2
    end_s = 42.0                                # optional: healthy again from here
    [plant]
    model = "rigid_body"                        # optional: overrides the vehicle file's
    [fdi]
    mode = "supervise"                          # optional: off (default) | watch | supervise
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

from .config import ConfigError, Table, load_toml
from .core.faults import Disturbance, FaultEvent, FaultSchedule, N_MOTORS
from .core.laws import FDI_MODES
from .core.reference import AttitudeReference, AxisReference, Sine
from .core.vehicle import Vehicle
from .vehicle_file import DEFAULT_VEHICLE, check_plant, load_vehicle, plant_model, resolve_vehicle

from .scenario_path import DEFAULT_SCENARIO, SCENARIO_DIR, resolve_scenario  # noqa: F401


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    path: str
    duration_s: float
    dt_s: float
    vehicle: Vehicle
    reference: AttitudeReference
    initial_attitude_rad: tuple[float, float, float]
    faults: FaultSchedule
    disturbance: Disturbance
    inertia_mismatch: float
    source: str = ""
    fdi: str = "off"   # [fdi] mode: what the controller does with the motor FDI (--fdi)

    @property
    def steps(self) -> int:
        return int(round(self.duration_s / self.dt_s))

    def plant_vehicle(self) -> Vehicle:
        """The vehicle as it really is: the model with its inertia mismatch applied."""
        return self.vehicle.with_inertia_scale(1.0 + self.inertia_mismatch)


def _axis(t: Table, key: str) -> AxisReference:
    if not t.has(key):
        t.raw(key, None)
        return AxisReference()
    raw = t.raw(key)
    if isinstance(raw, dict):
        raw = [raw]
    if not isinstance(raw, list):
        raise t.error(key, "must be a table or a list of tables "
                      "{ amplitude_rad, frequency_hz, phase_rad, offset_rad }", raw)
    sines, offset = [], 0.0
    for i, item in enumerate(raw):
        s = Table(item, t.file, f"{t.where}.{key}[{i}]")
        offset += s.number("offset_rad", 0.0, lo=-3.2, hi=3.2)
        amp = s.number("amplitude_rad", 0.0, lo=0.0, hi=1.0)
        sines.append(Sine(amp, s.number("frequency_hz", 0.0, lo=0.0, hi=50.0),
                          s.number("phase_rad", 0.0, lo=-7.0, hi=7.0)))
        s.done()
    return AxisReference(offset, tuple(sines))


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario file; errors name the file, the key and what is allowed."""
    path = Path(path)
    t, text = load_toml(path)
    name = t.string("name", path.stem)
    desc = t.string("description", "")
    duration = t.number("duration_s", lo=0.0, hi=1e6, lo_open=True)
    dt = t.number("dt_s", 0.001, lo=1e-5, hi=0.1)
    vpath = t.string("vehicle", DEFAULT_VEHICLE.stem)
    vfile = resolve_vehicle(vpath, path.parent)
    try:
        vehicle = load_vehicle(vfile)
    except ConfigError as e:
        raise ConfigError(f"{path}: key 'vehicle' = {vpath!r}: {e}") from None

    model = plant_model(t, path)   # [plant] here flies the scenario's vehicle on that plant
    if model is not None:
        vehicle = replace(vehicle, plant_model=model)
        try:
            check_plant(vehicle, vfile)
        except ConfigError as e:
            raise ConfigError(f"{path}: key 'plant.model' = {model!r}: {e}") from None

    ref = t.table("reference", {})
    reference = AttitudeReference(_axis(ref, "roll"), _axis(ref, "pitch"), _axis(ref, "yaw"),
                                  ref.number("altitude_m", 10.0, lo=-1e4, hi=1e4))
    ref.done()

    init = t.table("initial", {})
    att0 = init.numbers("attitude_rad", 3, (0.0, 0.0, 0.0), lo=-1.0, hi=1.0)
    init.done()

    unc = t.table("uncertainty", {})
    mismatch = unc.number("inertia_mismatch", 0.0, lo=-0.9, hi=10.0)
    unc.done()

    dist = t.table("disturbance", {})
    disturbance = Disturbance(dist.numbers("offset_rad_s2", 3, 0.0, lo=-1e3, hi=1e3),
                              dist.numbers("amplitude_rad_s2", 3, 0.0, lo=-1e3, hi=1e3),
                              dist.number("frequency_hz", 0.0, lo=0.0, hi=500.0),
                              dist.numbers("phase_rad", 3, 0.0, lo=-7.0, hi=7.0))
    dist.done()

    events = []
    for f in t.tables("fault"):
        ts = f.number("t_s", lo=0.0, hi=duration)
        motor = f.raw("motor")
        if isinstance(motor, bool) or not isinstance(motor, int) or not 0 <= motor <= N_MOTORS:
            raise f.error("motor", f"must be a motor id 1..{N_MOTORS} (0 = all motors)", motor)
        loss = f.number("loss", lo=0.0, hi=1.0)
        events.append(FaultEvent(ts, motor, loss))
        if f.has("end_s"):
            end = f.number("end_s", lo=ts, hi=1e6, lo_open=True)
            events.append(FaultEvent(end, motor, 0.0))
        f.done()
    fdi = t.table("fdi", {})
    fdi_mode = fdi.string("mode", "off", choices=FDI_MODES)
    fdi.done()
    t.done()
    return Scenario(name=name, description=desc, path=str(path), duration_s=duration, dt_s=dt,
                    vehicle=vehicle, reference=reference, initial_attitude_rad=att0,
                    faults=FaultSchedule(tuple(events)), disturbance=disturbance,
                    inertia_mismatch=mismatch, source=text, fdi=fdi_mode)


