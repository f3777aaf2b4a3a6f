"""Campaign files (``campaigns/*.toml``): what to sample, how many flights, what counts as success.

Example (see ``campaigns/envelope.toml`` for every key, documented)::

    name = "envelope"
    scenario = "../scenarios/nominal.toml"   # vehicle, reference, dt (relative to this file)
    laws = ["nn_anftsmc", "anftsmc", "asmc", "smc"]
    preset = "tuned"
    flights = 1000                            # sampled cases; every law flies every case

    [presets]                                 # optional: a law's own preset, over 'preset'
    smc = "tuned_sih"
    seed = 20201541
    duration_s = 30.0

    [sample]
    faulty_motors = { choice = [1] }          # how many motors fail
    motor_ids = [1, 2, 3, 4]                  # which may fail (drawn without replacement)
    onset_s = { uniform = [5.0, 15.0] }       # per faulty motor
    severity = { uniform = [0.0, 1.0] }       # per faulty motor; 1 = motor off
    intermittent = 0.25                       # probability that the faults switch on and off
    on_s = { uniform = [1.0, 5.0] }           # ... on this long, then
    off_s = { uniform = [1.0, 5.0] }          # ... off this long, repeating
    inertia_mismatch = { uniform = [-0.1, 0.2] }
    disturbance_rad_s2 = { uniform = [0.0, 0.2] }   # magnitude of d_k (Eq. 10) ...
    disturbance_direction = "random"                # ... uniform on the sphere, or [x, y, z]
    initial_attitude_rad = { uniform = [-0.2, 0.2] } # each of roll, pitch, yaw

    reference_amplitude_rad = 0.0   # a random attitude reference: one sine per axis of
    reference_frequency_hz = 0.1    # these, random phase (0: the base scenario's reference)

    [criteria]
    skip_s = 5.0                 # the reaching transient from the start is not judged
    recovery_s = 3.0             # after every fault change, this long to come back
    attitude_error_rad = 0.2     # |error| on every axis, outside those windows
    tilt_rad = 1.0               # |roll| or |pitch| beyond this at any time: lost
    degraded_tilt_rad = 0.5      # relaxed hover: thrust axis tilt, outside those windows
    degraded_tilt_max_rad = 1.5708   # ... and at any time
    altitude_band_m = 1.0        # relaxed hover: |altitude - reference|, outside them
    gyro_range_rad_s = 34.9      # a gyro axis at its full scale at any time: lost

With the FDI (``fdi``, a mode or a list of modes; campaigns/envelope_spin.toml)::

    fdi = ["watch", "supervise"]   # every law flies every case once per mode
    gyro_noise_rad_s = 0.009487    # per-sample gyro noise the FDI and the law see

``off`` (the default): the flight core as before (``sim.simulate``), no FDI; ``watch``: the FDI
runs and its detections are scored, nobody acts on them; ``supervise``: the degraded-mode
supervisor reconfigures on them (controllers/spin.py). ``watch`` and ``supervise`` fly
``analysis.fdi_flight.fly_fdi`` (the SITL's per-step functions in a Python loop).

A distribution is a number (constant), ``{ uniform = [lo, hi] }`` or
``{ choice = [a, b, ...], weights = [...] }`` (weights optional). Every value a distribution can
produce is checked against the range the scenario loader accepts, so any sampled flight can be
written as a scenario file and flown with ``quadftc run``.

Severities are drawn to four decimals (see SEVERITY_DECIMALS). The base scenario gives the
vehicle, the reference and dt; its own faults, disturbance, inertia mismatch and initial
attitude are replaced by the sampled ones.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ..config import ConfigError, Table, load_toml
from ..core.faults import Disturbance, FaultEvent, FaultSchedule, N_MOTORS
from ..core.laws import FDI_MODES
from ..shipped import shipped_dir
from ..scenario import Scenario, load_scenario, resolve_scenario
from ..analysis.metrics import AXES
from ..analysis.outcome import Criteria
from ..core.reference import AttitudeReference, AxisReference, Sine

CAMPAIGN_DIR = shipped_dir("campaigns")   # package data (quadftc_sitl/shipped.py), in a wheel too

# Severities are drawn to 1e-4: MAVLink carries a fault's loss as float32
# (MAV_CMD_INJECT_FAILURE param4), and the vehicle reads back the shortest decimal of that
# float32 (core.wire.f32_decimal), so a 4-decimal loss arrives exactly and the flight
# over UDP equals the campaign's flight bit for bit. A full-precision double would not.
SEVERITY_DECIMALS = 4


# ----------------------------------------------------------------------------- distributions

@dataclass(frozen=True)
class Dist:
    """One sampled quantity: ``const`` (values[0]), ``uniform`` [values[0], values[1]) or
    ``choice`` among values (with optional weights)."""
    kind: str
    values: tuple[float, ...]
    weights: tuple[float, ...] | None = None

    def draw(self, rng: np.random.Generator) -> float:
        if self.kind == "const":
            return self.values[0]
        if self.kind == "uniform":
            lo, hi = self.values
            return float(rng.uniform(lo, hi)) if hi > lo else lo
        p = None if self.weights is None else np.asarray(self.weights) / sum(self.weights)
        return self.values[int(rng.choice(len(self.values), p=p))]

    @property
    def lo(self) -> float:
        return min(self.values)

    @property
    def hi(self) -> float:
        return max(self.values)

    def describe(self) -> str:
        if self.kind == "const":
            return f"{self.values[0]:g}"
        if self.kind == "uniform":
            return f"uniform [{self.values[0]:g}, {self.values[1]:g}]"
        return "choice {" + ", ".join(f"{v:g}" for v in self.values) + "}"


def read_dist(t: Table, key: str, default, lo: float, hi: float, integer: bool = False,
              hi_open: bool = False) -> Dist:
    """A distribution under ``key``; every value it can produce must lie in [lo, hi]."""
    raw = t.raw(key, default)
    rng_s = f"[{lo:g}, {hi:g}{')' if hi_open else ']'}"

    def check(v) -> float:
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise t.error(key, "values must be finite numbers", v)
        if integer and not (isinstance(v, int) or float(v).is_integer()):
            raise t.error(key, "values must be integers", v)
        if v < lo or v > hi or (hi_open and v == hi):
            raise t.error(key, f"values must lie in {rng_s}", v)
        return float(v)

    if isinstance(raw, (int, float)) and not isinstance(raw, bool):
        return Dist("const", (check(raw),))
    if not isinstance(raw, dict):
        raise t.error(key, "must be a number, { uniform = [lo, hi] } or "
                      "{ choice = [...], weights = [...] }", raw)
    d = Table(raw, t.file, t._key(key))
    kinds = [k for k in ("uniform", "choice") if d.has(k)]
    if len(kinds) != 1:
        raise t.error(key, "must hold exactly one of 'uniform' or 'choice'", raw)
    kind = kinds[0]
    vals = d.raw(kind)
    if not isinstance(vals, list) or not vals:
        raise d.error(kind, "must be a non-empty list of numbers", vals)
    vals = tuple(check(v) for v in vals)
    weights = None
    if kind == "uniform":
        if integer:
            raise d.error(kind, "an integer quantity takes 'choice', not 'uniform'", vals)
        if len(vals) != 2 or vals[0] > vals[1]:
            raise d.error(kind, "must be [lo, hi] with lo <= hi", list(vals))
    else:
        if d.has("weights"):
            w = d.raw("weights")
            if not isinstance(w, list) or len(w) != len(vals) or any(
                    isinstance(x, bool) or not isinstance(x, (int, float))
                    or not math.isfinite(x) or x < 0 for x in w) or sum(w) <= 0:
                raise d.error("weights", f"must be {len(vals)} non-negative numbers, not all 0",
                              w)
            weights = tuple(float(x) for x in w)
    d.done()
    return Dist(kind, vals, weights)


# ---------------------------------------------------------------------------- the file

@dataclass(frozen=True)
class Sampling:
    faulty_motors: Dist
    motor_ids: tuple[int, ...]
    onset_s: Dist
    severity: Dist
    intermittent: float
    on_s: Dist
    off_s: Dist
    inertia_mismatch: Dist
    disturbance_rad_s2: Dist
    disturbance_direction: tuple[float, float, float] | None   # None: uniform on the sphere
    initial_attitude_rad: Dist
    reference_amplitude_rad: Dist
    reference_frequency_hz: Dist


@dataclass(frozen=True)
class Campaign:
    name: str
    description: str
    path: str
    text: str
    base: Scenario
    base_path: str
    laws: tuple[str, ...]
    preset: str
    flights: int            # cases; the database holds flights x len(laws) rows
    seed: int
    duration_s: float
    sample: Sampling
    criteria: Criteria
    fdi: tuple[str, ...] = ("off",)     # FDI modes, each flown by every law on every case
    law_presets: tuple[tuple[str, str], ...] = ()   # [presets]: law -> preset, over ``preset``
    gyro_noise_rad_s: float = 0.0       # on what the law and the FDI see (FDI flights)

    @property
    def steps(self) -> int:
        return int(round(self.duration_s / self.base.dt_s))

    @property
    def total(self) -> int:
        """Rows in the finished database: every law on every case, in every FDI mode."""
        return self.flights * len(self.laws) * len(self.fdi)

    def variant(self, flight_id: int) -> tuple[int, str, str]:
        """Flight id -> (case, law, FDI mode). Ids run case by case, law by law within a case,
        mode by mode within a law (with one mode, id = case x laws + law)."""
        if not 0 <= flight_id < self.total:
            raise ValueError(f"flight id {flight_id} outside 0..{self.total - 1}")
        m = len(self.fdi)
        lk, mi = divmod(flight_id, m)
        return lk // len(self.laws), self.laws[lk % len(self.laws)], self.fdi[mi]

    def preset_for(self, law: str) -> str:
        """The gain preset ``law`` flies: its ``[presets]`` entry, else ``preset``."""
        return dict(self.law_presets).get(law, self.preset)

    def flight(self, flight_id: int) -> tuple[int, str]:
        """Flight id -> (case, law)."""
        case, law, _ = self.variant(flight_id)
        return case, law

    def params(self, case: int) -> "FlightParams":
        return sample_case(self, case)


def resolve_campaign(arg: str) -> Path:
    p = Path(arg)
    if p.exists() or p.suffix:
        return p
    cand = CAMPAIGN_DIR / f"{arg}.toml"
    return cand if cand.exists() else p


def _distinct_names(t, key: str, default, choices, must: str) -> list:
    """Key ``key`` of table ``t``: one name or a non-empty list of distinct names among
    ``choices`` (a bare string is a list of one), else ``must`` + the choices as the error."""
    v = t.raw(key, default)
    if isinstance(v, str):
        v = [v]
    if not isinstance(v, list) or not v or any(x not in choices for x in v) \
            or len(set(v)) != len(v):
        raise t.error(key, must + ", ".join(choices), v)
    return v


def load_campaign(path: str | Path) -> Campaign:
    """Read and check a campaign file; errors name the file and the key."""
    from ..controllers import LAWS, presets
    path = Path(path)
    t, text = load_toml(path)
    name = t.string("name", path.stem)
    desc = t.string("description", "")
    spath = t.string("scenario", "nominal")
    # a path relative to the campaign file, or a shipped scenario's name ("nominal")
    sfile = (path.parent / spath).resolve()
    if not sfile.exists() and not Path(spath).suffix:
        sfile = resolve_scenario(spath)
    try:
        base = load_scenario(sfile)
    except ConfigError as e:
        raise ConfigError(f"{path}: key 'scenario' = {spath!r}: {e}") from None
    laws = _distinct_names(t, "laws", list(LAWS), LAWS,
                           "must be a non-empty list of distinct laws among ")
    preset = t.string("preset", "tuned", choices=tuple(presets()))
    pt = t.table("presets", {})
    law_presets = tuple((L, pt.string(L, preset, choices=tuple(presets()))) for L in laws
                        if pt.has(L))
    pt.done()
    flights = t.integer("flights", lo=1, hi=10_000_000)
    seed = t.integer("seed", lo=0, hi=2**63 - 1)
    duration = t.number("duration_s", base.duration_s, lo=0.0, hi=1e6, lo_open=True)
    if duration / base.dt_s < 2:
        raise t.error("duration_s", "must be at least two steps", duration)

    s = t.table("sample", {})
    faulty = read_dist(s, "faulty_motors", 1, 0, N_MOTORS, integer=True)
    ids = s.raw("motor_ids", list(range(1, N_MOTORS + 1)))
    if not isinstance(ids, list) or not ids or len(set(ids)) != len(ids) or any(
            isinstance(i, bool) or not isinstance(i, int) or not 1 <= i <= N_MOTORS
            for i in ids):
        raise s.error("motor_ids", f"must be a non-empty list of distinct motors 1..{N_MOTORS}",
                      ids)
    if faulty.hi > len(ids):
        raise s.error("faulty_motors", f"cannot exceed the {len(ids)} motor(s) in motor_ids",
                      faulty.hi)
    onset = read_dist(s, "onset_s", 0.5 * duration, 0.0, duration, hi_open=True)
    severity = read_dist(s, "severity", 1.0, 0.0, 1.0)
    inter = s.number("intermittent", 0.0, lo=0.0, hi=1.0)
    on_s = read_dist(s, "on_s", 1.0, 1e-3, 1e5)
    off_s = read_dist(s, "off_s", 1.0, 1e-3, 1e5)
    mismatch = read_dist(s, "inertia_mismatch", 0.0, -0.9, 10.0)
    dmag = read_dist(s, "disturbance_rad_s2", 0.0, 0.0, 1e3)
    ddir = s.raw("disturbance_direction", "random")
    if ddir == "random":
        direction = None
    elif isinstance(ddir, list) and len(ddir) == 3 and all(
            not isinstance(x, bool) and isinstance(x, (int, float)) and math.isfinite(x)
            for x in ddir) and any(ddir):
        n = math.sqrt(sum(x * x for x in ddir))
        direction = tuple(float(x) / n for x in ddir)
    else:
        raise s.error("disturbance_direction", "must be \"random\" or a non-zero [x, y, z]",
                      ddir)
    att0 = read_dist(s, "initial_attitude_rad", 0.0, -1.0, 1.0)
    ref_amp = read_dist(s, "reference_amplitude_rad", 0.0, 0.0, 1.0)
    ref_hz = read_dist(s, "reference_frequency_hz", 0.1, 0.0, 100.0)
    s.done()
    fdi = _distinct_names(t, "fdi", "off", FDI_MODES,
                          "must be a mode or a list of distinct modes among ")
    from ..analysis.fdi_flight import GYRO_SIGMA_RAD_S
    noise = t.number("gyro_noise_rad_s", GYRO_SIGMA_RAD_S, lo=0.0, hi=10.0)

    c = t.table("criteria", {})
    dc = Criteria()
    skip = c.number("skip_s", dc.skip_s, lo=0.0, hi=duration)
    crit = Criteria(skip_s=skip,
                    recovery_s=c.number("recovery_s", dc.recovery_s, lo=0.0, hi=1e5),
                    attitude_error_rad=c.number("attitude_error_rad", dc.attitude_error_rad,
                                                lo=0.0, hi=math.pi, lo_open=True),
                    tilt_rad=c.number("tilt_rad", dc.tilt_rad, lo=0.0, hi=math.pi,
                                      lo_open=True),
                    degraded_tilt_rad=c.number("degraded_tilt_rad", dc.degraded_tilt_rad,
                                               lo=0.0, hi=math.pi, lo_open=True),
                    degraded_tilt_max_rad=c.number("degraded_tilt_max_rad",
                                                   dc.degraded_tilt_max_rad, lo=0.0, hi=math.pi,
                                                   lo_open=True),
                    altitude_band_m=c.number("altitude_band_m", dc.altitude_band_m, lo=0.0,
                                             hi=1e6, lo_open=True),
                    gyro_range_rad_s=c.number("gyro_range_rad_s", dc.gyro_range_rad_s,
                                              lo=0.0, hi=1e6, lo_open=True))
    c.done()
    t.done()
    sampling = Sampling(faulty, tuple(int(i) for i in ids), onset, severity, inter, on_s, off_s,
                        mismatch, dmag, direction, att0, ref_amp, ref_hz)
    return Campaign(name=name, description=desc, path=str(path), text=text, base=base,
                    base_path=str(sfile), laws=tuple(laws), preset=preset, flights=flights,
                    seed=seed, duration_s=duration, sample=sampling, criteria=crit,
                    fdi=tuple(fdi), gyro_noise_rad_s=noise, law_presets=law_presets)


# ------------------------------------------------------------------------------- one case

@dataclass(frozen=True)
class FlightParams:
    """Everything sampled for one case (the same for every law)."""
    case: int
    motors: tuple[int, ...]                  # faulty motors, ascending
    severity: tuple[float, ...]              # per faulty motor
    onset_s: tuple[float, ...]               # per faulty motor
    intermittent: bool
    on_s: float
    off_s: float
    inertia_mismatch: float
    disturbance_rad_s2: tuple[float, float, float]
    initial_attitude_rad: tuple[float, float, float]
    # a random attitude reference, per axis (amplitude rad, frequency Hz, phase rad); None:
    # the base scenario's
    reference: tuple[tuple[float, float, float], ...] | None = None

    def events(self, duration_s: float) -> tuple[FaultEvent, ...]:
        """The fault schedule: each faulty motor from its onset; intermittent faults switch off
        after ``on_s`` and back on after ``off_s``, repeating. Events from ``duration_s`` on are
        left out (they would never take effect)."""
        out = []
        for m, sev, t0 in zip(self.motors, self.severity, self.onset_s):
            if not self.intermittent:
                if t0 < duration_s:
                    out.append(FaultEvent(t0, m, sev))
                continue
            k = 0
            while True:
                on = t0 + k * (self.on_s + self.off_s)
                if on >= duration_s:
                    break
                out.append(FaultEvent(on, m, sev))
                off = on + self.on_s
                if off >= duration_s:
                    break
                out.append(FaultEvent(off, m, 0.0))
                k += 1
        return tuple(out)

    def row(self) -> dict:
        """The sampled parameters as database columns (per motor: 0 / NULL when healthy)."""
        sev = {m: s for m, s in zip(self.motors, self.severity)}
        ons = {m: o for m, o in zip(self.motors, self.onset_s)}
        r = dict(case_id=self.case, n_faulty=len(self.motors),
                 motors=",".join(str(m) for m in self.motors),
                 severity=max(self.severity, default=0.0),
                 onset_s=min(self.onset_s, default=None),
                 intermittent=int(self.intermittent),
                 on_s=self.on_s if self.intermittent else None,
                 off_s=self.off_s if self.intermittent else None,
                 inertia_mismatch=self.inertia_mismatch)
        for m in range(1, N_MOTORS + 1):
            r[f"severity_m{m}"] = sev.get(m, 0.0)
            r[f"onset_m{m}_s"] = ons.get(m)
        d = self.disturbance_rad_s2
        r.update(disturbance_rad_s2=math.sqrt(sum(x * x for x in d)), dist_roll_rad_s2=d[0],
                 dist_pitch_rad_s2=d[1], dist_yaw_rad_s2=d[2])
        a = self.initial_attitude_rad
        r.update(init_roll_rad=a[0], init_pitch_rad=a[1], init_yaw_rad=a[2])
        for ax, (amp, hz, ph) in zip(AXES, self.reference or ((None,) * 3,) * 3):
            r.update({f"ref_{ax}_amp_rad": amp, f"ref_{ax}_hz": hz, f"ref_{ax}_phase_rad": ph})
        return r


def case_rng(seed: int, case: int) -> np.random.Generator:
    """Case ``case``'s generator: from the root seed and the case number alone."""
    return np.random.default_rng(np.random.SeedSequence(entropy=seed, spawn_key=(case,)))


