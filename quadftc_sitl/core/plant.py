"""The simulated vehicle: Eq. 8 plus saturation, faults and disturbances. No I/O, no clock.

``Plant.step(u)`` takes the four motor commands as the controller sent them, refuses them if
any is not finite (the last good command is held instead, and counted), then the compiled
:func:`plant_step` saturates them to the motor range, passes them through the rotors' optional
first-order lag (:func:`rotor_lag_into`; none for the paper's vehicle), applies each motor's loss
of effectiveness, mixes them into (U_T, U_φ, U_θ, U_ψ) with the *plant's* geometry (Eq. 7) and
integrates one RK4 step of Eq. 8. With ``[plant] model = "rigid_body"`` the same step flies the
rigid body of ``core/rigid_body.py`` instead (rotor speeds with their own lag, faults on each
rotor's thrust and torque, the quaternion state), and ``x`` holds its paper view. ``Plant`` is
the Python shell; the in-process flight loop calls the same compiled function on the same arrays.
"""
from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .dynamics import N_STATE, PlantParams, rk4_into
from .faults import Disturbance, DisturbanceConst
from .faults_jit import FaultState, apply_loss_into, zeta_into
from .jit import entry, njit
from .rigid_body import (N_RB, OMEGA, QW, QX, QY, QZ, RigidConst, paper_view_into,
                         rigid_rk4_into, rigid_state_into)
from .vehicle import Mixer, Vehicle
from .vehicle_jit import mix_into, saturate_into
from .wire import (decode_controls_into, encode_state_into, encode_state_q_into,
                   euler_to_quaternion, frame_into, frame_time_is, hil_state_of,
                   pack_state_frame, parse_controls_frame)

# PlantConst.model
PAPER, RIGID_BODY = 0, 1
PLANT_MODELS = {"paper": PAPER, "rigid_body": RIGID_BODY}


class PlantConst(NamedTuple):
    """Everything fixed about the plant, as the compiled step reads it."""
    params: PlantParams
    A: np.ndarray               # Eq. 7 of the plant's own geometry
    u_min: float
    u_max: float
    dt: float
    disturbance: DisturbanceConst
    lag: "RotorLag"
    model: int                  # PAPER (Eq. 8) or RIGID_BODY
    rigid: RigidConst
    speed: bool                 # motor channels carry rotor speed (``command = "speed"``)


class PlantArrays(NamedTuple):
    """The plant's mutable state and scratch (float64 arrays, changed in place)."""
    x: np.ndarray               # (12,) Eq. 8 state; the rigid body's paper view
    last_u: np.ndarray          # (4,) the command in force (last accepted)
    applied: np.ndarray         # (4,) what the rotors made of it after saturation and faults
    loss: np.ndarray            # (4,) per-motor loss of effectiveness
    rk: np.ndarray              # (5, 12) RK4 scratch
    wrench: np.ndarray          # (4,)
    zeta: np.ndarray            # (6,)
    rotor: np.ndarray           # (4,) each rotor's output in command units (the lag's state)
    rb: np.ndarray              # (17,) the rigid body's state (unused by Eq. 8)
    rb_work: np.ndarray         # (5, 17) its RK4 scratch
    rb_stages: np.ndarray       # (3, 4) its rotor speeds at the RK4 stage times


class RotorLag(NamedTuple):
    """The rotors' first-order lag τ ṙ = u - r over one step of ``dt`` with u held (``tau_s``
    0 = none: the rotors make the saturated command at once, the paper's vehicle)."""
    tau_s: float
    decay: float                # exp(-dt/τ): r after one step = u + (r - u) decay
    mean_gain: float            # (1 - decay) τ/dt: the step's mean of r = u + (r - u) mean_gain

    @classmethod
    def of(cls, tau_s: float, dt: float) -> "RotorLag":
        tau_s, dt = float(tau_s), float(dt)
        if tau_s <= 0.0:
            return cls(0.0, 0.0, 0.0)
        decay = math.exp(-dt / tau_s)
        return cls(tau_s, decay, -math.expm1(-dt / tau_s) * tau_s / dt)


@njit
def rotor_lag_into(lag, u, r, out):
    """First-order rotor lag τ ṙ = u - r, solved exactly over the step with the saturated command
    ``u`` held (zero-order hold, as the body's RK4 holds the wrench): ``out`` gets the mean of
    r(t) over the step, u + (r - u)(1 - e^(-dt/τ)) τ/dt (the rotors' impulse over the step is
    then exact), and the state ``r`` moves to its end-of-step value u + (r - u) e^(-dt/τ).
    With ``tau_s`` = 0 the command passes through untouched (bit-identical to no lag)."""
    if lag.tau_s <= 0.0:
        for i in range(u.shape[0]):
            r[i] = u[i]
            out[i] = u[i]
        return
    for i in range(u.shape[0]):
        ui = u[i]               # ``out`` may be ``u``
        d = r[i] - ui
        out[i] = ui + d * lag.mean_gain
        r[i] = ui + d * lag.decay


