"""Run a campaign: the flights without a row, in chunks, on an engine, into the database.

Chunks are runs of consecutive flight ids. Their size adapts to the measured time per flight so
that a chunk takes about ``target_chunk_s`` (3 s) of work (scheduling overhead per chunk is a few
milliseconds locally, ~20 ms on Dask: under 1 %), without making the tail of the campaign wait
on one big chunk.
Chunking never changes a result: a flight's row depends on the campaign file and its id only.
About two chunks per worker are in flight at any time, so no worker waits for the next one.

Ctrl-C (or SIGTERM): chunks not started are cancelled, the running ones finish and are stored,
and the database is left consistent; a second Ctrl-C stops at once (those chunks are lost and
flown again by ``--resume``).
"""
from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import asdict, dataclass, field

from .spec import scenario_toml
from ..version import code_version
from .store import SCHEMA_VERSION, Store


# about this much work per chunk: a Dask chunk's round trip is ~20 ms on a loaded 2-core machine
# (tools/bench.py, figure 11), so 3 s keeps it under 1 %; a SIGKILL loses at most one or two
# chunks per worker, and Ctrl-C waits for at most one chunk
DEFAULT_CHUNK_S = 3.0


def campaign_meta(c) -> dict[str, str]:
    return {"schema_version": SCHEMA_VERSION,
            "name": c.name, "campaign_file": c.path, "campaign_text": c.text,
            "scenario_file": c.base_path, "scenario_text": c.base.source,
            "vehicle_text": c.base.vehicle.source, "code_version": code_version(),
            "laws": ",".join(c.laws), "fdi": ",".join(c.fdi), "preset": c.preset,
            "presets": ",".join(f"{k}={v}" for k, v in c.law_presets), "cases": str(c.flights),
            "flights": str(c.total), "seed": str(c.seed), "duration_s": repr(c.duration_s),
            "dt_s": repr(c.base.dt_s),
            # what 'campaign scenario' and 'verify' need without the files: the base scenario
            # as written by spec.scenario_toml (vehicle path left to fill in) and the criteria
            "base_toml": scenario_toml(c.base, "VEHICLE"),
            "criteria_json": json.dumps(asdict(c.criteria), sort_keys=True)}


@dataclass
class RunStats:
    done: int = 0                  # flights stored in this run
    steps: int = 0                 # steps they flew (a lost flight stops at its loss)
    total_todo: int = 0
    already: int = 0               # rows present before (resume)
    lost: int = 0
    errors: int = 0
    chunks: int = 0
    wall_s: float = 0.0
    work_s: float = 0.0            # sum over chunks of the time inside workers
    flight_s: list = field(default_factory=list)
    worker_rss_kb: dict = field(default_factory=dict)    # pid -> [rss after each chunk]
    interrupted: bool = False
    engine: str = ""
    workers: int = 0


class Progress:
    """flights done, rate, ETA on stderr: one rewritten line on a terminal, else a line per
    10 %."""

    def __init__(self, name: str, total: int, stream=None, enabled: bool = True):
        stream = sys.stderr if stream is None else stream
        self.name, self.total, self.stream, self.enabled = name, total, stream, enabled
        self.t0 = time.perf_counter()
        self.tty = enabled and hasattr(stream, "isatty") and stream.isatty()
        self.last_t = 0.0
        self.last_decile = -1
        self.last_done = -1

    def update(self, st: RunStats, final: bool = False) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        el = now - self.t0
        rate = st.done / el * 60 if el > 0 else 0.0
        left = st.total_todo - st.done
        eta = left / (rate / 60) if rate > 0 else math.inf
        eta_s = "-" if not math.isfinite(eta) else \
            (f"{eta / 60:.0f}m{eta % 60:02.0f}s" if eta >= 60 else f"{eta:.0f}s")
        line = (f"campaign {self.name}: {st.already + st.done}/{st.already + st.total_todo} "
                f"flights, {rate:.0f}/min, ETA {eta_s}, lost {st.lost}, errors {st.errors}")
        if self.tty:
            if final or now - self.last_t >= 0.25:
                self.stream.write("\r" + line.ljust(90) + ("\n" if final else ""))
                self.stream.flush()
                self.last_t = now
        else:
            dec = int(10 * st.done / max(1, st.total_todo))
            if (final and st.done != self.last_done) or dec > self.last_decile:
                self.last_done = st.done
                self.stream.write(line + "\n")
                self.stream.flush()
                self.last_decile = dec