def sample_case(c: Campaign, case: int) -> FlightParams:
    """Draw case ``case``. Every draw happens in the same order whatever was drawn before it,
    so a case depends on (seed, case, campaign file) only."""
    s = c.sample
    rng = case_rng(c.seed, case)
    n = int(round(s.faulty_motors.draw(rng)))
    order = rng.permutation(len(s.motor_ids))
    motors = tuple(sorted(s.motor_ids[i] for i in order[:n]))
    sev_all = [round(s.severity.draw(rng), SEVERITY_DECIMALS) for _ in range(N_MOTORS)]
    ons_all = [s.onset_s.draw(rng) for _ in range(N_MOTORS)]
    inter = bool(rng.random() < s.intermittent)
    on_s, off_s = s.on_s.draw(rng), s.off_s.draw(rng)
    mismatch = s.inertia_mismatch.draw(rng)
    mag = s.disturbance_rad_s2.draw(rng)
    v = rng.standard_normal(3)
    if s.disturbance_direction is None:
        nv = float(np.linalg.norm(v))
        u = v / nv if nv > 0 else np.array([1.0, 0.0, 0.0])
    else:
        u = np.asarray(s.disturbance_direction)
    dist = tuple(float(x) for x in mag * u)
    att0 = tuple(s.initial_attitude_rad.draw(rng) for _ in range(3))
    # drawn last: campaigns without a random reference keep every case they had
    ref = None
    if not (s.reference_amplitude_rad.kind == "const" and s.reference_amplitude_rad.values[0] == 0):
        ref = tuple((s.reference_amplitude_rad.draw(rng), s.reference_frequency_hz.draw(rng),
                     float(rng.uniform(0.0, 2 * math.pi))) for _ in range(3))
    return FlightParams(case, motors, tuple(sev_all[m - 1] for m in motors),
                        tuple(ons_all[m - 1] for m in motors), inter, on_s, off_s, mismatch,
                        dist, att0, ref)


