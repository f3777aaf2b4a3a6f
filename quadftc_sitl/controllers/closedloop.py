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
numba compiles and caches one loop per law), and a ``*_frame`` that calls
:func:`controller_frame`, the controller process's step on a received frame (the same
:func:`controller_core` between the same decoder and encoder). ``quadftc_sitl/sim.py`` builds the arguments.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ..core.faults_jit import set_loss
from ..core.jit import njit
from ..core.plant import encode_plant_into, plant_step, time_usec_of
from ..core.reference_jit import reference_into
from ..core.wire import (F_PITCHSPEED, F_QW, F_QX, F_QY, F_QZ, F_ROLLSPEED, F_YAWSPEED, H_TIME_HI,
                         H_TIME_LO, I_ALT, I_VZ, N_CONTROLS, N_OBS, O_PHI, O_T,
                         decode_controls_into, decode_state_into, encode_controls_into,
                         euler_rates_into, frame_into, pack_controls_frame, parse_state_frame,
                         row_into)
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


@njit(inline="always")   # into its callers: the law's step is then a direct call
def controller_core(law_step, g, model, dt_law, lim, st, cc, ref_off, ref_sines, lead, obs, ref,
                    tau, wrench, u, err, u_speed, controls):
    """The controller's step on a decoded observation ``obs``, as the in-process loop and the
    controller process (:func:`controller_frame`) both run it: Euler-angle rates from body
    rates (the rigid-body plant), ``reference_into``, the law's ``step``, the lag compensator,
    ``flight_output`` and ``encode_controls_into`` (HIL_ACTUATOR_CONTROLS.controls into
    ``controls``). Returns U_T.

    :func:`closed_loop` spells the same calls out in its loop instead of calling this (and
    :func:`~..core.plant.vehicle_apply`): through numba's ``inline="always"`` or as a call,
    each cost the in-process flights 7-15 % (measured, 100 s of scenario2: 175 ms against
    147 ms). The two stay one sequence to the bit: a flight over MAVLink (this function, in the
    controller process) equals ``simulate`` (``tests/test_link_lockstep.py``)."""
    if cc.body_rates:
        euler_rates_into(obs)
    reference_into(ref_off, ref_sines, obs[0], ref)
    law_step(g, model, dt_law, lim, st, obs, ref, tau)
    lag_compensate_into(cc.lead, tau, lead)
    ut = flight_output(cc, obs, ref, tau, wrench, u, err)
    encode_controls_into(u, cc.u_min, cc.u_max, cc.speed, u_speed, controls)
    return ut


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


class FrameScratch(NamedTuple):
    """The controller process's preallocated arrays for :func:`controller_frame`."""
    pay: np.ndarray             # (256,) uint8: the frames' payloads (the state's zero-extended)
    hdr: np.ndarray             # (N_HDR,) int64: its header (core.wire H_*)
    f: np.ndarray               # (7,) its float fields
    i: np.ndarray               # (N_INTS,) int64: its integer fields
    obs: np.ndarray             # (N_OBS,)
    ref: np.ndarray             # (9,)
    tau: np.ndarray             # (3,)
    wrench: np.ndarray          # (4,)
    u: np.ndarray               # (4,) motor commands
    err: np.ndarray             # (3,)
    u_speed: np.ndarray         # (4,)
    controls: np.ndarray        # (N_CONTROLS,) the answer's controls (the repeat cache)
    u_wire: np.ndarray          # (4,) the motors as the vehicle decodes them
    internals: np.ndarray       # (n_internals, 3)
    row: np.ndarray             # (ROW_FIXED + 3 n_internals,) the step's row (logrow.STEP_FIELDS)
    io: np.ndarray              # (4,) int64: F_* below


# controller_frame's ``io``: in, the time_usec answered last (-1: none) and the rx record's
# sim_ns; out, the answer's length and where its tx record lies in the block
F_LAST_US, F_RX_NS, F_TX_START, F_TX_END = range(4)
ROW_FIXED = 18   # t, attitude 3, reference 3, error 3, torque 3, thrust, motors 4
C_OTHER = -1


@njit
def state_frame_in(rx, n, s):
    """The law-independent first half of :func:`controller_frame`: ``rx[:n]``, an unsigned
    HIL_STATE_QUATERNION frame newer than the last one answered (``s.io[F_LAST_US]``), checked
    and decoded (``decode_state_into``) into ``s.obs``. Returns its time_usec, or C_OTHER
    (nothing usable: a repeated or older state, an unusable one, another message)."""
    if not parse_state_frame(rx, n, s.pay, s.hdr, s.f, s.i):
        return C_OTHER
    if s.hdr[H_TIME_HI] >= 2147483648:   # past int64: not a time this side makes sense of
        return C_OTHER
    tu = s.hdr[H_TIME_LO] + (s.hdr[H_TIME_HI] << 32)
    if tu <= s.io[F_LAST_US]:
        return C_OTHER
    f = s.f
    for k in range(7):
        if not math.isfinite(f[k]):
            return C_OTHER
    if not decode_state_into(tu, f[F_QW], f[F_QX], f[F_QY], f[F_QZ], f[F_ROLLSPEED],
                             f[F_PITCHSPEED], f[F_YAWSPEED], s.i[I_ALT], s.i[I_VZ], s.obs):
        return C_OTHER
    return tu


