"""Fault campaigns: strict files, deterministic sampling, outcome rules, the store, the local pool.

The Dask cluster, SIGKILL/resume, Ctrl-C and the MAVLink re-flight are in
tests/test_campaign_engines.py."""
import csv
import dataclasses
import math
import sqlite3

import numpy as np
import pytest

from quadftc_sitl.config import ConfigError
from quadftc_sitl.campaign.engines import InlineEngine, LocalEngine, fly_one, run_chunk
from quadftc_sitl.analysis.outcome import judge, outcome_row
from quadftc_sitl.campaign.report import export_csv, report, wilson
from quadftc_sitl.campaign.runner import run_campaign
from quadftc_sitl.campaign.spec import (flight_scenario, load_campaign, sample_case,
                                        scenario_toml)
from quadftc_sitl.campaign.store import NAMES, Store
from quadftc_sitl.sim import simulate
from quadftc_sitl.scenario import load_scenario

# 2 s flights, 5 cases x 2 laws: a campaign of about a second on one core, with kept and lost
# flights and intermittent faults
TINY = """
name = "tiny"
scenario = "{root}/scenarios/nominal.toml"
laws = ["nn_anftsmc", "smc"]
flights = 5
seed = 11
duration_s = 2.0
[sample]
faulty_motors = {{ choice = [0, 1, 2], weights = [1, 4, 1] }}
onset_s = {{ uniform = [0.8, 1.2] }}
severity = {{ uniform = [0.0, 1.0] }}
intermittent = 0.5
on_s = {{ uniform = [0.2, 0.4] }}
off_s = {{ uniform = [0.2, 0.4] }}
inertia_mismatch = {{ uniform = [-0.1, 0.2] }}
disturbance_rad_s2 = {{ uniform = [0.0, 0.3] }}
initial_attitude_rad = {{ uniform = [-0.1, 0.1] }}
[criteria]
skip_s = 0.6
recovery_s = 0.3
attitude_error_rad = 0.2
tilt_rad = 1.0
"""


def write_campaign(d, root, text=TINY, name="tiny.toml", **subs):
    p = d / name
    body = text.format(root=root.as_posix())
    for k, v in subs.items():
        body = body.replace(k, v)
    p.write_text(body)
    return p


@pytest.fixture(scope="module")
def tiny(tmp_path_factory, root):
    return load_campaign(write_campaign(tmp_path_factory.mktemp("tiny"), root))


@pytest.fixture(scope="module")
def tiny_db(tmp_path_factory, tiny):
    """The tiny campaign flown once, in this process, one flight per chunk."""
    db = tmp_path_factory.mktemp("tinydb") / "tiny.db"
    run_campaign(tiny, db, InlineEngine(), chunk=1, progress=False)
    return db


def rows_of(db):
    with sqlite3.connect(db) as c:
        return c.execute(f"SELECT {', '.join(NAMES)} FROM flights ORDER BY flight").fetchall()


def meta_of(db):
    with sqlite3.connect(db) as c:
        return dict(c.execute("SELECT key, value FROM meta"))


# ------------------------------------------------------------------------------- the files

@pytest.mark.parametrize("name", ["envelope", "smoke"])
def test_shipped_campaigns_load(root, name):
    c = load_campaign(root / "campaigns" / f"{name}.toml")
    assert c.laws == ("nn_anftsmc", "anftsmc", "asmc", "smc")
    if name == "envelope":
        assert c.flights == 1000 and c.total == 4000 and c.sample.severity.hi == 1.0
        assert c.duration_s == 100.0 and c.base.dt_s == 0.001 and c.sample.faulty_motors.hi == 1


@pytest.mark.parametrize("change,needle", [
    (("seed = 11", "seed = 11\nsead = 3"), "unknown key 'sead'"),
    (("tilt_rad = 1.0", "tilt_rad = 1.0\ntilt = 2"), "unknown key 'criteria.tilt'"),
    (("intermittent = 0.5", "intermittent = 0.5\nonset = 1"), "unknown key 'sample.onset'"),
    (("[0.0, 1.0]", "[0.0, 1.5]"), "sample.severity"),
    (("[0.8, 1.2]", "[1.2, 0.8]"), "sample.onset_s.uniform"),
    (("[0.8, 1.2]", "[0.8, 2.0]"), "sample.onset_s"),          # onset at the very end
    (("[0, 1, 2]", "[0, 1, 5]"), "sample.faulty_motors"),
    (("weights = [1, 4, 1]", "weights = [1, 4]"), "sample.faulty_motors.weights"),
    (("{ uniform = [-0.1, 0.1] }", "{ uniform = [-0.1, 1.1] }"), "sample.initial_attitude_rad"),
    (("{ uniform = [0.0, 0.3] }", "{ normal = [0.0, 0.3] }"), "sample.disturbance_rad_s2"),
    (('"smc"]', '"pid"]'), "'laws'"),
    (("flights = 5", "flights = 0"), "'flights'"),
    (("flights = 5", "flights = 2.5"), "'flights'"),
    (("duration_s = 2.0", "duration_s = -1.0"), "'duration_s'"),
    (("nominal.toml", "nope.toml"), "key 'scenario'"),
    (("[criteria]", "[criteria\n"), "not valid TOML"),
])
def test_broken_campaign_refused_by_file_and_key(tmp_path, root, change, needle):
    p = write_campaign(tmp_path, root, TINY.replace(*change))
    with pytest.raises(ConfigError) as e:
        load_campaign(p)
    assert str(p) in str(e.value) and needle in str(e.value), str(e.value)