def flight_scenario(c: Campaign, p: FlightParams, duration_s: float | None = None) -> Scenario:
    """The scenario that case ``p`` flies (``duration_s``: shortened, e.g. to a lost flight's
    end)."""
    return case_scenario(c.base, c.name, p, c.duration_s if duration_s is None else duration_s)


def case_scenario(base: Scenario, name: str, p: FlightParams, duration_s: float) -> Scenario:
    ref = base.reference
    if p.reference is not None:
        ref = AttitudeReference(*(AxisReference(0.0, (Sine(a, f, ph),)) for a, f, ph in
                                  p.reference), base.reference.altitude_m)
    return replace(base, name=f"{name}_case{p.case}", reference=ref,
                   description=f"campaign {name}, case {p.case}", duration_s=duration_s,
                   faults=FaultSchedule(p.events(duration_s)),
                   disturbance=Disturbance(p.disturbance_rad_s2),
                   inertia_mismatch=p.inertia_mismatch,
                   initial_attitude_rad=p.initial_attitude_rad, source="")


def params_from_row(r: dict) -> FlightParams:
    """A database row's sampled parameters back as :class:`FlightParams` (REAL columns are
    doubles: exact)."""
    motors = tuple(int(m) for m in r["motors"].split(",") if m)
    inter = bool(r["intermittent"])
    return FlightParams(int(r["case_id"]), motors,
                        tuple(r[f"severity_m{m}"] for m in motors),
                        tuple(r[f"onset_m{m}_s"] for m in motors), inter,
                        r["on_s"] if inter else 0.0, r["off_s"] if inter else 0.0,
                        r["inertia_mismatch"],
                        (r["dist_roll_rad_s2"], r["dist_pitch_rad_s2"], r["dist_yaw_rad_s2"]),
                        (r["init_roll_rad"], r["init_pitch_rad"], r["init_yaw_rad"]),
                        None if r.get("ref_roll_amp_rad") is None else
                        tuple((r[f"ref_{ax}_amp_rad"], r[f"ref_{ax}_hz"],
                               r[f"ref_{ax}_phase_rad"]) for ax in AXES))