@njit
def controls_frame_out(cc, tu, ut, rx, n, tx, ids, s, block, tap, keep, wall_ns):
    """The law-independent second half of :func:`controller_frame`, after the law's step
    (``s.controls``, ``s.internals`` written): the answer framed into ``tx``, the state and
    the answer counted (and recorded), the step's row written (and recorded). Returns the
    answer's length."""
    io = s.io
    seq, sysid, compid, mode, flags = ids
    m = pack_controls_frame(tx, s.pay, seq, sysid, compid, tu, s.controls, mode, flags)
    ns = tu * 1000
    keep_frames, keep_row = keep
    frame_into(block, tap, keep_frames, 1, 1, io[F_RX_NS], wall_ns, rx, n)
    io[F_TX_START] = tap[0]
    frame_into(block, tap, keep_frames, 1, 0, ns, wall_ns, tx, m)
    io[F_TX_END] = tap[0]
    # the row
    row = s.row
    row[0] = s.obs[O_T]
    for k in range(3):
        row[1 + k] = s.obs[O_PHI + k]
        row[4 + k] = s.ref[k]
        row[7 + k] = s.err[k]
        row[10 + k] = s.tau[k]
    row[13] = ut
    decode_controls_into(s.controls, 4, cc.u_min, cc.u_max, cc.speed, s.u_wire)
    for k in range(4):
        row[14 + k] = s.u_wire[k]
    for j in range(s.internals.shape[0]):
        for k in range(3):
            row[ROW_FIXED + 3 * j + k] = s.internals[j, k]
    if keep_row:
        row_into(block, tap, ns, wall_ns, row)
    io[F_LAST_US] = tu
    return m


@njit(inline="always")   # into each law's *_frame, as closed_loop
def controller_frame(law_step, law_internals, law, ctl, rx, n, tx, ids, s, block, tap, keep,
                     wall_ns):
    """The controller process's step, in one call: ``rx[:n]``, an unsigned HIL_STATE_QUATERNION
    frame newer than the last one answered (``s.io[F_LAST_US]``), decoded
    (:func:`state_frame_in`), :func:`controller_core`, the answer framed into ``tx``
    (HIL_ACTUATOR_CONTROLS echoing time_usec; ``ids`` = (seq, sysid, compid, mode, flags)),
    the step's row into ``s.row`` (logrow.STEP_FIELDS then the law's internals;
    :func:`controls_frame_out`). With ``tap``/``block`` (core.wire.frame_into): the state
    counted on link ``sim_ctl`` rx at ``s.io[F_RX_NS]``, the answer on tx, and with ``keep`` =
    (frames, row) each recorded. Returns the answer's length; C_OTHER (nothing done) for
    anything else: a repeated or older state, an unusable one, another message; the shell's
    general path takes those.

    Only the law's own calls are compiled per law (each law's ``*_frame`` inlines this): the
    two halves around them are compiled once for every law (a cold compile compiled the
    whole frame once per law: docs/benchmark.md, "The cold compile again")."""
    tu = state_frame_in(rx, n, s)
    if tu < 0:
        return C_OTHER
    g, model, dt_law, lim, st = law
    cc, ref_off, ref_sines, lead = ctl
    ut = controller_core(law_step, g, model, dt_law, lim, st, cc, ref_off, ref_sines, lead,
                         s.obs, s.ref, s.tau, s.wrench, s.u, s.err, s.u_speed, s.controls)
    law_internals(g, st, s.internals)
    return controls_frame_out(cc, tu, ut, rx, n, tx, ids, s, block, tap, keep, wall_ns)


def frame_scratch(n_internals: int) -> FrameScratch:
    from ..core.wire import N_HDR, N_INTS
    return FrameScratch(np.zeros(256, np.uint8), np.zeros(N_HDR, np.int64), np.zeros(7),
                        np.zeros(N_INTS, np.int64), np.zeros(N_OBS), np.zeros(9), np.zeros(3),
                        np.zeros(4), np.zeros(4), np.zeros(3), np.zeros(4),
                        np.zeros(N_CONTROLS), np.zeros(4), np.zeros((n_internals, 3)),
                        np.zeros(ROW_FIXED + 3 * n_internals), np.zeros(4, np.int64))


def flight_arrays(n: int, n_internals: int) -> FlightArrays:
    return FlightArrays(np.zeros(n), np.zeros((n, 3)), np.zeros((n, 3)), np.zeros((n, 3)),
                        np.zeros((n, 4)), np.zeros((n, 4)), np.zeros(n), np.zeros((n, 3)),
                        np.zeros((n, n_internals, 3)), np.zeros(4, dtype=np.int64))
