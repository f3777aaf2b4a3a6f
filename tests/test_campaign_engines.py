"""Campaigns on real engines and real failures: a Dask scheduler and two workers on 127.0.0.1
(one killed mid-campaign), a campaign process SIGKILLed and resumed, Ctrl-C, an unreachable
scheduler, and one campaign row flown again over MAVLink from the scenario file it writes."""
import os
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from quadftc_sitl.campaign.cli import flight_row_from_log, write_flight_scenario
from quadftc_sitl.campaign.engines import DaskEngine, InlineEngine
from quadftc_sitl.campaign.runner import run_campaign
from quadftc_sitl.campaign.spec import flight_scenario, load_campaign, sample_case
from quadftc_sitl.campaign.store import OUTCOME_COLUMNS
from quadftc_sitl.sim import simulate
from quadftc_sitl.scenario import load_scenario
from _sitl import assert_same_flight
from test_campaign import TINY, meta_of, rows_of, write_campaign

pytestmark = pytest.mark.slow

BIN = Path(sys.executable).parent
QUADFTC = [sys.executable, "-m", "quadftc_sitl.cli"]


def free_tcp_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def count(db) -> int:
    try:
        # read-only: connecting must not create the file before the campaign does
        with sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=5) as c:
            return c.execute("SELECT COUNT(*) FROM flights").fetchone()[0]
    except sqlite3.Error:
        return 0


def wait_for(pred, timeout_s, what):
    t0 = time.monotonic()
    while not pred():
        if time.monotonic() - t0 > timeout_s:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.02)


@pytest.fixture(scope="module")
def camp(tmp_path_factory, root):
    """The tiny campaign, and a longer one (12 cases, 24 flights of 30 s: about a second of
    work with the compiled core) to interrupt while it runs."""
    d = tmp_path_factory.mktemp("engines")
    tiny = load_campaign(write_campaign(d, root))
    long_path = write_campaign(d, root, TINY.replace("flights = 5", "flights = 12")
                               .replace("duration_s = 2.0", "duration_s = 30.0"),
                               name="long.toml")
    ref = {}
    for name, c in (("tiny", tiny), ("long", load_campaign(long_path))):
        ref[name] = d / f"{name}_ref.db"
        run_campaign(c, ref[name], InlineEngine(), progress=False)
    return dict(dir=d, tiny=tiny, long=load_campaign(long_path), long_path=long_path, ref=ref)


# -------------------------------------------------------------------------------- Dask

@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    d = tmp_path_factory.mktemp("dask")
    port = free_tcp_port()
    addr = f"tcp://127.0.0.1:{port}"
    env = dict(os.environ, DASK_DISTRIBUTED__WORKER__DAEMON="False")
    procs = [subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port",
                               str(port), "--no-dashboard"], cwd=d, env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    workers = []
    try:
        for i in range(2):
            w = subprocess.Popen([str(BIN / "dask"), "worker", addr, "--nthreads", "1",
                                  "--no-nanny", "--no-dashboard", "--host", "127.0.0.1",
                                  "--name", f"w{i}", "--local-directory", str(d / f"w{i}")],
                                 cwd=d, env=env, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL)
            workers.append(w)
            procs.append(w)
        from distributed import Client
        with Client(addr, timeout="60s") as c:
            c.wait_for_workers(2, timeout=90)
        yield dict(address=addr, workers=workers)
    finally:
        for p in procs[::-1]:      # ours: no graceful shutdown needed
            if p.poll() is None:
                p.kill()
            p.wait(10)


@pytest.mark.external_client
def test_dask_gives_the_local_results(cluster, camp):
    eng = DaskEngine(cluster["address"])
    try:
        assert eng.workers == 2
        db = camp["dir"] / "dask.db"
        st = run_campaign(camp["tiny"], db, eng, chunk=2, progress=False)
    finally:
        eng.close()
    assert st.done == camp["tiny"].total and len(st.worker_rss_kb) == 2   # both worked
    assert rows_of(db) == rows_of(camp["ref"]["tiny"])
    assert meta_of(db) == meta_of(camp["ref"]["tiny"])