# ----------------------------------------------------------------------- as a scenario file

def _f(x: float) -> str:
    """A float as TOML that reads back to the same double (repr round-trips)."""
    x = float(x)
    if not math.isfinite(x):
        raise ValueError(f"cannot write {x!r} to a scenario file")
    return repr(x)


def _axis_toml(ax) -> str:
    items = []
    for i, s in enumerate(ax.sines):
        off = f"offset_rad = {_f(ax.offset_rad)}, " if i == 0 else ""
        items.append(f"{{ {off}amplitude_rad = {_f(s.amplitude_rad)}, "
                     f"frequency_hz = {_f(s.frequency_hz)}, phase_rad = {_f(s.phase_rad)} }}")
    if not items:
        items.append(f"{{ offset_rad = {_f(ax.offset_rad)} }}")
    return "[" + ", ".join(items) + "]"


def scenario_toml(sc: Scenario, vehicle_file: str, comment: str = "") -> str:
    """``sc`` as a scenario file :func:`~quadftc_sitl.scenario.load_scenario` reads back to the
    same numbers (every float written with repr; only keys the loader accepts)."""
    d = sc.disturbance
    lines = [f"# {line}" for line in comment.splitlines()] + [
        f"name = {_q(sc.name)}",
        f"description = {_q(sc.description)}",
        f"duration_s = {_f(sc.duration_s)}",
        f"dt_s = {_f(sc.dt_s)}",
        f"vehicle = {_q(vehicle_file)}",
        "",
        "[reference]",
        f"altitude_m = {_f(sc.reference.altitude_m)}",
        f"roll = {_axis_toml(sc.reference.roll)}",
        f"pitch = {_axis_toml(sc.reference.pitch)}",
        f"yaw = {_axis_toml(sc.reference.yaw)}",
        "",
        "[initial]",
        "attitude_rad = [" + ", ".join(_f(x) for x in sc.initial_attitude_rad) + "]",
        "",
        "[uncertainty]",
        f"inertia_mismatch = {_f(sc.inertia_mismatch)}",
        "",
        "[disturbance]",
        "offset_rad_s2 = [" + ", ".join(_f(x) for x in d.offset_rad_s2) + "]",
        "amplitude_rad_s2 = [" + ", ".join(_f(x) for x in d.amplitude_rad_s2) + "]",
        f"frequency_hz = {_f(d.frequency_hz)}",
        "phase_rad = [" + ", ".join(_f(x) for x in d.phase_rad) + "]",
        "",
        "[plant]",   # the plant flown (the vehicle file's, or the base scenario's override)
        f"model = {_q(sc.vehicle.plant_model)}",
    ]
    for e in sc.faults.events:   # already in time order; one event per table, no end_s
        lines += ["", "[[fault]]", f"t_s = {_f(e.t_s)}", f"motor = {int(e.motor)}",
                  f"loss = {_f(e.loss)}"]
    return "\n".join(lines) + "\n"


def _q(s: str) -> str:
    """A TOML basic string."""
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