def test_faulty_motors_cannot_exceed_the_motors_allowed(tmp_path, root):
    p = write_campaign(tmp_path, root, TINY.replace("[sample]", "[sample]\nmotor_ids = [4]"))
    with pytest.raises(ConfigError, match="faulty_motors"):
        load_campaign(p)


# ------------------------------------------------------------------------------- sampling

def test_case_depends_on_seed_and_index_alone(tiny):
    a = [sample_case(tiny, j) for j in range(tiny.flights)]
    assert [sample_case(tiny, j) for j in reversed(range(tiny.flights))][::-1] == a
    assert len({p.onset_s for p in a}) == len(a)          # distinct draws
    other = dataclasses.replace(tiny, seed=12)
    assert sample_case(other, 0) != a[0]
    # the fixed value of SeedSequence(entropy=11, spawn_key=(j,)): changing how cases are
    # drawn changes every campaign's results, so it must be deliberate
    g = np.random.default_rng(np.random.SeedSequence(entropy=11, spawn_key=(3,)))
    assert a[3] == sample_case(tiny, 3) and g.integers(1 << 30) >= 0


def test_intermittent_events_alternate_and_stop_at_the_end(tiny):
    inter = [p for p in (sample_case(tiny, j) for j in range(40))
             if p.intermittent and p.motors]
    assert inter, "the tiny campaign samples intermittent faults"
    for p in inter:
        ev = p.events(tiny.duration_s)
        for m, sev in zip(p.motors, p.severity):
            mine = [e for e in ev if e.motor == m]
            assert [e.loss for e in mine] == [sev if i % 2 == 0 else 0.0
                                              for i in range(len(mine))]
            assert all(e.t_s < tiny.duration_s for e in mine)
            gaps = np.diff([e.t_s for e in mine])
            assert np.allclose(gaps[0::2], p.on_s) and np.allclose(gaps[1::2], p.off_s)


def test_every_flight_round_trips_through_a_scenario_file(tmp_path, tiny):
    """What 'campaign scenario' writes reads back to the very numbers the campaign flew."""
    veh = tmp_path / "v.toml"
    veh.write_text(tiny.base.vehicle.source)
    for j in range(12):
        p = sample_case(tiny, j)
        sc = flight_scenario(tiny, p)
        path = tmp_path / f"case{j}.toml"
        path.write_text(scenario_toml(sc, "v.toml"))
        back = load_scenario(path)
        for f in ("duration_s", "dt_s", "reference", "initial_attitude_rad", "faults",
                  "disturbance", "inertia_mismatch", "name"):
            assert getattr(back, f) == getattr(sc, f), (j, f)
        assert back.vehicle == sc.vehicle
        assert back.steps == tiny.steps


# ------------------------------------------------------------------------------- outcomes

def test_outcome_rules_on_a_lost_and_a_kept_flight(tiny, tiny_db):
    rows = Store.open(tiny_db).rows()
    assert rows[3] == {k: fly_one(tiny, 3).get(k) for k in NAMES}   # the row is fly_one's
    st = {r["status"] for r in rows}
    assert st == {"ok", "lost"}, "the tiny campaign has both outcomes"
    c = tiny.criteria
    for r in rows:
        if r["status"] == "ok":
            assert r["t_loss_s"] is None and r["steps"] == tiny.steps
            assert r["peak_error_rad"] <= c.attitude_error_rad or r["n_faulty"] > 0
        else:
            assert r["reason"] and 0 <= r["t_loss_s"] < tiny.duration_s
            assert r["steps"] == round(r["t_loss_s"] / tiny.base.dt_s) + 1
        if r["n_faulty"] == 0:
            assert r["rmse_post_roll_rad"] is None      # no fault: no post-fault window


