"""A flight with the motor FDI watching (controllers/fdi.py), in process.

The same per-step functions as the two-process SITL (``sim.vehicle_observation``,
``sim.controller_step``, ``sim.vehicle_step``), a Python loop, and the FDI fed what the
controller sees: the commands it sent the step before, the body rates and vertical velocity of
HIL_STATE_QUATERNION (optionally with gyro noise, seeded; clipped at the gyro's full scale,
2000 deg/s by default), cos φ cos θ of its attitude. The FDI
watches; with ``supervise`` it also reconfigures (controllers/spin.py).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..scenario import Scenario

# the gyro noise the FDI's flights use: 0.0003 rad/s/√Hz (a MEMS IMU's order) sampled at 1 kHz
GYRO_SIGMA_RAD_S = 0.0003 * 1000.0 ** 0.5
# and its full scale, per axis (the analysis's Limits.gyro_range_rad_s): rates clip there
GYRO_RANGE_RAD_S = 2000.0 * 3.141592653589793 / 180.0
# a stop (``fly_fdi(stop=...)``) judges the flight in pieces of this many steps
STOP_EVERY = 500


@dataclass
class FdiFlight:
    t: np.ndarray            # (n,)
    altitude: np.ndarray     # (n,)
    attitude: np.ndarray     # (n, 3)
    rates: np.ndarray        # (n, 3) body, FLU, as the FDI saw them
    motors: np.ndarray       # (n, 4) commanded
    losses: np.ndarray       # (n, 4) in force (truth)
    estimates: np.ndarray    # (n, 4) the FDI's single-motor loss estimates
    declared: np.ndarray     # (n,) int: 0 healthy, else the motor declared failed
    events: list             # (t, +m detected / -m cleared, onset_s, loss)
    mode: np.ndarray         # (n,) int: 0 nominal, 1 reallocated, 2 relaxed hover
    steps: int               # flown (less than asked if the state went non-finite, or stopped)
    error: np.ndarray | None = None   # (n, 3) the nominal law's attitude error (wrapped)
    asked: int = 0           # steps asked for

    def flown(self) -> "FdiFlight":
        """The flight cut to the steps flown (what a verdict is computed from)."""
        k = self.steps
        cut = {f: getattr(self, f)[:k] for f in ("t", "altitude", "attitude", "rates", "motors",
                                                  "losses", "estimates", "declared", "mode",
                                                  "error")}
        t_end = self.t[k - 1] + 1e-9 if k else -1.0
        return replace(self, events=[e for e in self.events if e[0] <= t_end], **cut)

    def first_detection(self):
        """(t, motor, onset) of the first detection, or None."""
        for t, ev, onset, _loss in self.events:
            if ev > 0:
                return t, ev, onset
        return None


def fly_fdi(scenario: Scenario, law: str = "smc", preset: str = "tuned", steps: int | None = None,
            gyro_noise_rad_s: float = 0.0, seed: int = 0, supervise: bool = False,
            spin_settings: dict | None = None, gyro_range_rad_s: float = GYRO_RANGE_RAD_S,
            stop=None, **fdi_settings) -> FdiFlight:
    """``supervise``: on the FDI's decision, the weak motor's loss allocated around it below
    the full-attitude bound, the relaxed-hover law past it (controllers/spin.py), the nominal
    law again when the fault clears. ``stop(out, k0, k1)``, as in ``sim.simulate``: called
    every ``STOP_EVERY`` steps with the flight being filled; a step i it returns ends the flight
    there (``steps`` = i + 1; a campaign stops a lost flight)."""
    from ..controllers.spin import Supervisor
    from ..core.wire import encode_motors
    from ..sim import build_controller, build_plant, controller_step, land_faults, \
        vehicle_observation, \
        vehicle_step
    v = scenario.vehicle
    n = scenario.steps if steps is None else int(steps)
    fc = build_controller(scenario, law, preset)
    plant = build_plant(scenario)
    sup = Supervisor(v, scenario.dt_s, act=supervise, spin_settings=spin_settings,
                     controller=fc, **fdi_settings)
    fdi = sup.fdi
    rng = np.random.default_rng(seed)
    out = FdiFlight(np.zeros(n), np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3)),
                    np.zeros((n, 4)), np.zeros((n, 4)), np.zeros((n, 4)),
                    np.zeros(n, dtype=np.int64), [], np.zeros(n, dtype=np.int64), 0,
                    np.zeros((n, 3)), n)
    k0 = 0
    events = list(scenario.faults.events)
    ei = 0
    u_prev = np.asarray(plant.arrays.last_u, dtype=float).copy()
    for k in range(n):
        t = k * scenario.dt_s
        ei = land_faults(plant, events, ei, t)
        hil = vehicle_observation(plant)
        if gyro_noise_rad_s > 0:
            nz = rng.standard_normal(3) * gyro_noise_rad_s
            hil = hil._replace(rollspeed=hil.rollspeed + nz[0],
                               pitchspeed=hil.pitchspeed + nz[1], yawspeed=hil.yawspeed + nz[2])
        g = gyro_range_rad_s   # a real gyro clips: a spin past its range is not seen as it is
        if max(abs(hil.rollspeed), abs(hil.pitchspeed), abs(hil.yawspeed)) > g:
            hil = hil._replace(rollspeed=min(max(hil.rollspeed, -g), g),
                               pitchspeed=min(max(hil.pitchspeed, -g), g),
                               yawspeed=min(max(hil.yawspeed, -g), g))
        body = (hil.rollspeed, -hil.pitchspeed, -hil.yawspeed)   # FRD -> FLU
        try:
            obs, controls = controller_step(fc, hil)
        except ValueError:
            break   # an unusable state (the vehicle tumbled past what the wire carries)
        st = fc.last
        u, ev = sup.step(t, u_prev, body, obs.attitude, obs.altitude_m, obs.climb_m_s,
                         scenario.reference.altitude_m, (st.thrust, *st.torques))
        if ev:
            out.events.append((t, ev, fdi.onset_s, fdi.loss))
        if u is not None:
            controls = encode_motors(tuple(u), v.u_min, v.u_max, v.command_map == "speed")
        out.mode[k] = sup.mode
        vehicle_step(plant, controls)
        u_prev[:] = plant.arrays.last_u
        out.t[k], out.altitude[k] = t, obs.altitude_m
        out.attitude[k], out.rates[k] = obs.attitude, body
        out.motors[k], out.losses[k] = u_prev, plant.faults.loss
        out.estimates[k], out.declared[k] = fdi.estimates(), fdi.motor
        out.error[k] = st.error
        out.steps = k + 1
        if not np.isfinite(plant.arrays.x).all():
            break
        if stop is not None and ((k + 1) % STOP_EVERY == 0 or k + 1 == n):
            i = stop(out, k0, k + 1)
            k0 = k + 1
            if i is not None:
                out.steps = int(i) + 1
                break
    return out