@pytest.mark.external_client
def test_a_worker_killed_mid_campaign_changes_no_result(cluster, camp):
    """Runs last on the cluster (it leaves one worker). The worker is killed from the runner's
    own after-commit hook once 4 rows are stored: the campaign is certainly still running."""
    eng = DaskEngine(cluster["address"])
    db = camp["dir"] / "dask_kill.db"
    killed_at = []

    def kill_once(st):
        if not killed_at and st.done >= 4:
            victim = cluster["workers"][0]
            victim.send_signal(signal.SIGKILL)
            victim.wait(10)
            killed_at.append(count(db))

    try:
        st = run_campaign(camp["long"], db, eng, chunk=1, progress=False, on_stored=kill_once)
    finally:
        eng.close()
    assert killed_at and 4 <= killed_at[0] < camp["long"].total
    assert st.done == camp["long"].total
    assert rows_of(db) == rows_of(camp["ref"]["long"])


# ------------------------------------------------------------------ real process failures

def _campaign_proc(args, **kw):
    return subprocess.Popen(QUADFTC + ["campaign", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


# a campaign process that holds still, alive, once 4 rows are committed (the runner's after-commit
# hook; chunks already handed to the worker pool keep flying): SIGKILL lands mid-campaign,
# whatever the machine's speed
HELD = """
import sys, time
from quadftc_sitl.campaign.engines import make_engine
from quadftc_sitl.campaign.runner import run_campaign
from quadftc_sitl.campaign.spec import load_campaign

def hold(st):
    if st.done >= 4:
        print("HELD", st.done, flush=True)
        time.sleep(3600)

run_campaign(load_campaign(sys.argv[1]), sys.argv[2], make_engine(workers=1), chunk=2,
             progress=False, on_stored=hold)
"""


def test_sigkill_then_resume_equals_an_uninterrupted_run(camp):
    db = camp["dir"] / "killed.db"
    p = subprocess.Popen([sys.executable, "-c", HELD, str(camp["long_path"]), str(db)],
                         stdout=subprocess.PIPE, text=True)
    try:
        line = p.stdout.readline()
    finally:
        p.send_signal(signal.SIGKILL)
        p.communicate(timeout=30)
    assert line.startswith("HELD"), line
    n = count(db)
    assert 4 <= n < camp["long"].total and n % 2 == 0      # whole chunks only
    r = subprocess.run(QUADFTC + ["campaign", str(camp["long_path"]), "--workers", "1",
                                  "--db", str(db), "--resume", "--quiet"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert rows_of(db) == rows_of(camp["ref"]["long"])
    assert meta_of(db) == meta_of(camp["ref"]["long"])
    with sqlite3.connect(db) as c:
        assert c.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
        assert c.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_ctrl_c_stops_cleanly_and_resume_completes(camp):
    """Ctrl-C to ``quadftc campaign`` while it certainly runs: once 3 rows are in, the test
    takes the database's write lock, so the campaign cannot store (let alone finish) more; the
    group gets SIGINT, then the lock is given back and the campaign stores what was running
    and stops."""
    db = camp["dir"] / "ctrlc.db"
    # SIGINT at its default in the campaign, as a terminal's foreground job has it: a suite
    # started as a background job (``cmd &`` without job control) passes SIG_IGN down, and
    # Python then never turns a SIGINT into KeyboardInterrupt
    p = _campaign_proc([str(camp["long_path"]), "--workers", "2", "--chunk", "1", "--db",
                        str(db)], start_new_session=True,
                       preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    lock = None
    try:
        wait_for(lambda: count(db) >= 3, 300, "the first chunks")
        lock = sqlite3.connect(db, timeout=30, isolation_level=None)
        lock.execute("BEGIN IMMEDIATE")        # the one writer now: the campaign waits
        held = count(db)
        assert held < camp["long"].total, "the campaign ended before the lock was taken"
        os.killpg(p.pid, signal.SIGINT)        # what a terminal's Ctrl-C does: the group
        lock.execute("ROLLBACK")
        _, err = p.communicate(timeout=120)
    finally:
        if lock is not None:
            lock.close()
        if p.poll() is None:
            p.kill()
    assert p.returncode == 130, err
    assert "consistent" in err and "--resume" in err and "Traceback" not in err
    n = count(db)
    assert 3 <= n < camp["long"].total
    r = subprocess.run(QUADFTC + ["campaign", str(camp["long_path"]), "--workers", "1",
                                  "--db", str(db), "--resume", "--quiet"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert rows_of(db) == rows_of(camp["ref"]["long"])


def test_unreachable_scheduler_is_a_clear_error(camp):
    port = free_tcp_port()      # nothing listens there
    r = subprocess.run(QUADFTC + ["campaign", str(camp["long_path"]), "--scheduler",
                                  f"tcp://127.0.0.1:{port}", "--scheduler-timeout", "1", "--db",
                                  str(camp["dir"] / "never.db")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert f"cannot reach the Dask scheduler at tcp://127.0.0.1:{port}" in r.stderr
    assert "Traceback" not in r.stderr
    assert not (camp["dir"] / "never.db").exists()


def test_bad_arguments_and_files_are_refused(camp, tmp_path):
    for args, needle in (([str(camp["long_path"]), "--workers", "0"], "--workers"),
                         (["report", str(tmp_path / "none.db")], "no such campaign database"),
                         (["scenario", str(camp["ref"]["tiny"]), "99"], "no flight 99"),
                         ([str(tmp_path / "missing.toml")], "no such file")):
        r = subprocess.run(QUADFTC + ["campaign", *args], capture_output=True, text=True,
                           timeout=60)
        assert r.returncode == 2 and needle in r.stderr and "Traceback" not in r.stderr, \
            (args, r.stderr)


# ----------------------------------------------------------------- one row over MAVLink

def test_a_campaign_row_flown_again_over_mavlink(camp, tmp_path):
    from quadftc_sitl.app.run import run_flights
    c, db = camp["tiny"], camp["ref"]["tiny"]
    with sqlite3.connect(db) as con:
        con.row_factory = sqlite3.Row
        rows = [dict(r) for r in con.execute("SELECT * FROM flights ORDER BY flight")]
    lost = next(r for r in rows if r["status"] == "lost")
    kept = next(r for r in rows if r["status"] == "ok" and r["n_faulty"] > 0)
    for row in (lost, kept):
        fid, law = row["flight"], row["law"]
        path, _ = write_flight_scenario(db, fid, tmp_path / f"flight{fid}.toml")
        r = run_flights(str(path), [law], c.preset, out=str(tmp_path / f"run{fid}"),
                        gcs="none", quiet=True, progress=False, report=False)
        log = r["logs"][law]
        sc = load_scenario(path)
        # the trajectory over UDP is the in-process one, bit for bit ...
        assert_same_flight(log, simulate(sc, law, c.preset))
        # ... and the campaign's flight up to where it was judged
        camp_log = simulate(flight_scenario(c, sample_case(c, row["case_id"])), law, c.preset)
        n = row["steps"]
        assert len(log.t) == n
        assert np.array_equal(log.attitude, camp_log.attitude[:n])
        assert np.array_equal(log.motors, camp_log.motors[:n])
        # the row's figures, recomputed from the recording alone, are the database's
        got = flight_row_from_log(db, fid, log, sc)
        assert {k: got[k] for k, _ in OUTCOME_COLUMNS} == {k: row[k] for k, _ in OUTCOME_COLUMNS}
        mcap = r["results"][law]["mcap"]
        v = subprocess.run(QUADFTC + ["campaign", "verify", str(db), str(fid), str(path),
                                      mcap], capture_output=True, text=True, timeout=120)
        assert v.returncode == 0 and "identical" in v.stdout, v.stdout + v.stderr
