"""In-process PX4-style flight: what ``quadftc run --px4`` flies, in one process, for tuning.

The same pieces in the same order as the PX4-mode pair (``link/px4link.py`` +
``link/px4_autopilot.py``), without the TCP link: the plant steps at the scenario's ``dt_s``;
every ``1 / (imu_rate_hz dt)``-th step the sensor frame (``core.sensors.SensorFrames``, noise
from the vehicle file's seeded generator) goes to the autopilot side, which filters it
(``controllers.estimator.Filter``: attitude from the complementary filter, body rates from the
gyro, altitude from the barometer relative to its first sample, climb from the 10 Hz GPS fix)
or reads the truth (``state="truth"``; on the rigid body the law's rates are the Euler-angle
rates from the body rates, ``core.wire.euler_rates``, as the autopilot does), steps the law once with dt = 1 / imu_rate_hz and holds
its command over the frame's plant steps. Differences from the TCP pair, said: the MAVLink
messages' float32 / integer fields are not rounded here (float64 throughout), so a flight here
agrees with one over TCP to the wire's rounding, not to the bit.

Used by ``tools/tune.py --px4`` (the airframes' tuning at their sensor rate and on the
estimator) and by the rotor-lag tests (tests/test_lag_compensation.py).
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from .controllers import estimator as est
from .controllers.closedloop import flight_arrays
from .core import sensors as sn
from .core.wire import Observation, euler_rates
from .scenario import Scenario
from .vehicle_file import sensor_model
from .sim import FlightLog, assemble_controller, assemble_plant, ensure_compiled

TAU_FILTER_S = 5.0   # the autopilot's complementary-filter time constant (px4_autopilot default)


def simulate_px4(scenario: Scenario, law: str, preset: str = "tuned", steps: int | None = None,
                 state: str = "estimate", rate_hz: float | None = None, stop=None,
                 **overrides) -> FlightLog:
    """Fly ``scenario`` the PX4 way in process (module docstring). ``steps`` counts plant
    steps. The log has one row per *frame* (the law's rate): the true attitude, its error
    against the reference, the motor command held over the frame; ``extra["estimate"]`` the
    attitude the law flew on. ``stop(t, error)`` (optional) returning True ends the flight
    early (a lost vehicle in a sweep)."""
    if state not in ("estimate", "truth"):
        raise ValueError(f"state must be 'estimate' or 'truth', got {state!r}")
    ensure_compiled()
    model = sensor_model(scenario.vehicle)
    dt = scenario.dt_s
    rate = model.rate_hz(dt) if rate_hz is None else float(rate_hz)
    every = max(1, int(round(1.0 / (rate * dt))))
    dt_law = every * dt
    fc = assemble_controller(dataclasses.replace(scenario, dt_s=dt_law), law, preset, **overrides)
    plant = assemble_plant(scenario)
    frames = sn.SensorFrames(model, dt)
    rng = np.random.default_rng(model.seed)
    filt = est.Filter()
    mn, me, _ = model.mag_field_ned_gauss
    declination = math.atan2(me, mn)
    gps_every_us = int(round(1e6 / model.gps_rate_hz))
    n = scenario.steps if steps is None else max(0, min(int(steps), scenario.steps))
    nf = (n + every - 1) // every
    lw = fc.law
    out = flight_arrays(nf, len(lw.INTERNALS))
    estimate = np.zeros((nf, 3))
    events = list(scenario.faults.events)
    ei = 0
    z0 = scenario.reference.altitude_m
    alt0 = None
    altitude, climb = z0, 0.0
    gps_vel = gps_t = None
    a_ned = (0.0, 0.0, 0.0)
    next_gps_us = 0
    x = plant.arrays.x
    params = plant.params
    fi = 0
    for k in range(0, n, every):
        t = k * dt
        while ei < len(events) and events[ei].t_s <= t + 1e-9:
            plant.faults.set(events[ei].motor, events[ei].loss)
            ei += 1
        t_us = plant.time_usec
        body = fc.const.body_rates   # the rigid body: rates are body rates (FLU)
        if state == "truth":
            rates = euler_rates(x[3], x[4], x[9], x[10], x[11]) if body else \
                (x[9], x[10], x[11])
            obs = Observation(t, (x[3], x[4], x[5]), rates, x[2], x[8])
        else:
            draws = rng.standard_normal(sn.N_IMU_DRAWS)
            thrust = plant.mixer.forward(plant.applied_u)[0]
            imu = frames.imu_frame(x, thrust, params.mass_kg, params.drag, draws)
            if t_us >= next_gps_us:
                next_gps_us = t_us + gps_every_us
                g = frames.gps_frame(x, rng.standard_normal(sn.N_GPS_DRAWS))
                v = (g.vn / 100.0, g.ve / 100.0, g.vd / 100.0)
                if gps_vel is not None and t > gps_t:
                    a_ned = tuple((a - b) / (t - gps_t) for a, b in zip(v, gps_vel))
                gps_vel, gps_t, climb = v, t, -v[2]
            gy = imu.gyro
            # the filter integrates Euler-angle rates (px4_autopilot: a rigid body's gyro reads
            # body rates)
            prop = euler_rates(filt.s[est.F_ROLL], filt.s[est.F_PITCH], *gy) if body else gy
            f = filt.update(prop, imu.acc, imu.mag, a_ned, dt_law, TAU_FILTER_S, declination)
            if alt0 is None:
                alt0 = imu.pressure_alt_m
            altitude = z0 + imu.pressure_alt_m - alt0
            rates = euler_rates(f.roll, -f.pitch, gy[0], -gy[1], -gy[2]) if body else \
                (gy[0], -gy[1], -gy[2])
            obs = Observation(t, (f.roll, -f.pitch, -f.yaw), rates, altitude, climb)
        u = fc.update(obs)
        st = fc.last
        plant.accept(u)
        out.losses[fi] = plant.faults.loss
        out.t[fi] = t
        att = (x[3], x[4], x[5])
        out.attitude[fi] = att
        out.reference[fi] = st.reference
        out.error[fi] = (att[0] - st.reference[0], att[1] - st.reference[1],
                         est.wrap(att[2] - st.reference[2]))
        out.torques[fi] = st.torques
        out.thrust[fi] = st.thrust
        out.motors[fi] = plant.arrays.last_u
        estimate[fi] = obs.attitude
        for i, vals in enumerate(lw.internals().values()):
            out.internals[fi, i] = vals
        fi += 1
        for _ in range(min(every, n - k)):
            plant.step()
        if not np.isfinite(x).all():
            break
        if stop is not None and stop(t, out.error[fi - 1]):
            break
    return FlightLog(lw.name, scenario.name, out.t[:fi], out.attitude[:fi],
                     out.reference[:fi], out.error[:fi], out.motors[:fi], out.losses[:fi],
                     {name: out.internals[:fi, i, :] for i, name in enumerate(lw.INTERNALS)},
                     scenario.faults.onsets(),
                     {"estimate": estimate[:fi], "rate_hz": 1.0 / dt_law, "state": state,
                      "refused_commands": plant.rejected_commands, "refused_states": 0})
