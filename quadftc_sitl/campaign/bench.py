"""Campaign throughput for ``tools/bench.py``: the local pool against Dask, side by side.

* flights per minute of the envelope campaign's flights (100 s at 1 kHz; a lost flight stops at
  its loss, so the same rate is also given in whole flights' worth of steps), on the local process
  pool and on a Dask cluster of as many single-threaded workers started on 127.0.0.1 (a
  scheduler and worker processes, as a user would start them), the same flights on each;
* the overhead of one chunk on each engine: the round trip of a chunk with no flight in it
  (pickling the campaign, the hop to a worker and back), beside the work in a chunk;
* memory per worker: its resident set after its third chunk (by then it has loaded every law's
  compiled loop) and after its last;
* database bytes per row.

Engines are started and warmed up (one empty chunk per worker) before the clock starts: the
figures are the steady state a long campaign sees.
"""
from __future__ import annotations

import dataclasses
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .engines import DaskEngine, LocalEngine
from .runner import DEFAULT_CHUNK_S, run_campaign
from .spec import CAMPAIGN_DIR, load_campaign
from .store import db_size


def _free_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


class LocalCluster:
    """``dask scheduler`` and N ``dask worker --nthreads 1`` processes on 127.0.0.1."""

    def __init__(self, workers: int, directory: Path):
        bindir = Path(sys.executable).parent
        port = _free_port()
        self.address = f"tcp://127.0.0.1:{port}"
        quiet = dict(stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=directory)
        self.procs = [subprocess.Popen([str(bindir / "dask"), "scheduler", "--host",
                                        "127.0.0.1", "--port", str(port), "--no-dashboard"],
                                       **quiet)]
        for i in range(workers):
            self.procs.append(subprocess.Popen(
                [str(bindir / "dask"), "worker", self.address, "--nthreads", "1", "--no-nanny",
                 "--no-dashboard", "--host", "127.0.0.1", "--local-directory",
                 str(directory / f"w{i}")], **quiet))
        from distributed import Client
        with Client(self.address, timeout="60s") as c:
            c.wait_for_workers(workers, timeout=120)

    def close(self) -> None:
        for p in self.procs[::-1]:
            if p.poll() is None:
                p.kill()
            p.wait(10)


def chunk_overhead_s(engine, c, n: int = 30) -> float:
    """Median round trip of a chunk with no flight (submit -> result), one at a time."""
    out = []
    for _ in range(n):
        t0 = time.perf_counter()
        f = engine.submit(c, [])
        while not f.done():
            time.sleep(0.0005)
        f.result()
        out.append(time.perf_counter() - t0)
    return statistics.median(out)


def _warm(engine, c) -> None:
    fs = [engine.submit(c, []) for _ in range(engine.workers)]
    for f in fs:
        while not f.done():
            time.sleep(0.005)
        f.result()


def _one(engine, c, db: Path, flights: int, st=None) -> dict:
    """Fly the next ``flights`` flights of ``db`` on ``engine`` (``st``: the totals so far)."""
    s = run_campaign(c, db, engine, limit=flights, progress=False, resume=db.exists())
    if st is None:
        return s
    st.done += s.done
    st.steps += s.steps
    st.chunks += s.chunks
    st.wall_s += s.wall_s
    st.work_s += s.work_s
    st.flight_s += s.flight_s
    for pid, v in s.worker_rss_kb.items():
        st.worker_rss_kb.setdefault(pid, []).extend(v)
    return st


def _figures(engine, c, db: Path, st) -> dict:
    # a worker loads each law's compiled flight loop the first time it flies that law: compare
    # its memory once it has flown a few chunks (every law, in consecutive flight ids) with the
    # end
    mem = {pid: (v[min(2, len(v) - 1)] / 1024, v[-1] / 1024, len(v))
           for pid, v in st.worker_rss_kb.items()}
    return dict(flights=st.done, wall_s=st.wall_s, chunks=st.chunks,
                flights_per_min=st.done / st.wall_s * 60,
                # lost flights stop at their loss: the same rate in whole flights' worth of steps
                full_flights_per_min=st.steps / c.steps / st.wall_s * 60,
                work_s=st.work_s, busy=st.work_s / (st.wall_s * engine.workers),
                flight_s_median=statistics.median(st.flight_s),
                worker_rss_mib={str(k): {"chunk_3": a, "last_chunk": b, "chunks": n}
                                for k, (a, b, n) in mem.items()},
                db_bytes_per_row=db_size(db) / max(1, st.done),
                overhead_s=chunk_overhead_s(engine, c))


