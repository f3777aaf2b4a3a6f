"""Campaigns with the motor FDI and the degraded-mode supervisor (issue 18): the spec keys
(``fdi``, ``gyro_noise_rad_s``, ``[presets]``, the random reference), the degraded-mode rules
of analysis/outcome.py, the FDI's columns, and a short campaign on the PX4 prototype's vehicle
flown end to end through ``fly_fdi``."""
import math

import numpy as np
import pytest

from quadftc_sitl.analysis.fdi_flight import FdiFlight, fly_fdi
from quadftc_sitl.analysis.outcome import Criteria, EarlyStop, fdi_columns, judge, outcome_row
from quadftc_sitl.campaign.cli import preset_of
from quadftc_sitl.campaign.engines import InlineEngine, fly_one, noise_seed
from quadftc_sitl.campaign.report import report
from quadftc_sitl.campaign.runner import run_campaign
from quadftc_sitl.campaign.spec import (flight_scenario, load_campaign, params_from_row,
                                        sample_case)
from quadftc_sitl.campaign.store import NAMES, Store
from quadftc_sitl.config import ConfigError

# px4_sih_spin at hover; 1 case: motor 2 switched off at 1.0-1.1 s; 4.5 s flights (the
# relaxed hover settles within 3 s: its entry swings the thrust axis for about a second and
# costs 1-2 m of height, regained by 3 s after the onset)
SPIN = """
name = "spin_tiny"
scenario = "{root}/scenarios/motor_loss_hover.toml"
laws = ["nn_anftsmc"]
preset = "paper"
fdi = ["watch", "supervise"]
flights = 1
seed = 5
duration_s = 4.5
[sample]
faulty_motors = 1
motor_ids = [2]
onset_s = { uniform = [1.0, 1.1] }
severity = 1.0
[criteria]
skip_s = 0.5
recovery_s = 3.0
attitude_error_rad = 0.2
tilt_rad = 1.0
degraded_tilt_rad = 0.5
altitude_band_m = 1.0
"""


def write(tmp_path, root, text, name="c.toml"):
    p = tmp_path / name
    p.write_text(text.replace("{root}", root.as_posix()))
    return p


# ------------------------------------------------------------------------------ spec keys

def test_fdi_modes_multiply_the_flights_and_keep_the_old_ids(tmp_path, root):
    c = load_campaign(write(tmp_path, root, SPIN))
    assert c.fdi == ("watch", "supervise") and c.total == 2
    c2 = load_campaign(write(tmp_path, root, SPIN.replace('laws = ["nn_anftsmc"]',
                                                          'laws = ["nn_anftsmc", "smc"]')
                             .replace("flights = 1", "flights = 2"), "two.toml"))
    assert c2.total == 8
    assert [c2.variant(i) for i in (0, 1, 2, 3, 5)] == [
        (0, "nn_anftsmc", "watch"), (0, "nn_anftsmc", "supervise"), (0, "smc", "watch"),
        (0, "smc", "supervise"), (1, "nn_anftsmc", "supervise")]
    # without the key: off, and the ids are case x laws + law as before
    env = load_campaign(root / "campaigns" / "envelope.toml")
    assert env.fdi == ("off",) and env.total == 4000
    assert [env.flight(i) for i in (0, 5, 3999)] == [(0, "nn_anftsmc"), (1, "anftsmc"),
                                                     (999, "smc")]


@pytest.mark.parametrize("change,needle", [
    (('fdi = ["watch", "supervise"]', 'fdi = "on"'), "'fdi'"),
    (('fdi = ["watch", "supervise"]', 'fdi = ["watch", "watch"]'), "'fdi'"),
    (('preset = "paper"', 'preset = "paper"\ngyro_noise_rad_s = -1.0'), "'gyro_noise_rad_s'"),
    (("[sample]", '[presets]\nsmc = "tuned"\n[sample]'), "presets.smc"),   # not a law flown
    (("[sample]", '[presets]\nnn_anftsmc = "nope"\n[sample]'), "presets.nn_anftsmc"),
    (("altitude_band_m = 1.0", "altitude_band_m = 0.0"), "criteria.altitude_band_m"),
    (("severity = 1.0", "severity = 1.0\nreference_amplitude_rad = 2.0"),
     "sample.reference_amplitude_rad"),
])
def test_broken_fdi_keys_refused_by_file_and_key(tmp_path, root, change, needle):
    p = write(tmp_path, root, SPIN.replace(*change))
    with pytest.raises(ConfigError) as e:
        load_campaign(p)
    assert str(p) in str(e.value) and needle in str(e.value), str(e.value)


def test_per_law_presets(tmp_path, root):
    text = SPIN.replace('laws = ["nn_anftsmc"]', 'laws = ["nn_anftsmc", "smc"]').replace(
        "[sample]", '[presets]\nsmc = "tuned_sih"\n[sample]')
    c = load_campaign(write(tmp_path, root, text))
    assert c.preset_for("smc") == "tuned_sih" and c.preset_for("nn_anftsmc") == "paper"
    meta = {"preset": "paper", "presets": "smc=tuned_sih"}
    assert preset_of(meta, "smc") == "tuned_sih" and preset_of(meta, "nn_anftsmc") == "paper"


