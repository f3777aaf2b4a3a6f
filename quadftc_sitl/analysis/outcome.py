"""One flight's outcome and figures, from its :class:`~quadftc_sitl.logrow.FlightLog` alone.

A flight is **lost** at the first step where any of these holds (the campaign file's
``[criteria]``):

* ``non-finite``: the attitude, the error or a motor command is NaN or infinite;
* ``tilt``: |roll| or |pitch| exceeds ``tilt_rad`` (at any time, including the start);
* ``attitude error``: |error| on some axis exceeds ``attitude_error_rad`` at a time that is
  judged: from ``skip_s`` on (the reaching transient from the start is not judged), and not
  within ``recovery_s`` after a fault change (a fault switching on, or off, or changing).

**Degraded mode** (flights flown with the motor FDI and the supervisor, ``fdi`` of a campaign
file; controllers/spin.py): at the steps where the supervisor had declared the relaxed hover
(yaw given up, the vehicle spinning), the roll/pitch/yaw rules above give way to

* ``thrust axis``: the thrust axis' tilt from vertical, arccos(cos φ cos θ), exceeds
  ``degraded_tilt_max_rad`` at any time (default π/2: the thrust no longer holds the vehicle
  up at all), or ``degraded_tilt_rad`` at a judged time. The hard bound is not ``tilt_rad``:
  entering the relaxed hover after a complete loss swings the thrust axis far (up to 80-85°
  for 0.3-0.5 s on px4_sih_spin, docs/results.md) before the spin settles;
* ``altitude``: |altitude - reference| exceeds ``altitude_band_m`` at a judged time;

at every other step (nominal, reallocated, and the de-spin after a hand-back, mode 3) the
full-attitude rules hold, the error taken against the reference the flight controller was
tracking: after a hand-back from the relaxed hover its yaw reference starts at the heading the
spin left and de-spins at a bounded rate (controllers/spin.py, YawHandback), and the yaw is
judged against that; and on every step of such a flight (whatever the mode) ``spin rate``:
some body rate the gyro reported reached its full scale ``gyro_range_rad_s`` (a gyro at its
rail no longer measures the spin), and ``non-finite`` covers the rates and the altitude as well. A flight that ended before
its duration (a state the wire could not carry, a non-finite state) is lost at its last step.

Otherwise it **kept control**. Being lost is final: the row describes the flight up to and
including the step of loss (``t_loss_s``) and no further, so a flight core that stops computing a
flight at that step (early stop) gives exactly the same row as one that flies to the end; kept
flights are never cut (:class:`EarlyStop` is that stop, for ``simulate(stop=...)``). Everything
is vectorised numpy over the whole log.

Figures per row, over the flight as judged (cut at the loss):
windows ``pre`` (``skip_s`` to the first fault change) and ``post`` (first fault change to the
end): RMSE and peak |error| per axis; effort after ``skip_s``: total variation of the motor
commands per second (sum of the four), RMS deviation of the commands from their mean (mean of
the four), fraction of samples with some motor at a limit.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .metrics import AXES

EPS = 1e-9


@dataclass(frozen=True)
class Criteria:
    """When a flight counts as lost (see this module). The defaults are a campaign file's
    and what ``quadftc compare`` / ``run`` / ``report`` judge their flights by."""
    skip_s: float = 5.0
    recovery_s: float = 3.0
    attitude_error_rad: float = 0.2
    tilt_rad: float = 1.0
    # degraded mode (the relaxed hover), see the module docstring
    degraded_tilt_rad: float = 0.5            # 29 deg
    degraded_tilt_max_rad: float = math.pi / 2
    altitude_band_m: float = 1.0
    gyro_range_rad_s: float = math.radians(2000.0)


def _first(mask: np.ndarray) -> int | None:
    i = int(np.argmax(mask)) if len(mask) else 0
    return i if len(mask) and mask[i] else None


def in_recovery(t: np.ndarray, onsets, recovery_s: float) -> np.ndarray:
    """True where ``t`` lies within ``recovery_s`` after the latest fault change."""
    on = np.sort(np.asarray(list(onsets), dtype=float))
    if not len(on) or recovery_s <= 0:
        return np.zeros(len(t), dtype=bool)
    k = np.searchsorted(on, t + EPS, side="right") - 1
    ok = k >= 0
    out = np.zeros(len(t), dtype=bool)
    out[ok] = t[ok] < on[k[ok]] + recovery_s - EPS
    return out


# Arrays are handled transposed, one contiguous row per axis or motor ((3, n), (4, n)):
# numpy's reductions across a few long rows are several times faster than along the short
# axis of (n, 3), and this runs once per flight on 100,000 samples.

def _finite_cols(*arrays) -> np.ndarray | None:
    """Samples where some array has a non-finite value; None if every value is finite (the
    common case, checked with one sum per array)."""
    with np.errstate(invalid="ignore", over="ignore"):
        if all(np.isfinite(a.sum()) for a in arrays):
            return None
    bad = np.zeros(arrays[0].shape[1], dtype=bool)
    for a in arrays:
        bad |= ~np.isfinite(a).all(0)
    return bad


def _judge(t, att, abs_e, u, crit: Criteria, onsets, deg=None):
    """``att`` (3, n), ``abs_e`` (3, n), ``u`` (4, n), transposed. ``deg``: None, or
    (relaxed (n,) bool, rates (3, n), altitude error (n,), truncated) of a flight flown with
    the supervisor (the degraded-mode rules of the module docstring)."""
    cands = []
    extra = () if deg is None else (deg[1], deg[2][None, :])
    bad = _finite_cols(att, abs_e, u, *extra)
    if bad is not None:
        i = _first(bad)
        cands.append((i, 0, "non-finite state"))
    if deg is not None and deg[3] and len(t):
        cands.append((len(t) - 1, 0, "non-finite state: the flight could not go on"))
    relaxed = np.zeros(len(t), dtype=bool) if deg is None else deg[0]
    nominal = ~relaxed
    with np.errstate(invalid="ignore"):
        tilt = np.maximum(np.abs(att[0]), np.abs(att[1]))
        i = _first(nominal & (tilt > crit.tilt_rad))
        if i is not None:
            ax = AXES[0 if abs(att[0, i]) >= abs(att[1, i]) else 1]
            cands.append((i, 1, f"tilt: |{ax}| > {crit.tilt_rad:g} rad"))
        judged = t >= crit.skip_s - EPS
        judged &= ~in_recovery(t, onsets, crit.recovery_s)
        i = _first(judged & nominal & (abs_e.max(0) > crit.attitude_error_rad))
        if i is not None:
            ax = AXES[int(np.argmax(abs_e[:, i]))]
            cands.append((i, 2, f"attitude error: |e {ax}| > {crit.attitude_error_rad:g} rad"))
        if deg is not None:
            _rel, rates, alt_err, _trunc = deg
            if relaxed.any():
                axis = np.arccos(np.clip(np.cos(att[0]) * np.cos(att[1]), -1.0, 1.0))
                hard = crit.degraded_tilt_max_rad
                i = _first(relaxed & ((axis > hard)
                                      | (judged & (axis > crit.degraded_tilt_rad))))
                if i is not None:
                    lim = hard if axis[i] > hard else crit.degraded_tilt_rad
                    cands.append((i, 1, f"thrust axis: tilt > {lim:g} rad (relaxed hover)"))
                i = _first(relaxed & judged & (np.abs(alt_err) > crit.altitude_band_m))
                if i is not None:
                    cands.append((i, 2, f"altitude: |error| > {crit.altitude_band_m:g} m "
                                        "(relaxed hover)"))
            i = _first(np.abs(rates).max(0) >= crit.gyro_range_rad_s * (1 - 1e-9))
            if i is not None:
                cands.append((i, 1, f"spin rate: a gyro axis at its "
                                    f"{crit.gyro_range_rad_s:g} rad/s range"))
    if not cands:
        return "ok", None, None
    i, _, why = min(cands)
    return "lost", why, i


def _arrays(log):
    """t (n,), attitude (3, n), |error| (3, n), error (3, n), motors (4, n)."""
    t = np.asarray(log.t, dtype=float)
    att = np.ascontiguousarray(np.asarray(log.attitude, dtype=float).T)
    e = np.ascontiguousarray(np.asarray(log.error, dtype=float).T)
    u = np.ascontiguousarray(np.asarray(log.motors, dtype=float).T)
    with np.errstate(invalid="ignore"):
        return t, att, np.abs(e), e, u


def _degraded(f, z_ref: float, k0: int = 0, k1: int | None = None, truncated: bool = False):
    """The degraded-mode arrays of ``_judge`` from an FDI flight (analysis/fdi_flight.py)
    over steps k0..k1-1."""
    sl = slice(k0, k1)
    return (np.asarray(f.mode[sl]) == RELAXED_HOVER,
            np.ascontiguousarray(np.asarray(f.rates[sl], dtype=float).T),
            np.asarray(f.altitude[sl], dtype=float) - z_ref, truncated)


# the supervisor's mode number for the relaxed hover (controllers/spin.py, Supervisor.mode)
RELAXED_HOVER = 2


def judge(log, crit: Criteria, onsets, fdi=None, z_ref: float = 0.0,
          truncated: bool = False) -> tuple[str, str | None, int | None]:
    """("ok" | "lost", reason, index of the step of loss). ``fdi``: the flight's FDI record
    (``fly_fdi(...).flown()``, whose arrays ``log`` may be), for the degraded-mode rules."""
    t, att, abs_e, _e, u = _arrays(log)
    deg = None if fdi is None else _degraded(fdi, z_ref, truncated=truncated)
    return _judge(t, att, abs_e, u, crit, onsets, deg)


class EarlyStop:
    """``simulate(..., stop=EarlyStop(criteria, onsets))``: ends a flight at its step of loss.

    Every rule is a test of one sample (its time, attitude, error and motor commands; the
    recovery windows depend on the time and the fault changes only), so judging each piece of
    the flight as it is flown finds exactly the step :func:`judge` finds on the whole log, and
    the row computed from the stopped flight equals the row of the flight flown to the end."""

    def __init__(self, crit: Criteria, onsets, z_ref: float | None = None):
        """``z_ref``: the flight is an FDI flight (``fly_fdi(stop=...)``), judged with the
        degraded-mode rules against this altitude reference."""
        self.crit, self.onsets, self.z_ref = crit, list(onsets), z_ref

    def __call__(self, out, k0: int, k1: int) -> int | None:
        t = np.asarray(out.t[k0:k1], dtype=float)
        att = np.ascontiguousarray(out.attitude[k0:k1].T)
        e = np.ascontiguousarray(out.error[k0:k1].T)
        u = np.ascontiguousarray(out.motors[k0:k1].T)
        deg = None if self.z_ref is None else _degraded(out, self.z_ref, k0, k1)
        with np.errstate(invalid="ignore"):
            status, _, i = _judge(t, att, np.abs(e), u, self.crit, self.onsets, deg)
        return None if status == "ok" else k0 + i


def _v(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _window(e2: np.ndarray, abs_e: np.ndarray, a: int, b: int, name: str) -> dict:
    """RMSE and peak |error| per axis over samples a..b-1 (None if empty)."""
    out = {}
    if b > a:
        rm = np.sqrt(e2[:, a:b].sum(1) / (b - a))
        pk = abs_e[:, a:b].max(1)
    for k, ax in enumerate(AXES):
        out[f"rmse_{name}_{ax}_rad"] = _v(rm[k]) if b > a else None
        out[f"peak_{name}_{ax}_rad"] = _v(pk[k]) if b > a else None
    return out


def outcome_row(log, crit: Criteria, onsets, u_limits, dt_s: float, fdi=None,
                z_ref: float = 0.0, truncated: bool = False) -> dict:
    """The outcome columns of a flight's database row (see the module docstring). ``fdi``:
    the FDI record of a flight flown with the FDI (``fly_fdi(...).flown()``): the degraded-mode
    rules apply and the FDI's columns (:func:`fdi_columns`) are added; ``truncated``: the
    flight ended before its duration without being stopped as lost."""
    t, att, abs_e, e, u = _arrays(log)
    deg = None if fdi is None else _degraded(fdi, z_ref, truncated=truncated)
    with np.errstate(invalid="ignore", over="ignore"):
        status, reason, i_loss = _judge(t, att, abs_e, u, crit, onsets, deg)
        n = len(t) if i_loss is None else i_loss + 1
        t, e, u, abs_e = t[:n], e[:, :n], u[:, :n], abs_e[:, :n]
        e2 = e * e
        on = sorted(float(o) for o in onsets)
        # t is increasing: windows are index ranges
        i_skip = int(np.searchsorted(t, crit.skip_s - EPS, side="left"))
        i_first = int(np.searchsorted(t, on[0] - EPS, side="left")) if on else n
        row = dict(status=status, reason=reason,
                   t_loss_s=None if i_loss is None else float(t[i_loss]),
                   steps=n, flown_s=n * dt_s)
        row.update(_window(e2, abs_e, i_skip, max(i_skip, i_first), "pre"))
        row.update(_window(e2, abs_e, i_first, n, "post"))
        row["peak_error_rad"] = _v(abs_e[:, i_skip:].max()) if n > i_skip else None
        # effort after skip_s
        us = u[:, i_skip:]
        if us.shape[1] >= 2:
            dur = float(t[-1] - t[i_skip])
            row["tv_per_s"] = _v(np.abs(np.diff(us, axis=1)).sum() / dur)
            row["rms_dev"] = _v(us.std(axis=1).mean())
            lo, hi = u_limits
            tol = 1e-6 * (hi - lo)
            row["sat_frac"] = _v(((us <= lo + tol) | (us >= hi - tol)).any(0).mean())
        else:
            row["tv_per_s"] = row["rms_dev"] = row["sat_frac"] = None
    if fdi is not None:
        row.update(fdi_columns(fdi, n, onsets, z_ref, dt_s))
    row["error"] = None
    return row


FDI_COLUMNS = ("detections", "false_alarms", "detect_delay_s", "isolated_motor",
               "isolation_ok", "relaxed_s", "altitude_lost_m", "spin_max_rad_s")


def fdi_columns(f, n: int, onsets, z_ref: float, dt_s: float) -> dict:
    """The FDI's columns over the first ``n`` steps (the flight as judged) of FDI record ``f``:

    * ``detections``: detection events; ``false_alarms``: those at a step with no fault in
      force (before the first onset, or in an intermittent fault's off interval);
    * ``detect_delay_s``: first detection at or after the first onset, with a fault in force,
      minus that onset (None: never detected); ``isolated_motor``: the motor it declared;
      ``isolation_ok``: 1 if that motor was faulty then, 0 if not, None if never detected;
    * ``relaxed_s``: time in the relaxed hover; ``altitude_lost_m``: the height at the first
      onset minus the lowest height after it; ``spin_max_rad_s``: the largest |body rate|
      the gyro reported (after the first onset)."""
    t = np.asarray(f.t[:n], dtype=float)
    loss = np.asarray(f.losses[:n], dtype=float)
    on = sorted(float(o) for o in onsets)
    det = false = 0
    delay = motor = ok = None
    for te, ev, _onset, _l in f.events:
        if ev <= 0 or not len(t) or te > t[-1] + EPS:
            continue
        det += 1
        k = min(int(round(te / dt_s)), len(t) - 1)
        faulty = loss[k] > 0
        if not faulty.any():
            false += 1
        elif delay is None and on and te >= on[0] - EPS:
            delay, motor, ok = te - on[0], int(ev), int(bool(faulty[int(ev) - 1]))
    i0 = int(np.searchsorted(t, on[0] - EPS)) if on else len(t)
    z = np.asarray(f.altitude[:n], dtype=float)
    r = np.abs(np.asarray(f.rates[:n], dtype=float))
    lost_z = _v(z[i0] - z[i0:].min()) if i0 < len(t) else None
    return dict(detections=det, false_alarms=false, detect_delay_s=delay,
                isolated_motor=motor, isolation_ok=ok,
                relaxed_s=float((np.asarray(f.mode[:n]) == RELAXED_HOVER).sum() * dt_s),
                altitude_lost_m=lost_z,
                spin_max_rad_s=_v(np.sqrt((r[i0:] ** 2).sum(1)).max()) if i0 < len(t)
                else None)