def throughput(flights: int, workers: int = 2, quick: bool = False, dask: bool = True,
               rounds: int = 3) -> dict:
    """Fly ``flights`` flights of the envelope campaign (``quick``: the smoke campaign's 3 s
    flights) on the local pool and the same flights on Dask, in ``rounds`` alternating
    segments (local, Dask, local, ...) so that a change of load on a shared machine falls on
    both engines alike."""
    c = load_campaign(CAMPAIGN_DIR / ("smoke.toml" if quick else "envelope.toml"))
    c = dataclasses.replace(c, flights=max(c.flights, flights))
    res = {"campaign": c.name, "flight_s_simulated": c.duration_s, "steps": c.steps,
           "workers": workers, "rounds": rounds}
    seg = [flights // rounds + (1 if i < flights % rounds else 0) for i in range(rounds)]
    with tempfile.TemporaryDirectory(prefix="quadftc-campaign-bench-") as tmp:
        d = Path(tmp)
        engines = {"local": LocalEngine(workers)}
        cl = None
        try:
            if dask:
                cl = LocalCluster(workers, d)
                engines["dask"] = DaskEngine(cl.address)
            for e in engines.values():
                _warm(e, c)
            tot = {k: None for k in engines}
            for n in seg:
                for k, e in engines.items():
                    tot[k] = _one(e, c, d / f"{k}.db", n, tot[k])
            for k, e in engines.items():
                res[k] = _figures(e, c, d / f"{k}.db", tot[k])
        finally:
            for e in engines.values():
                e.close()
            if cl is not None:
                cl.close()
    for k in ("local", "dask"):
        if k in res:
            # a chunk of the default size (about 3 s of work) against its overhead
            res[k]["overhead_per_chunk"] = res[k]["overhead_s"] / DEFAULT_CHUNK_S
    if "dask" in res:
        res["dask_over_local"] = res["dask"]["flights_per_min"] / res["local"]["flights_per_min"]
    return res


def rows(res: dict, today_rtf: float | None = None) -> list[tuple]:
    """Rows for tools/bench.py's table: (figure, value, baseline, ratio, target, met).
    ``today_rtf``: the pre-compiled core's in-process real-time factor measured in the same run;
    its campaign rate is estimated as that many flight-seconds per second on every worker."""
    out = []
    lo = res["local"]
    full = res["flight_s_simulated"] == 100.0
    unit = "flights of 100 s/min" if full else \
        f"flights/min ({res['flight_s_simulated']:g} s flights)"
    base, ratio = f"{res['workers']} workers, busy {100 * lo['busy']:.0f} %", ""
    if today_rtf and full:
        est = 60.0 * res["workers"] * today_rtf / 100.0
        base = f"today's core ~{est:.0f}/min (4 today x {res['workers']} workers)"
        ratio = f"{lo['flights_per_min'] / est:.0f}x"
    out.append(("11 campaign, local pool", f"{lo['flights_per_min']:.1f} {unit}", base, ratio,
                ">= 500/min" if full else "", lo["flights_per_min"] >= 500 if full else None))
    out.append(("  ... in whole flights' steps (no early stop)",
                f"{lo['full_flights_per_min']:.1f} {unit}", "", "", "", None))
    if "dask" in res:
        da = res["dask"]
        out.append(("11 campaign, Dask", f"{da['flights_per_min']:.1f} {unit}",
                    f"{lo['flights_per_min']:.1f} (local)", f"{res['dask_over_local']:.2f}",
                    ">= 0.9", res["dask_over_local"] >= 0.9))
    for k in ("local", "dask"):
        if k in res:
            x = res[k]
            out.append((f"11 chunk overhead, {k}", f"{1e3 * x['overhead_s']:.2f} ms/chunk",
                        f"{1e3 * x['flight_s_median']:.0f} ms/flight",
                        f"{100 * x['overhead_per_chunk']:.2f} % of a {DEFAULT_CHUNK_S:g} s chunk",
                        "< 1 %", x["overhead_per_chunk"] < 0.01))
            for pid, m in x["worker_rss_mib"].items():
                if m["chunks"] >= 4:
                    r = m["last_chunk"] / m["chunk_3"]
                    out.append((f"11 memory flat, {k} worker {pid}",
                                f"{m['last_chunk']:.1f} MiB (chunk {m['chunks']})",
                                f"{m['chunk_3']:.1f} MiB (chunk 3)", f"{r:.3f}",
                                "<= 1.10", r <= 1.10))
    out.append(("11 database", f"{lo['db_bytes_per_row']:.0f} B/row", "", "", "", None))
    return out


if __name__ == "__main__":   # python -m quadftc_sitl.campaign.bench [FLIGHTS]
    import json
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 8
    r = throughput(n, os.cpu_count() or 2)
    print(json.dumps(r, indent=1))
    for row in rows(r):
        print(row)