def run_campaign(c, db_path, engine, *, resume: bool = False, chunk: int | None = None,
                 target_chunk_s: float = DEFAULT_CHUNK_S, progress: bool = True, stream=None,
                 limit: int | None = None, on_stored=None) -> RunStats:
    """Fly every flight of campaign ``c`` that has no row in ``db_path`` on ``engine``.

    ``chunk``: fixed flights per chunk (default: adaptive). ``limit``: stop after storing this
    many flights (benchmarks, tests). ``on_stored(stats)``: called after each chunk's rows are
    committed, before the next result is looked at (a caller's progress, or the point where a
    test interrupts a campaign that is certainly still running).
    """
    store = Store.create(db_path, campaign_meta(c), resume)
    st = RunStats(engine=engine.name, workers=engine.workers)
    try:
        done = store.done_ids()
        todo = [i for i in range(c.total) if i not in done]
        if limit is not None:
            todo = todo[:limit]
        st.already, st.total_todo = len(done), len(todo)
        bar = Progress(c.name, len(todo), stream, progress)
        t_start = time.perf_counter()
        per_flight = None            # measured seconds per flight (median of the last chunk)
        pos = 0
        pending: dict = {}
        in_flight = 2 * max(1, engine.workers)

        def next_ids():
            nonlocal pos
            if chunk:
                k = chunk
            elif per_flight is None:
                k = 1                # first round: measure
            else:
                k = max(1, math.ceil(target_chunk_s / max(per_flight, 1e-6)))
                # the tail: keep every worker busy to the end
                k = min(k, max(1, math.ceil((len(todo) - pos) / in_flight)))
            ids = todo[pos:pos + k]
            pos += len(ids)
            return ids

        def store_result(res) -> None:
            nonlocal per_flight
            store.add_rows(res.rows)
            st.done += len(res.rows)
            st.steps += sum(r.get("steps") or 0 for r in res.rows)
            st.chunks += 1
            st.work_s += res.wall_s
            st.flight_s.extend(res.flight_s)
            st.lost += sum(r["status"] == "lost" for r in res.rows)
            st.errors += sum(r["status"] == "error" for r in res.rows)
            st.worker_rss_kb.setdefault(res.pid, []).append(res.rss_kb)
            if res.flight_s:
                s = sorted(res.flight_s)
                per_flight = s[len(s) // 2]
            bar.update(st)

        interrupted = False
        try:
            while pos < len(todo) or pending:
                while pos < len(todo) and len(pending) < in_flight:
                    ids = next_ids()
                    pending[engine.submit(c, ids)] = ids
                ready = [f for f in pending if f.done()]
                if not ready:
                    time.sleep(0.02)
                    continue
                for f in ready:
                    ids = pending.pop(f)
                    try:
                        res = f.result()
                    except Exception as e:   # noqa: BLE001 - engine failure, not a flight's
                        raise EngineFailure(f"a chunk of flights {ids[0]}..{ids[-1]} failed "
                                            f"in the engine: {type(e).__name__}: {e}") from e
                    store_result(res)
                    if on_stored is not None:
                        on_stored(st)
        except KeyboardInterrupt:
            interrupted = True
            st.interrupted = True
            if progress:
                bar.stream.write("\ninterrupted: finishing the chunks already running "
                             "(Ctrl-C again to stop now)\n")
            try:
                for f in list(pending):   # chunks not started yet are dropped
                    f.cancel()
                deadline = time.perf_counter() + 120
                while pending and time.perf_counter() < deadline:
                    for f in [f for f in pending if f.done()]:
                        pending.pop(f)
                        if not f.cancelled():
                            try:
                                store_result(f.result())
                            except Exception:   # noqa: BLE001
                                pass
                    time.sleep(0.02)
            except KeyboardInterrupt:
                pass
        st.wall_s = time.perf_counter() - t_start
        bar.update(st, final=True)
        if interrupted:
            raise KeyboardInterrupt
        return st
    finally:
        store.close()


class EngineFailure(RuntimeError):
    pass
