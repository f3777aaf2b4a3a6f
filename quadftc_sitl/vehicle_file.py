"""Vehicle files (``vehicles/*.toml``) -> :class:`~quadftc_sitl.core.vehicle.Vehicle`, and
their ``[sensors]`` table -> :class:`~quadftc_sitl.core.sensors.SensorModel`.

Next to ``config.py`` and ``scenario.py``: the core does no file reading.
"""
from __future__ import annotations

import tomllib
from pathlib import Path

from .config import ConfigError, Table, load_toml
from .core.sensor_model import SensorModel
from .shipped import shipped_dir
from .core.vehicle import Mixer, Motor, SingularMixerError, Vehicle


def load_vehicle(path: str | Path) -> Vehicle:
    """Read and validate a vehicle TOML file (see ``vehicles/nguyen2020.toml``)."""
    t, text = load_toml(path)
    name = t.string("name")
    mass = t.table("mass")
    inertia = t.table("inertia")
    rotor = t.table("rotor")
    drag = t.table("drag")
    v = dict(
        name=name,
        mass_kg=mass.number("mass_kg", lo=0, lo_open=True),
        gravity_m_s2=mass.number("gravity_m_s2", 9.81, lo=0, lo_open=True),
        inertia_kg_m2=(inertia.number("ixx_kg_m2", lo=0, lo_open=True),
                       inertia.number("iyy_kg_m2", lo=0, lo_open=True),
                       inertia.number("izz_kg_m2", lo=0, lo_open=True)),
        rotor_inertia_kg_m2=inertia.number("rotor_inertia_kg_m2", 0.0, lo=0),
        arm_length_m=rotor.number("arm_length_m", lo=0, lo_open=True),
        thrust_coefficient=rotor.number("thrust_coefficient", lo=0, lo_open=True),
        drag_coefficient=rotor.number("drag_coefficient", lo=0, lo_open=True),
        u_min=rotor.number("u_min", 0.0, lo=0),
        u_max=rotor.number("u_max", lo=0, lo_open=True),
        command_map=rotor.string("command", "thrust", choices=("thrust", "speed")),
        rotor_time_constant_s=rotor.number("time_constant_s", 0.0, lo=0, hi=10.0),
        lag_lead_ratio=rotor.number("lag_lead_ratio", 0.1, lo=0.01, hi=1.0),
        rotor_time_constant_up_s=(rotor.number("time_constant_up_s", lo=0, hi=10.0)
                                  if rotor.has("time_constant_up_s") else None),
        rotor_time_constant_down_s=(rotor.number("time_constant_down_s", lo=0, hi=10.0)
                                    if rotor.has("time_constant_down_s") else None),
        inertia_products_kg_m2=tuple(inertia.number(k, 0.0) for k in
                                     ("ixy_kg_m2", "ixz_kg_m2", "iyz_kg_m2")),
        plant_model=plant_model(t, path) or "paper",
        drag=tuple(drag.number(k, 0.0, lo=0) for k in
                   ("k1_N_s_m", "k2_N_s_m", "k3_N_s_m",
                    "k4_N_m_s_rad", "k5_N_m_s_rad", "k6_N_m_s_rad")),
    )
    for sub in (mass, inertia, rotor, drag):
        sub.done()
    motors = []
    for mt in t.tables("motor"):
        motors.append(Motor(id=mt.integer("id", lo=1, hi=4), x_m=mt.number("x_m"),
                            y_m=mt.number("y_m"), spin=mt.string("spin", choices=("cw", "ccw"))))
        mt.done()
    t.raw("sensors", None)   # the sensor model's table: read by sensor_model below
    t.done()
    if sorted(m.id for m in motors) != [1, 2, 3, 4]:
        raise ConfigError(f"{path}: key 'motor': needs exactly four motors with ids 1, 2, 3, 4 "
                          f"(got {[m.id for m in motors]})")
    if v["u_max"] <= v["u_min"]:
        raise ConfigError(f"{path}: key 'rotor.u_max': must be greater than rotor.u_min")
    motors.sort(key=lambda m: m.id)
    veh = Vehicle(motors=tuple(motors), source=text, **v)
    try:
        Mixer(veh)  # refuse a singular geometry here, where the file is named
    except SingularMixerError as e:
        raise ConfigError(f"{path}: {e}") from None
    check_plant(veh, path)
    return veh


