"""One flight's outcome and figures, from its :class:`~quadftc_sitl.core.sim.FlightLog` alone.

A flight is **lost** at the first step where any of these holds (the campaign file's
``[criteria]``):

* ``non-finite``: the attitude, the error or a motor command is NaN or infinite;
* ``tilt``: |roll| or |pitch| exceeds ``tilt_rad`` (at any time, including the start);
* ``attitude error``: |error| on some axis exceeds ``attitude_error_rad`` at a time that is
  judged: from ``skip_s`` on (the reaching transient from the start is not judged), and not
  within ``recovery_s`` after a fault change (a fault switching on, or off, or changing).

Otherwise it **kept control**. Being lost is final: the row describes the flight up to and
including the step of loss (``t_loss_s``) and no further, so a flight core that stops computing a
flight at that step (early stop) gives exactly the same row as one that flies to the end; kept
flights are never cut. Everything is vectorised numpy over the whole log.

Figures per row, over the flight as judged (cut at the loss):
windows ``pre`` (``skip_s`` to the first fault change) and ``post`` (first fault change to the
end): RMSE and peak |error| per axis; effort after ``skip_s``: total variation of the motor
commands per second (sum of the four), RMS deviation of the commands from their mean (mean of
the four), fraction of samples with some motor at a limit.
"""
from __future__ import annotations

import math

import numpy as np

from ..analysis.metrics import AXES, effort
from .spec import Criteria

EPS = 1e-9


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


def judge(log, crit: Criteria, onsets) -> tuple[str, str | None, int | None]:
    """("ok" | "lost", reason, index of the step of loss)."""
    t = np.asarray(log.t, dtype=float)
    att = np.asarray(log.attitude, dtype=float)
    e = np.asarray(log.error, dtype=float)
    u = np.asarray(log.motors, dtype=float)
    with np.errstate(invalid="ignore"):
        bad_num = ~(np.isfinite(att).all(1) & np.isfinite(e).all(1) & np.isfinite(u).all(1))
        tilt = np.abs(att[:, :2]).max(1) > crit.tilt_rad
        judged = (t >= crit.skip_s - EPS) & ~in_recovery(t, onsets, crit.recovery_s)
        over = np.abs(e) > crit.attitude_error_rad
        err = judged & over.any(1)
    cands = []
    i = _first(bad_num)
    if i is not None:
        cands.append((i, 0, "non-finite state"))
    i = _first(tilt)
    if i is not None:
        ax = AXES[int(np.argmax(np.abs(att[i, :2])))]
        cands.append((i, 1, f"tilt: |{ax}| > {crit.tilt_rad:g} rad"))
    i = _first(err)
    if i is not None:
        ax = AXES[int(np.argmax(over[i]))]
        cands.append((i, 2, f"attitude error: |e {ax}| > {crit.attitude_error_rad:g} rad"))
    if not cands:
        return "ok", None, None
    i, _, why = min(cands)
    return "lost", why, i


def _v(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _window(e: np.ndarray, m: np.ndarray, name: str) -> dict:
    out = {}
    sel = e[m]
    for k, ax in enumerate(AXES):
        if len(sel):
            col = sel[:, k]
            out[f"rmse_{name}_{ax}_rad"] = _v(np.sqrt(np.mean(col * col)))
            out[f"peak_{name}_{ax}_rad"] = _v(np.max(np.abs(col)))
        else:
            out[f"rmse_{name}_{ax}_rad"] = out[f"peak_{name}_{ax}_rad"] = None
    return out


def outcome_row(log, crit: Criteria, onsets, u_limits, dt_s: float) -> dict:
    """The outcome columns of a flight's database row (see the module docstring)."""
    status, reason, i_loss = judge(log, crit, onsets)
    n = len(log.t) if i_loss is None else i_loss + 1
    t = np.asarray(log.t[:n], dtype=float)
    e = np.asarray(log.error[:n], dtype=float)
    u = np.asarray(log.motors[:n], dtype=float)
    on = sorted(float(o) for o in onsets)
    first = on[0] if on else math.inf
    after_skip = t >= crit.skip_s - EPS
    row = dict(status=status, reason=reason,
               t_loss_s=None if i_loss is None else float(t[i_loss]),
               steps=n, flown_s=n * dt_s)
    with np.errstate(invalid="ignore", over="ignore"):
        row.update(_window(e, after_skip & (t < first - EPS), "pre"))
        row.update(_window(e, t >= first - EPS, "post"))
        judged_e = np.abs(e[after_skip])
        row["peak_error_rad"] = _v(np.max(judged_e)) if judged_e.size else None
        ef = effort(t[after_skip], u[after_skip], *u_limits)
    row["tv_per_s"] = _v(ef["tv_per_s_total"])
    row["rms_dev"] = _v(np.mean(ef["rms_dev"]))
    row["sat_frac"] = None if ef["sat_frac"] is None else _v(ef["sat_frac"])
    row["error"] = None
    return row