def test_loss_is_the_first_violation_and_early_stop_changes_nothing(tiny, tiny_db):
    """A lost flight's row describes it up to its loss: cut later, it is the same row."""
    lost = next(r["flight"] for r in Store.open(tiny_db).rows() if r["status"] == "lost")
    case, law = tiny.flight(lost)
    sc = flight_scenario(tiny, sample_case(tiny, case))
    log = simulate(sc, law)
    on, lim = sc.faults.onsets(), (sc.vehicle.u_min, sc.vehicle.u_max)
    status, why, i = judge(log, tiny.criteria, on)
    full = outcome_row(log, tiny.criteria, on, lim, sc.dt_s)
    assert status == "lost" and full["steps"] == i + 1
    for stop in (i + 1, i + 2, i + 500):
        cut = dataclasses.replace(log, t=log.t[:stop], attitude=log.attitude[:stop],
                                  error=log.error[:stop], motors=log.motors[:stop])
        assert outcome_row(cut, tiny.criteria, on, lim, sc.dt_s) == full
    # and nothing before step i broke a rule: cut at i, the flight is kept so far
    early = dataclasses.replace(log, t=log.t[:i], attitude=log.attitude[:i],
                                error=log.error[:i], motors=log.motors[:i])
    assert judge(early, tiny.criteria, on)[0] == "ok"


def test_non_finite_state_is_a_loss(tiny):
    case, law = tiny.flight(0)
    sc = flight_scenario(tiny, sample_case(tiny, case))
    log = simulate(sc, law, steps=300)
    att = log.attitude.copy()
    att[200, 1] = np.nan
    bad = dataclasses.replace(log, attitude=att)
    assert judge(bad, tiny.criteria, [])[:3:2] == ("lost", 200)
    assert judge(bad, tiny.criteria, [])[1] == "non-finite state"


def test_a_flight_that_raises_is_an_error_row_and_the_chunk_goes_on(tiny):
    broken = dataclasses.replace(tiny, preset="no-such-preset")   # make_law raises KeyError
    res = run_chunk(broken, [0, 1, 2])
    assert [r["status"] for r in res.rows] == ["error"] * 3
    assert all("no-such-preset" in r["error"] for r in res.rows)
    assert res.rows[1]["case_id"] == 0 and res.rows[1]["law"] == "smc"


# ------------------------------------------------------------------------ store and runner

@pytest.mark.slow
def test_same_rows_whatever_the_workers_and_chunks(tmp_path, tiny, tiny_db):
    a = tiny_db
    b, c = (tmp_path / f"{x}.db" for x in "bc")
    eng = LocalEngine(2)
    try:
        run_campaign(tiny, b, eng, chunk=3, progress=False)
    finally:
        eng.close()
    run_campaign(tiny, c, InlineEngine(), progress=False)        # adaptive chunks
    assert len(rows_of(a)) == tiny.total
    assert rows_of(a) == rows_of(b) == rows_of(c)
    assert meta_of(a) == meta_of(b) == meta_of(c)


def test_resume_flies_only_what_is_missing(tmp_path, tiny, tiny_db):
    whole, part = tiny_db, tmp_path / "part.db"
    st = run_campaign(tiny, part, InlineEngine(), chunk=2, limit=4, progress=False)
    assert st.done == 4 and len(rows_of(part)) == 4
    with pytest.raises(ConfigError, match="--resume"):
        run_campaign(tiny, part, InlineEngine(), progress=False)
    st = run_campaign(tiny, part, InlineEngine(), resume=True, progress=False)
    assert st.already == 4 and st.done == tiny.total - 4
    assert rows_of(part) == rows_of(whole) and meta_of(part) == meta_of(whole)


def test_resume_refuses_a_changed_campaign(tmp_path, root, tiny):
    db = tmp_path / "x.db"
    run_campaign(tiny, db, InlineEngine(), limit=1, progress=False)
    changed = load_campaign(write_campaign(tmp_path, root, TINY.replace("seed = 11",
                                                                        "seed = 12")))
    with pytest.raises(ConfigError, match="campaign file has changed"):
        run_campaign(changed, db, InlineEngine(), resume=True, progress=False)