@njit
def plant_step(c, a, step_index):
    """Step ``step_index`` -> ``step_index + 1`` with the command ``a.last_u``: saturate, rotor
    lag, faults, Eq. 7, ζ(t) of Eq. 8, RK4. The rigid body: saturate, ζ(t), its step
    (rotors, faults, Eq. 7, Newton-Euler), then ``applied`` = what the rotors make at the end
    of the step and ``x`` its paper view."""
    if c.model == RIGID_BODY:
        saturate_into(a.last_u, c.u_min, c.u_max, a.applied)
        zeta_into(c.disturbance, step_index * c.dt, a.zeta)
        rigid_rk4_into(a.rb, a.applied, a.loss, c.A, c.params, c.rigid, a.zeta, c.dt,
                       a.rb_work, a.rb_stages)
        for i in range(4):
            w = a.rb[OMEGA + i]
            a.rotor[i] = w * w
            a.applied[i] = (1.0 - a.loss[i]) * (w * w)
        paper_view_into(a.rb, a.x)
        return
    saturate_into(a.last_u, c.u_min, c.u_max, a.applied)
    rotor_lag_into(c.lag, a.applied, a.rotor, a.applied)
    apply_loss_into(a.applied, a.loss, a.applied)
    mix_into(c.A, a.applied, a.wrench)
    zeta_into(c.disturbance, step_index * c.dt, a.zeta)
    rk4_into(a.x, a.wrench, a.zeta, c.params, c.dt, a.rk)


@njit
def specific_force_z(c, applied):
    """Thrust per unit mass along body z (m/s²), for HIL_STATE_QUATERNION's zacc."""
    ut = c.A[0, 0] * applied[0]
    for j in range(1, 4):
        ut += c.A[0, j] * applied[j]
    return ut / c.params.mass_kg


@njit
def encode_plant_into(c, a, f, i):
    """The plant's state as HIL_STATE_QUATERNION carries it (``core.wire``: ``f`` floats,
    ``i`` integers): Eq. 8's from its angles and Euler-angle rates; the rigid body's true
    quaternion and body rates. False if the state is not finite."""
    sfz = specific_force_z(c, a.applied)
    if c.model == RIGID_BODY:
        return encode_state_q_into(a.x, a.rb[QW], a.rb[QX], a.rb[QY], a.rb[QZ], sfz, f, i)
    return encode_state_into(a.x, sfz, f, i)


@njit(inline="always")   # into vehicle_controls_frame, its one compiled caller
def vehicle_apply(c, a, step_index, controls, u):
    """HIL_ACTUATOR_CONTROLS.controls -> the command in force (``decode_controls_into``; a
    refused one, False, leaves the last good one held) and one :func:`plant_step`. What the
    vehicle process does with each answer (``u``: scratch); the in-process flight loop spells
    the same calls out (``controllers/closedloop.controller_core`` says why)."""
    ok = decode_controls_into(controls, 4, c.u_min, c.u_max, c.speed, u)
    if ok:
        for k in range(4):
            a.last_u[k] = u[k]
    plant_step(c, a, step_index)
    return ok


# what :func:`vehicle_controls_frame` did with a datagram
V_STEPPED, V_REFUSED, V_OTHER = 0, 1, 2


@njit
def vehicle_state_frame(c, a, time_usec, seq, sysid, compid, f, i, pay, tx, block, tap, keep,
                        link, sim_ns, wall_ns):
    """The vehicle's half step out, in one call: the plant's state as a HIL_STATE_QUATERNION
    frame in ``tx`` (:func:`encode_plant_into`, ``core.wire.pack_state_frame``), counted and
    (``keep``) recorded on ``link`` tx. Returns the frame's length, 0 if the state is not
    finite (nothing written: the shell's path raises)."""
    if not encode_plant_into(c, a, f, i):
        return 0
    n = pack_state_frame(tx, pay, seq, sysid, compid, time_usec, f, i)
    frame_into(block, tap, keep, link, 0, sim_ns, wall_ns, tx, n)
    return n


@njit
def vehicle_controls_frame(c, a, step_index, rx, n, awaited_us, pay, h, controls, u, block, tap,
                           keep, link, sim_ns, wall_ns):
    """The vehicle's half step in, in one call: if ``rx[:n]`` is an unsigned
    HIL_ACTUATOR_CONTROLS frame answering the state of ``awaited_us``, it is counted and
    recorded (as :func:`vehicle_state_frame`) and flown: :func:`vehicle_apply` (V_STEPPED, or
    V_REFUSED for a command outside [0, 1], the last good one held). Anything else is
    V_OTHER, untouched and unrecorded: the shell's general path takes it (other messages,
    late answers, MAVLink 1, a bad CRC)."""
    if not parse_controls_frame(rx, n, pay, h, controls) or not frame_time_is(h, awaited_us):
        return V_OTHER
    frame_into(block, tap, keep, link, 1, sim_ns, wall_ns, rx, n)
    return V_STEPPED if vehicle_apply(c, a, step_index, controls, u) else V_REFUSED