def plant_model(t: Table, path) -> str:
    """The ``[plant]`` table of a vehicle or scenario file: ``model = "paper"`` (Eq. 8, the
    default) or ``"rigid_body"`` (core/rigid_body.py); None if the file has no [plant]."""
    if not t.has("plant"):
        t.raw("plant", None)
        return None
    p = t.table("plant")
    model = p.string("model", "paper", choices=PLANT_MODEL_NAMES)
    p.done()
    return model


PLANT_MODEL_NAMES = ("paper", "rigid_body")


def check_plant(v: Vehicle, path) -> None:
    """What only the rigid body models must not be asked of Eq. 8 (whose inertia is diagonal
    and whose rotor lag is one symmetric lag on u)."""
    if v.plant_model == "rigid_body":
        return
    if any(v.inertia_products_kg_m2):
        raise ConfigError(f"{path}: key 'inertia.ixy_kg_m2' (products of inertia): Eq. 8 has "
                          "none; needs [plant] model = \"rigid_body\"")
    if v.rotor_time_constant_up_s is not None or v.rotor_time_constant_down_s is not None:
        raise ConfigError(f"{path}: key 'rotor.time_constant_up_s' / 'time_constant_down_s': "
                          "the paper's plant has one symmetric lag (rotor.time_constant_s); "
                          "separate spin-up/down needs [plant] model = \"rigid_body\"")


def sensor_model(vehicle: Vehicle) -> SensorModel:
    """The vehicle file's ``[sensors]`` table (every key optional; none: zero noise), read from
    the file's text the Vehicle keeps; a typo or a bad value is a ConfigError."""
    try:
        data = tomllib.loads(vehicle.source).get("sensors") if vehicle.source else None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"vehicle {vehicle.name}: {e}") from None
    if data is None:
        return SensorModel()
    if not isinstance(data, dict):
        raise ConfigError(f"vehicle {vehicle.name}: [sensors] must be a table")
    t = Table(data, vehicle.name, "sensors")
    d = SensorModel()
    pos = dict(lo=0.0, hi=1e3)
    m = SensorModel(
        imu_rate_hz=t.number("imu_rate_hz", d.imu_rate_hz, lo=0.0, hi=10000.0),
        gps_rate_hz=t.number("gps_rate_hz", d.gps_rate_hz, lo=0.1, hi=1000.0),
        accel_noise_density=t.number("accel_noise_density", 0.0, **pos),
        accel_bias_m_s2=tuple(t.numbers("accel_bias_m_s2", 3, d.accel_bias_m_s2)),
        gyro_noise_density=t.number("gyro_noise_density", 0.0, **pos),
        gyro_bias_rad_s=tuple(t.numbers("gyro_bias_rad_s", 3, d.gyro_bias_rad_s)),
        mag_noise_gauss=t.number("mag_noise_gauss", 0.0, **pos),
        mag_field_ned_gauss=tuple(t.numbers("mag_field_ned_gauss", 3, d.mag_field_ned_gauss)),
        baro_noise_hpa=t.number("baro_noise_hpa", 0.0, **pos),
        gps_pos_noise_m=t.number("gps_pos_noise_m", 0.0, **pos),
        gps_vel_noise_m_s=t.number("gps_vel_noise_m_s", 0.0, **pos),
        seed=t.integer("seed", 0, lo=0, hi=2**32 - 1))
    t.done()
    return m
VEHICLE_DIR = shipped_dir("vehicles")   # package data (quadftc_sitl/shipped.py), in a wheel too
DEFAULT_VEHICLE = VEHICLE_DIR / "nguyen2020.toml"


def resolve_vehicle(arg: str, base: Path) -> Path:
    """A scenario's ``vehicle`` key: a path relative to the scenario file (``base``), or the
    bare name of a shipped vehicle (``"nguyen2020"``, ``"px4_sih_quadx"``)."""
    p = Path(arg)
    if not p.suffix and len(p.parts) == 1:
        cand = VEHICLE_DIR / f"{arg}.toml"
        if cand.exists() or not (base / p).exists():
            return cand
    return (base / p).resolve()
