"""A whole flight in one compiled loop: plant, wire, flight controller, in the SITL's order.

Each step k (t = k dt), exactly what the two SITL processes do over UDP, with the same compiled
functions in the same order (so a flight in process equals one over MAVLink to the bit):
  1. fault events due by t take effect (the vehicle's fault commands);
  2. vehicle: the plant state through the wire model (``encode_plant_into``, what
     HIL_STATE_QUATERNION carries);
  3. controller: ``decode_state_into`` (and ``euler_rates_into`` if the vehicle's rates are
     body rates: the rigid-body plant), ``reference_into``, the law's ``step``, ``flight_output``,
     ``encode_controls_into`` (what HIL_ACTUATOR_CONTROLS carries: thrust, or rotor speed
     for a vehicle with ``command = "speed"``);
  4. vehicle: ``decode_controls_into`` (a refused command holds the last good one) and
     ``plant_step``.
Each law module has a three-line ``*_fly`` that calls :func:`closed_loop` with its own step (so
numba compiles and caches one loop per law). ``quadftc_sitl/sim.py`` builds the arguments.
"""
from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..core.faults_jit import set_loss
from ..core.jit import njit
from ..core.plant import encode_plant_into, plant_step, time_usec_of
from ..core.reference_jit import reference_into
from ..core.wire import (F_PITCHSPEED, F_QW, F_QX, F_QY, F_QZ, F_ROLLSPEED, F_YAWSPEED, I_ALT,
                         I_VZ, N_CONTROLS, N_OBS, O_PHI, decode_controls_into,
                         decode_state_into, encode_controls_into, euler_rates_into)
from .flight import flight_output, lag_compensate_into

# counters of a flight
C_REFUSED_COMMANDS, C_REFUSED_STATES, C_STEPS, C_NEXT_EVENT = range(4)


class FlightArrays(NamedTuple):
    """Preallocated per-step outputs of :func:`closed_loop` (one row per step)."""
    t: np.ndarray               # (n,)
    attitude: np.ndarray        # (n, 3) as the controller observed it
    reference: np.ndarray       # (n, 3)
    error: np.ndarray           # (n, 3)
    motors: np.ndarray          # (n, 4) as the plant received them
    losses: np.ndarray          # (n, 4) in force
    thrust: np.ndarray          # (n,) U_T commanded
    torques: np.ndarray         # (n, 3)
    internals: np.ndarray       # (n, len(INTERNALS), 3)
    counters: np.ndarray        # (4,) int64: C_*


@njit(inline="always")   # into each law's *_fly: the law's step is then a direct call
def closed_loop(law_step, law_internals, law, ctl, plant, events, k0, k1, out):
    """Fly ``n`` steps. ``law`` = (gains, model, dt, torque_limit, state); ``ctl`` =
    (ControllerConst, reference offsets, reference sines, lag-compensator state); ``plant`` =
    (PlantConst, PlantArrays);
    ``events`` = (t_s, motor, loss) arrays sorted by time. Flies steps ``k0 .. k1 - 1`` (a flight
    may be flown in pieces, for progress reports). Returns the next step (less than ``k1`` only if
    the controller refused a state, which a finite plant state cannot cause)."""
    g, model, dt_law, lim, st = law
    cc, ref_off, ref_sines, lead = ctl
    pc, pa = plant
    ev_t, ev_motor, ev_loss = events
    f = np.empty(7)
    iw = np.empty(7, dtype=np.int64)
    obs = np.empty(N_OBS)
    ref = np.empty(9)
    tau = np.empty(3)
    wrench = np.empty(4)
    u = np.empty(4)
    err = np.empty(3)
    controls = np.empty(N_CONTROLS)
    u_wire = np.empty(4)
    u_speed = np.empty(4)
    ei = out.counters[C_NEXT_EVENT]
    for k in range(k0, k1):
        t = k * pc.dt
        while ei < ev_t.shape[0] and ev_t[ei] <= t + 1e-9:
            set_loss(pa.loss, ev_motor[ei], ev_loss[ei])
            ei += 1
        out.counters[C_NEXT_EVENT] = ei
        # vehicle: HIL_STATE_QUATERNION (a non-finite plant state has none: the flight ends)
        if not encode_plant_into(pc, pa, f, iw):
            out.counters[C_REFUSED_STATES] += 1
            return k
        # controller
        if not decode_state_into(time_usec_of(k, pc.dt), f[F_QW], f[F_QX], f[F_QY], f[F_QZ],
                                 f[F_ROLLSPEED], f[F_PITCHSPEED], f[F_YAWSPEED], iw[I_ALT],
                                 iw[I_VZ], obs):
            out.counters[C_REFUSED_STATES] += 1
            return k
        if cc.body_rates:
            euler_rates_into(obs)
        reference_into(ref_off, ref_sines, obs[0], ref)
        law_step(g, model, dt_law, lim, st, obs, ref, tau)
        lag_compensate_into(cc.lead, tau, lead)
        ut = flight_output(cc, obs, ref, tau, wrench, u, err)
        encode_controls_into(u, cc.u_min, cc.u_max, cc.speed, u_speed, controls)
        # vehicle: HIL_ACTUATOR_CONTROLS, one step of the plant
        for i in range(4):
            out.losses[k, i] = pa.loss[i]
        if decode_controls_into(controls, 4, pc.u_min, pc.u_max, pc.speed, u_wire):
            for i in range(4):
                pa.last_u[i] = u_wire[i]
        else:
            out.counters[C_REFUSED_COMMANDS] += 1
        plant_step(pc, pa, k)
        # the row of step k
        out.t[k] = t
        for i in range(3):
            out.attitude[k, i] = obs[O_PHI + i]
            out.reference[k, i] = ref[i]
            out.error[k, i] = err[i]
            out.torques[k, i] = tau[i]
        for i in range(4):
            out.motors[k, i] = pa.last_u[i]
        out.thrust[k] = ut
        law_internals(g, st, out.internals[k])
        out.counters[C_STEPS] += 1
    return k1


def flight_arrays(n: int, n_internals: int) -> FlightArrays:
    return FlightArrays(np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)),
                        np.zeros((n, 4)), np.zeros((n, 4)), np.zeros(n), np.zeros((n, 3)),
                        np.zeros((n, n_internals, 3)), np.zeros(4, dtype=np.int64))