def test_random_reference_is_drawn_last_and_round_trips(tmp_path, root):
    plain = load_campaign(write(tmp_path, root, SPIN, "a.toml"))
    with_ref = load_campaign(write(tmp_path, root, SPIN.replace(
        "severity = 1.0", "severity = 1.0\nreference_amplitude_rad = { uniform = [0.1, 0.4] }\n"
        "reference_frequency_hz = { uniform = [0.05, 1.0] }"), "b.toml"))
    for j in range(3):
        a, b = sample_case(plain, j), sample_case(with_ref, j)   # cases past 'flights' too
        assert a.reference is None and b.reference is not None
        # every earlier draw is unchanged: old campaigns keep their cases
        assert a.onset_s == b.onset_s and a.initial_attitude_rad == b.initial_attitude_rad
        for amp, hz, ph in b.reference:
            assert 0.1 <= amp < 0.4 and 0.05 <= hz < 1.0 and 0 <= ph < 2 * math.pi
        for p in (a, b):
            q = params_from_row(p.row())
            assert q.reference == p.reference and q.events(4.5) == p.events(4.5)
        sc = flight_scenario(with_ref, b)
        assert sc.reference.roll.sines[0].amplitude_rad == b.reference[0][0]
        assert sc.reference.altitude_m == with_ref.base.reference.altitude_m


# -------------------------------------------------------------------- the degraded rules

def record(n=3000, dt=0.001, mode=0, yaw_err=0.0, alt=10.0, rates=(0.0, 0.0, 20.0)):
    """An FDI record of a vehicle spinning level at 10 m (what fly_fdi fills)."""
    t = np.arange(n) * dt
    att = np.zeros((n, 3))
    att[:, 2] = np.linspace(0, 40, n)              # yaw turning: the relaxed hover gives it up
    err = np.zeros((n, 3))
    err[:, 2] = yaw_err
    z = np.full(n, float(alt))
    return FdiFlight(t, z, att, np.tile(rates, (n, 1)), np.full((n, 4), 0.5), np.zeros((n, 4)),
                     np.zeros((n, 4)), np.zeros(n, dtype=np.int64), [],
                     np.full(n, mode, dtype=np.int64), n, err, n)


CRIT = Criteria(skip_s=0.5, recovery_s=1.0, attitude_error_rad=0.2, tilt_rad=1.0,
                degraded_tilt_rad=0.5, altitude_band_m=1.0)


def test_relaxed_hover_is_judged_by_thrust_axis_altitude_and_spin():
    f = record(mode=2, yaw_err=3.0)
    # yaw error 3 rad: lost under the attitude rules, kept in the relaxed hover
    assert judge(f, CRIT, [])[0] == "lost"
    assert judge(f, CRIT, [], fdi=f, z_ref=10.0) == ("ok", None, None)
    nominal = record(mode=0, yaw_err=3.0)
    assert judge(nominal, CRIT, [], fdi=nominal, z_ref=10.0)[0] == "lost"
    # thrust axis 0.6 rad from vertical (roll 0.6): past the degraded bound
    tilted = record(mode=2)
    tilted.attitude[1500:, 0] = 0.6
    assert judge(tilted, CRIT, [], fdi=tilted, z_ref=10.0) == (
        "lost", "thrust axis: tilt > 0.5 rad (relaxed hover)", 1500)
    # ... not judged within recovery_s of a fault change, except past degraded_tilt_max_rad
    assert judge(tilted, CRIT, [1.2], fdi=tilted, z_ref=10.0)[2] == 2200
    tilted.attitude[1700:, 0] = 1.2              # past tilt_rad: that bound is full attitude's
    assert judge(tilted, CRIT, [1.2], fdi=tilted, z_ref=10.0)[2] == 2200
    tilted.attitude[1800:, 0] = 1.6              # past horizontal
    assert judge(tilted, CRIT, [1.2], fdi=tilted, z_ref=10.0)[:2:] == (
        "lost", "thrust axis: tilt > 1.5708 rad (relaxed hover)")
    # altitude 1.5 m low: lost at the first judged step
    low = record(mode=2, alt=8.5)
    assert judge(low, CRIT, [], fdi=low, z_ref=10.0) == (
        "lost", "altitude: |error| > 1 m (relaxed hover)", 500)
    # a gyro axis at its full scale (clipped), in any mode
    for m in (0, 2):
        spin = record(mode=m, rates=(0.0, 0.0, CRIT.gyro_range_rad_s))
        assert judge(spin, CRIT, [], fdi=spin, z_ref=10.0)[:2] == (
            "lost", f"spin rate: a gyro axis at its {CRIT.gyro_range_rad_s:g} rad/s range")
    # a flight that could not go on is lost at its last step
    assert judge(f, CRIT, [], fdi=f, z_ref=10.0, truncated=True)[::2] == ("lost", 2999)
    # NaN in the altitude
    nan = record(mode=2)
    nan.altitude[700] = np.nan
    assert judge(nan, CRIT, [], fdi=nan, z_ref=10.0)[::2] == ("lost", 700)