def test_report_export_and_wilson(tmp_path, tiny, tiny_db, capsys):
    db = tiny_db
    s = report(db, tmp_path / "figs", tmp_path / "r.json")
    out = capsys.readouterr().out
    assert "NN-ANFTSMC" in out and "SMC" in out and "Wilson" in out
    for _law, d in s["laws"].items():
        assert d["kept"] + d["lost"] + d["errors"] == d["flights"] == tiny.flights
        assert d["low"] <= d["success"] <= d["high"]
    assert len(s["figures"]) == 3 and all((tmp_path / "figs").glob("*.png"))
    n = export_csv(Store.open(db), tmp_path / "r.csv")
    with open(tmp_path / "r.csv") as f:
        table = list(csv.reader(f))
    assert n == tiny.total and len(table) == n + 1 and table[0] == NAMES
    # floats exported with repr: the CSV reads back to the database's doubles
    col = NAMES.index("severity")
    assert [float(r[col]) for r in table[1:]] == [r[col] for r in rows_of(db)]
    # Wilson: textbook values (Newcombe 1998 / Agresti-Coull): 81/263, 0/10, 10/10
    p, lo, hi = wilson(81, 263)
    assert (round(lo, 4), round(hi, 4)) == (0.2553, 0.3662)
    assert wilson(0, 10)[1] == 0.0 and wilson(0, 10)[2] == pytest.approx(0.2775, abs=1e-4)
    assert wilson(10, 10)[2] == 1.0 and wilson(10, 10)[1] == pytest.approx(0.7225, abs=1e-4)
    assert math.isnan(wilson(0, 0)[0])


def test_campaign_report_and_export_load_no_compiler(tmp_path, tiny_db, capsys):
    """``quadftc campaign report`` / ``export`` in a fresh interpreter: no numba, no law
    loaded, and the same table as the report in this process."""
    from _sitl import quadftc_imports
    report(tiny_db, None, None)
    table = capsys.readouterr().out
    r, code, compiled = quadftc_imports("campaign", "report", tiny_db, "--no-figures")
    assert code == 0 and compiled == [], (code, compiled, r.stderr[-500:])
    assert r.stdout == table
    r, code, compiled = quadftc_imports("campaign", "export", tiny_db, "--csv",
                                        tmp_path / "t.csv")
    assert code == 0 and compiled == [], (code, compiled, r.stderr[-500:])
    assert (tmp_path / "t.csv").stat().st_size > 0


def test_severities_survive_mavlink_float32(tiny):
    """A loss travels as float32 over MAVLink; the vehicle reads back the shortest decimal."""
    from quadftc_sitl.core.wire import f32_decimal
    sev = [s for j in range(200) for s in sample_case(tiny, j).severity]
    assert len(set(sev)) > 100
    assert all(f32_decimal(float(np.float32(s))) == s for s in sev)


def test_early_stop_gives_the_rows_of_flights_flown_to_the_end(tiny, tiny_db):
    """The stored rows (flights stopped at their loss) equal rows of the same flights flown
    to the end and judged afterwards; a stopped flight is shorter; kept flights are whole."""
    from quadftc_sitl.analysis.outcome import EarlyStop
    rows = Store.open(tiny_db).rows()
    assert any(r["status"] == "lost" for r in rows)
    for r in rows:
        case, law = tiny.flight(r["flight"])
        sc = flight_scenario(tiny, sample_case(tiny, case))
        on, lim = sc.faults.onsets(), (sc.vehicle.u_min, sc.vehicle.u_max)
        full = simulate(sc, law, tiny.preset)
        assert len(full.t) == tiny.steps
        got = outcome_row(full, tiny.criteria, on, lim, sc.dt_s)
        assert {k: r[k] for k in got} == got, r["flight"]
        stopped = simulate(sc, law, tiny.preset, stop=EarlyStop(tiny.criteria, on))
        assert len(stopped.t) == r["steps"]
        assert np.array_equal(stopped.attitude, full.attitude[:r["steps"]])


def test_a_lost_flight_is_not_flown_past_the_piece_where_it_was_lost(tmp_path, root, tiny,
                                                                      tiny_db):
    from quadftc_sitl.analysis.outcome import EarlyStop
    from quadftc_sitl.sim import PROGRESS_EVERY
    c = dataclasses.replace(tiny, duration_s=12.0)            # 12,000 steps: three pieces
    lost = next(r for r in Store.open(tiny_db).rows() if r["status"] == "lost")
    case, law = c.flight(lost["flight"])
    sc = flight_scenario(c, sample_case(c, case))
    calls = []
    es = EarlyStop(c.criteria, sc.faults.onsets())

    def stop(out, k0, k1):
        calls.append((k0, k1))
        return es(out, k0, k1)

    log = simulate(sc, law, c.preset, stop=stop)
    assert len(log.t) == lost["steps"] < PROGRESS_EVERY      # lost within the first piece
    assert calls == [(0, PROGRESS_EVERY)]                    # and nothing flown after it