@njit
def time_usec_of(step_index, dt):
    """Simulated time of step ``step_index`` in whole µs (round half to even, as Python)."""
    return round(step_index * dt * 1e6)


class Plant:
    def __init__(self, vehicle: Vehicle, dt: float, disturbance: Disturbance | None = None,
                 initial_attitude=(0.0, 0.0, 0.0), altitude_m: float = 0.0):
        self.vehicle = vehicle
        self.params = PlantParams.from_vehicle(vehicle)
        self.mixer = Mixer(vehicle)
        self.dt = float(dt)
        self.disturbance = disturbance or Disturbance()
        if vehicle.plant_model not in PLANT_MODELS:
            raise ValueError(f"vehicle {vehicle.name}: unknown plant model "
                             f"{vehicle.plant_model!r} (one of {', '.join(PLANT_MODELS)})")
        self.model = PLANT_MODELS[vehicle.plant_model]
        if self.model == PAPER:
            up, down = vehicle.rotor_time_constants_s()
            if any(vehicle.inertia_products_kg_m2) or up != down:
                raise ValueError(f"vehicle {vehicle.name}: products of inertia and separate "
                                 "spin-up/down rotor time constants need the rigid-body plant")
        self.const = PlantConst(self.params, self.mixer.A, self.mixer.u_min, self.mixer.u_max,
                                self.dt, self.disturbance.const(),
                                RotorLag.of(vehicle.rotor_time_constant_s, self.dt),
                                self.model, RigidConst.of(vehicle, self.dt),
                                vehicle.command_map == "speed")
        self.faults = FaultState(len(vehicle.motors))
        n = len(vehicle.motors)
        x = np.zeros(N_STATE)
        x[2] = float(altitude_m)
        x[3:6] = [float(a) for a in initial_attitude]
        hover = np.full(n, vehicle.hover_u)
        rb = np.zeros(N_RB)
        if self.model == RIGID_BODY:   # at rest, the rotors at hover speed
            rigid_state_into(x, np.sqrt(hover), rb)
            paper_view_into(rb, x)
        self.arrays = PlantArrays(x, hover, hover.copy(), self.faults.loss,
                                  np.zeros((5, N_STATE)), np.zeros(4), np.zeros(6),
                                  hover.copy(), rb, np.zeros((5, N_RB)), np.zeros((3, 4)))
        self.step_index = 0
        self.rejected_commands = 0
        # the argument types are the same for every Plant: one lookup per process
        self._step = entry(plant_step, self.const, self.arrays, 0, key=Plant)
        self._sfz = entry(specific_force_z, self.const, self.arrays.applied, key=Plant)
        self._encode = entry(encode_plant_into, self.const, self.arrays, np.zeros(7),
                             np.zeros(7, dtype=np.int64), key=Plant)
        self._f, self._i = np.zeros(7), np.zeros(7, dtype=np.int64)

    @property
    def state(self) -> list[float]:
        return self.arrays.x.tolist()

    @property
    def last_u(self) -> tuple[float, ...]:
        return tuple(self.arrays.last_u.tolist())

    @property
    def applied_u(self) -> tuple[float, ...]:
        return tuple(self.arrays.applied.tolist())

    @property
    def t(self) -> float:
        return self.step_index * self.dt

    @property
    def time_usec(self) -> int:
        return int(round(self.step_index * self.dt * 1e6))

    def accept(self, u) -> bool:
        """Take a motor command for the next step; a non-finite one is refused and counted."""
        last = self.arrays.last_u
        try:
            ok = u is not None and len(u) == len(last) and all(math.isfinite(v) for v in u)
        except TypeError:
            ok = False
        if not ok:
            self.rejected_commands += 1
            return False
        last[:] = [float(v) for v in u]
        return True

    def step(self, u=None) -> list[float]:
        """Advance one step with command ``u`` (or the last accepted one if ``u`` is None)."""
        if u is not None:
            self.accept(u)
        self._step(self.const, self.arrays, self.step_index)
        self.step_index += 1
        return self.state

    def specific_force_z(self) -> float:
        """Thrust per unit mass along body z (m/s²), for HIL_STATE_QUATERNION's zacc."""
        return self._sfz(self.const, self.arrays.applied)

    def hil_state(self):
        """The state now as HIL_STATE_QUATERNION carries it (``core.wire.HilState``);
        ValueError if it is not finite."""
        if not self._encode(self.const, self.arrays, self._f, self._i):
            raise ValueError("plant state must be finite")
        return hil_state_of(self.time_usec, self._f, self._i)

    @property
    def quaternion_ned(self) -> tuple[float, float, float, float]:
        """The body (FRD) -> NED attitude quaternion (w, x, y, z), float64."""
        if self.model == RIGID_BODY:
            q = self.arrays.rb[QW:QZ + 1].tolist()
            return (q[0], q[1], -q[2], -q[3])
        s = self.arrays.x
        return euler_to_quaternion(s[3], -s[4], -s[5])
