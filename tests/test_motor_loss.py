"""The motor-loss summary's verdict (analysis/motor_loss.py) is the campaigns' degraded-mode
verdict (analysis/outcome.py) over the last 2 s, with the hard rules at every step: a flight
that looks fine at its end but broke one earlier is lost, and says where and why."""
import math
from types import SimpleNamespace

import numpy as np

from quadftc_sitl.analysis.motor_loss import format_rows, judge_motor_loss

DT, ONSET, END, Z_REF = 0.001, 2.0, 8.0, 10.0


def flight(mode_after=2, **change):
    """A complete loss at hover: the supervisor in ``mode_after`` from 25 ms after the onset,
    everything else level, at the reference, still. ``change``: name -> (t0, t1, value)."""
    n = int(round(END / DT))
    t = np.arange(n) * DT
    f = SimpleNamespace(t=t, altitude=np.full(n, Z_REF), attitude=np.zeros((n, 3)),
                        rates=np.zeros((n, 3)), declared=np.zeros(n, int),
                        mode=np.zeros(n, int), error=np.zeros((n, 3)),
                        motors=np.full((n, 4), 0.5))
    after = t >= ONSET + 0.025
    f.declared[after] = 1
    f.mode[after] = mode_after
    for name, (t0, t1, value) in change.items():
        arr = getattr(f, name)
        arr[(t >= t0) & (t < t1)] = value
    return f


def test_a_steady_relaxed_hover_is_kept():
    row = judge_motor_loss(flight(), ONSET, Z_REF)
    assert row["kept"] and row["lost_because"] is None and row["t_loss_s"] is None
    assert row["detect_s"] == 0.025 and row["isolated"] == 1 and row["finite"]


def test_a_gyro_at_its_range_mid_flight_is_lost_though_the_end_looks_fine():
    spike = math.radians(2000.0)
    row = judge_motor_loss(flight(rates=(4.0, 4.1, (0.0, 0.0, spike))), ONSET, Z_REF)
    assert not row["kept"] and row["lost_because"].startswith("spin rate")
    assert row["t_loss_s"] == 4.0
    # what the last 2 s show is unchanged: the verdict is not theirs alone
    assert row["tilt_max_last2s_deg"] == 0.0 and row["spin_end_rad_s"] == 0.0


def test_the_thrust_axis_past_horizontal_once_is_lost():
    row = judge_motor_loss(flight(attitude=(3.0, 3.2, (1.7, 0.0, 0.0))), ONSET, Z_REF)
    assert not row["kept"] and "thrust axis" in row["lost_because"] and row["t_loss_s"] == 3.0


def test_the_last_two_seconds_tilt_and_altitude_are_judged_in_the_relaxed_hover():
    tilted = judge_motor_loss(flight(attitude=(7.0, 8.0, (0.6, 0.0, 0.0))), ONSET, Z_REF)
    assert not tilted["kept"] and "thrust axis" in tilted["lost_because"]
    assert tilted["t_loss_s"] == 7.0 and tilted["tilt_max_last2s_deg"] > 30
    low = judge_motor_loss(flight(altitude=(5.0, 8.0, Z_REF - 1.5)), ONSET, Z_REF)
    assert not low["kept"] and low["lost_because"].startswith("altitude")
    assert low["t_loss_s"] == 6.0   # the window's first step: 2 s before the end
    # before the window, in the relaxed hover, the same tilt and altitude are not judged
    early = judge_motor_loss(flight(attitude=(3.0, 4.0, (0.6, 0.0, 0.0)),
                                    altitude=(3.0, 4.0, Z_REF - 1.5)), ONSET, Z_REF)
    assert early["kept"]


def test_full_attitude_flight_is_judged_on_its_attitude_error():
    """A partial loss the supervisor reallocates (mode 1, yaw kept): the attitude error over
    the last 2 s counts, as in a campaign (the old summary looked at the tilt only)."""
    ok = judge_motor_loss(flight(mode_after=1), ONSET, Z_REF)
    assert ok["kept"]
    bad = judge_motor_loss(flight(mode_after=1, error=(7.5, 8.0, (0.0, 0.0, 0.3))), ONSET,
                           Z_REF)
    assert not bad["kept"] and bad["lost_because"].startswith("attitude error")
    assert bad["tilt_max_last2s_deg"] == 0.0


def test_a_flight_cut_short_or_not_finite_is_lost_and_the_table_says_why():
    short = judge_motor_loss(flight(), ONSET, Z_REF, complete=False)
    assert not short["kept"] and "could not go on" in short["lost_because"]
    nan = judge_motor_loss(flight(altitude=(5.0, 5.001, np.nan)), ONSET, Z_REF)
    assert not nan["kept"] and nan["lost_because"].startswith("non-finite")
    assert nan["t_loss_s"] == 5.0 and not nan["finite"]
    rows = {"nn_anftsmc": {**nan, "motor": 1, "mode_end": "relaxed hover"}}
    assert "no (non-finite state, t = 5 s)" in format_rows(rows)
