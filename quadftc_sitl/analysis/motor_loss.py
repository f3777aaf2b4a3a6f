"""A motor-loss flight judged: detection, isolation, altitude lost, spin, kept (issue 18).

The summary of such a flight from its arrays, however it was flown: in process (``fly_fdi``,
tools/spin_campaign.py) and over MAVLink from the recorded rows (``logrow.FDI_FIELDS``,
``FlightLog.extra["fdi"]``: ``quadftc report``, tools/fdi_mavlink.py).

Kept is ``analysis/outcome.py``'s verdict (the campaigns' degraded-mode rules) with
:func:`summary_criteria`: judged over the last ``window_s`` of the flight, the thrust axis
within 30 deg of vertical and the altitude within 1 m of the reference while the supervisor
flies the relaxed hover, the attitude within 0.2 rad on every axis otherwise; at every step
(lost at the first that breaks one) no gyro axis at its 2000 deg/s range, |roll| and |pitch|
under 1 rad while the full attitude is flown, the thrust axis above horizontal, everything
finite, and the flight flown to its end (docs/results.md, "Motor loss"). The row's other
columns describe the flight (the tilt and altitude error over the last ``window_s``, the spin
at the end) whatever the verdict.
"""
from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from .outcome import Criteria, judge

MODES = {0: "nominal", 1: "reallocated", 2: "relaxed hover", 3: "de-spin"}


def summary_criteria(end_s: float, window_s: float = 2.0) -> Criteria:
    """The summary's criteria in ``analysis/outcome.py``'s terms (see this module): judged from
    ``end_s - window_s`` on, no recovery windows, the hard rules at every step."""
    return Criteria(skip_s=end_s - window_s, recovery_s=0.0, attitude_error_rad=0.2,
                    tilt_rad=1.0, degraded_tilt_rad=math.radians(30.0), altitude_band_m=1.0,
                    gyro_range_rad_s=math.radians(2000.0))


def judge_motor_loss(flight, onset: float, z_ref: float, complete: bool = True,
                     onsets=None, window_s: float = 2.0) -> dict:
    """``flight``: an FDI flight's arrays (``fdi_flight.FdiFlight`` cut to its steps, or
    :func:`judge_log`'s view of a recording): ``t`` (n,) s, ``altitude`` (n,) m, ``attitude``
    (n, 3) roll/pitch/yaw rad, ``rates`` (n, 3) body rad/s, ``declared`` (n,) the FDI's failed
    motor (0: none), ``mode`` (n,) the supervisor's, ``error`` (n, 3) the flight controller's
    attitude error, ``motors`` (n, 4). ``complete``: the flight ran its whole length (not cut
    short by a non-finite state). ``onsets``: the fault changes (default: ``onset``)."""
    t = np.asarray(flight.t, dtype=float)
    alt = np.asarray(flight.altitude, dtype=float)
    att = np.asarray(flight.attitude, dtype=float)
    declared = np.asarray(flight.declared)
    i0 = min(int(np.searchsorted(t, onset - 1e-9)), len(t) - 1)
    end = t[-1] + (t[1] - t[0] if len(t) > 1 else 0.0)   # the flight's end: its last step's
    last = t >= end - window_s - 1e-9
    tilt = np.degrees(np.arccos(np.clip(np.cos(att[:, 0]) * np.cos(att[:, 1]), -1, 1)))
    spin = np.linalg.norm(np.asarray(flight.rates, dtype=float), axis=1)
    hit = np.flatnonzero(declared != 0)
    det = None if hit.size == 0 else int(hit[0])
    finite = bool(complete and np.isfinite(att).all() and np.isfinite(alt).all())
    row = dict(
        detect_s=None if det is None else round(float(t[det] - onset), 4),
        isolated=None if det is None else int(declared[det]),
        altitude_lost_m=round(float(alt[i0] - alt[i0:].min()), 3),
        tilt_max_last2s_deg=round(float(tilt[last].max()), 1) if last.any() else None,
        alt_err_max_last2s_m=round(float(np.abs(alt[last] - z_ref).max()), 3)
        if last.any() else None,
        spin_end_rad_s=round(float(spin[-1]), 1),
        finite=finite)
    with np.errstate(invalid="ignore"):
        status, why, i = judge(flight, summary_criteria(end, window_s),
                               [onset] if onsets is None else list(onsets), fdi=flight,
                               z_ref=z_ref, truncated=not complete)
    row["kept"] = status == "ok"
    row["lost_because"] = why
    row["t_loss_s"] = None if i is None else round(float(t[i]), 4)
    return row