def test_early_stop_finds_the_whole_flight_s_step_of_loss():
    low = record(mode=2)
    low.altitude[1234:] = 8.0
    stop = EarlyStop(CRIT, [], z_ref=10.0)
    got = [stop(low, k, k + 500) for k in range(0, 3000, 500)]
    assert got == [None, None, 1234, 1500, 2000, 2500]
    assert judge(low, CRIT, [], fdi=low, z_ref=10.0)[2] == 1234


def test_fdi_columns_false_alarms_delay_isolation():
    f = record(mode=0)
    f.losses[1000:2000, 2] = 0.7                    # motor 3, 1.0-2.0 s
    f.altitude[1000:2000] = np.linspace(10.0, 9.0, 1000)     # down 1 m, then back up half
    f.altitude[2000:] = 9.5
    f.events = [(0.3, 1, 0.3, 0.2),                 # before any fault: false
                (1.03, 3, 1.0, 0.7),                # the fault, right motor, 30 ms
                (1.5, -3, 0, 0),
                (1.6, 4, 1.6, 0.6),                 # fault in force, wrong motor: not false
                (2.4, 2, 2.4, 0.5)]                 # after it cleared: false
    c = fdi_columns(f, 3000, [1.0, 2.0], 10.0, 0.001)
    assert c["detections"] == 4 and c["false_alarms"] == 2
    assert c["detect_delay_s"] == pytest.approx(0.03) and c["isolated_motor"] == 3
    assert c["isolation_ok"] == 1
    assert c["altitude_lost_m"] == pytest.approx(1.0, abs=1e-3)
    f.events[1] = (1.03, 1, 1.0, 0.7)
    assert fdi_columns(f, 3000, [1.0, 2.0], 10.0, 0.001)["isolation_ok"] == 0
    # cut before the detection (the flight judged to an earlier loss): never detected
    cut = fdi_columns(f, 1020, [1.0, 2.0], 10.0, 0.001)
    assert cut["detect_delay_s"] is None and cut["isolation_ok"] is None


# --------------------------------------------------------------- a campaign, end to end

@pytest.fixture(scope="module")
def spin_db(tmp_path_factory, root):
    d = tmp_path_factory.mktemp("spin")
    c = load_campaign(write(d, root, SPIN))
    db = d / "spin.db"
    run_campaign(c, db, InlineEngine(), progress=False)
    return c, db


def test_motor_off_watch_loses_it_supervise_keeps_it(spin_db, capsys):
    c, db = spin_db
    rows = Store.open(db).rows()
    assert [(r["fdi"], r["status"]) for r in rows] == [("watch", "lost"), ("supervise", "ok")]
    for r in rows:
        # detected and isolated within 0.1 s of the onset, in both modes (the same noise)
        assert r["detections"] >= 1 and r["false_alarms"] == 0
        assert 0 < r["detect_delay_s"] < 0.1 and r["isolated_motor"] == 2
        assert r["isolation_ok"] == 1
        if r["fdi"] == "supervise":
            assert r["relaxed_s"] > 1.0 and r["altitude_lost_m"] < 2.0
            assert r["steps"] == c.steps
        else:
            assert r["relaxed_s"] == 0 and r["steps"] < c.steps   # stopped at its loss
    s = report(db, stream=None)
    sup = s["laws"]["nn_anftsmc/supervise"]
    assert (sup["kept"], s["laws"]["nn_anftsmc/watch"]["kept"]) == (1, 0)
    assert sup["fdi"]["detected"] == 1 and sup["fdi"]["isolation_ok"] == 1
    report(db)
    out = capsys.readouterr().out
    assert "NN-ANFTSMC +supervise" in out and "isolation correct 1/1" in out


@pytest.mark.slow
def test_a_stopped_fdi_flight_has_the_row_of_the_flight_flown_to_the_end(spin_db):
    c, db = spin_db
    row = Store.open(db).row(0)                      # watch: lost, stopped early
    assert row == {k: fly_one(c, 0).get(k) for k in NAMES}
    case, law, mode = c.variant(0)
    sc = flight_scenario(c, c.params(case))
    full = fly_fdi(sc, law, c.preset_for(law), gyro_noise_rad_s=c.gyro_noise_rad_s,
                   seed=noise_seed(c, case), supervise=mode == "supervise").flown()
    v = sc.vehicle
    whole = outcome_row(full, c.criteria, sc.faults.onsets(), (v.u_min, v.u_max), sc.dt_s,
                        fdi=full, z_ref=sc.reference.altitude_m, truncated=full.steps < c.steps)
    assert {k: row[k] for k in whole} == whole