def failed_motor(losses, onset: float, t) -> int:
    """The motor whose loss rose at ``onset`` (0: none), from the (n, 4) losses in force."""
    i = min(int(np.searchsorted(t, onset - 1e-9)), len(t) - 1)
    before = losses[i - 1] if i > 0 else np.zeros(losses.shape[1])
    rise = np.asarray(losses[i]) - before
    return int(np.argmax(rise)) + 1 if rise.max() > 0 else 0


def judge_log(log, z_ref: float, complete: bool = True) -> dict | None:
    """A recorded flight with the FDI (``FlightLog.extra["fdi"]``) judged at its first fault
    onset; None without FDI fields or without a fault. ``complete``: it was flown to the end
    of its scenario."""
    f = log.extra.get("fdi")
    if f is None or not log.fault_times:
        return None
    onset = float(log.fault_times[0])
    flight = SimpleNamespace(t=log.t, altitude=f["altitude_m"], attitude=log.attitude,
                             rates=f["body_rates"], declared=f["fdi_motor"], mode=f["fdi_mode"],
                             error=log.error, motors=log.motors)
    row = judge_motor_loss(flight, onset, z_ref, complete=complete, onsets=log.fault_times)
    row.update(onset_s=onset, motor=failed_motor(log.losses, onset, log.t),
               mode_end=MODES.get(int(f["fdi_mode"][-1]), str(f["fdi_mode"][-1])),
               estimate_end=[round(float(x), 2) for x in f["fdi_estimate"][-1]])
    return row


def format_rows(rows: dict) -> str:
    """label -> :func:`judge_log` row, as a table."""
    head = ("law", "motor", "detected", "delay", "altitude lost", "spin at end", "mode at end",
            "kept")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, r in rows.items():
        d = "-" if r["detect_s"] is None else f"{r['detect_s'] * 1e3:.0f} ms"
        lines.append("| " + " | ".join((
            label, str(r["motor"]), str(r["isolated"] or "-"), d,
            f"{r['altitude_lost_m']:.2f} m", f"{r['spin_end_rad_s']:.1f} rad/s", r["mode_end"],
            "yes" if r["kept"] else f"no ({r['lost_because']}, t = {r['t_loss_s']:g} s)"))
            + " |")
    return "\n".join(lines)


def fdi_figure(logs: dict, out_path, name: str = "") -> str | None:
    """Spin rate, altitude, the FDI's estimates and the supervisor's mode of the logs that
    carry the FDI fields (dashed: the fault's onset; dotted: the detection). None if none do."""
    logs = {k: v for k, v in logs.items() if v.extra.get("fdi") is not None}
    if not logs:
        return None
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from .compare import save_figure, title
    n = len(logs)
    fig, axs = plt.subplots(4, n, figsize=(5.5 * n + 1, 9), sharex=True, squeeze=False)
    for j, (label, lg) in enumerate(logs.items()):
        f = lg.extra["fdi"]
        spin = np.linalg.norm(f["body_rates"], axis=1)
        ax = axs[:, j]
        ax[0].plot(lg.t, spin, lw=1, label="|ω|")
        ax[0].plot(lg.t, f["body_rates"][:, 2], lw=0.8, label="yaw rate r")
        ax[0].set_ylabel("rad/s")
        ax[1].plot(lg.t, f["altitude_m"], lw=1)
        ax[1].set_ylabel("altitude (m)")
        for i in range(f["fdi_estimate"].shape[1]):
            ax[2].plot(lg.t, f["fdi_estimate"][:, i], lw=0.8, label=f"motor {i + 1}")
        ax[2].axhline(0.25, color="0.5", lw=0.6, ls="--")
        ax[2].set_ylim(-0.2, 1.4)
        ax[2].set_ylabel("loss estimate")
        ax[3].step(lg.t, f["fdi_mode"], where="post", lw=1, label="mode")
        ax[3].step(lg.t, f["fdi_motor"], where="post", lw=1, label="motor declared")
        ax[3].set_yticks([0, 1, 2, 3, 4])
        ax[3].set_ylabel("0 nominal, 1 realloc.,\n2 relaxed hover")
        ax[3].set_xlabel("t (s)")
        hit = np.flatnonzero(f["fdi_motor"] != 0)
        for a in ax:
            for o in lg.fault_times:
                a.axvline(o, color="0.3", ls="--", lw=0.8)
            if hit.size:
                a.axvline(lg.t[hit[0]], color="r", ls=":", lw=0.8)
            a.grid(alpha=0.3)
        ax[0].set_title(title(label), fontsize=10)
        ax[0].legend(fontsize=8, loc="upper left")
        ax[2].legend(fontsize=8, loc="upper left", ncol=2)
        ax[3].legend(fontsize=8, loc="upper left")
    fig.suptitle(f"{name}: motor FDI and supervisor (dashed: fault onset, dotted: detection)")
    return save_figure(fig, out_path)
