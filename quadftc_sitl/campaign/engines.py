"""Where chunks of flights are flown: this process, a local process pool, or a Dask cluster.

Every engine runs the same function, :func:`run_chunk` (campaign, flight ids -> rows), and the
runner only submits chunks and polls futures, so results never depend on the engine. A flight
that raises becomes an error row inside :func:`run_chunk`; an engine-level failure (a worker
process that died in the local pool, a chunk Dask gave up on) stops the campaign with the
database consistent, to be continued with ``--resume``.
"""
from __future__ import annotations

import logging
import os
import resource
import signal
import time
from concurrent.futures import Future
from dataclasses import dataclass

import numpy as np

from ..config import ConfigError
from ..analysis.outcome import EarlyStop, outcome_row
from .spec import Campaign, flight_scenario


class EngineError(ConfigError):
    """An engine that cannot be used (unreachable scheduler, ...): a message, no traceback."""


# ------------------------------------------------------------------------------ the work

def _simulate():
    from ..sim import simulate
    return simulate


def noise_seed(c: Campaign, case: int) -> int:
    """The gyro noise's seed of case ``case``: the same in every FDI mode and for every law."""
    return int(np.random.SeedSequence(entropy=c.seed, spawn_key=(case, 1)).generate_state(1)[0])


def fly_fdi_row(c: Campaign, sc, law: str, mode: str, case: int) -> dict:
    """An FDI flight (``watch`` or ``supervise``) through ``analysis.fdi_flight.fly_fdi``, the
    loop of the SITL's per-step functions, stopped at its step of loss; its outcome row."""
    from ..analysis.fdi_flight import fly_fdi
    onsets = sc.faults.onsets()
    z_ref = sc.reference.altitude_m
    early = EarlyStop(c.criteria, onsets, z_ref=z_ref)
    fired = []

    def stop(out, k0, k1):
        i = early(out, k0, k1)
        if i is not None:
            fired.append(i)
        return i

    f = fly_fdi(sc, law, c.preset_for(law), gyro_noise_rad_s=c.gyro_noise_rad_s,
                seed=noise_seed(c, case), supervise=mode == "supervise", stop=stop)
    flown = f.flown()
    v = sc.vehicle
    return outcome_row(flown, c.criteria, onsets, (v.u_min, v.u_max), sc.dt_s, fdi=flown,
                       z_ref=z_ref, truncated=f.steps < f.asked and not fired)


def fly_one(c: Campaign, flight_id: int) -> dict:
    """Fly one flight and return its database row (an error row if anything raises)."""
    case, law, mode = c.variant(flight_id)
    p = c.params(case)
    row = dict(flight=flight_id, law=law, fdi=mode, **p.row())
    try:
        sc = flight_scenario(c, p)
        onsets = sc.faults.onsets()
        if mode != "off":
            row.update(fly_fdi_row(c, sc, law, mode, case))
            return row
        # a lost flight ends at its step of loss: the row is the same as flown to the end
        log = _simulate()(sc, law, c.preset_for(law), stop=EarlyStop(c.criteria, onsets))
        v = sc.vehicle
        row.update(outcome_row(log, c.criteria, onsets, (v.u_min, v.u_max), sc.dt_s))
    except Exception as e:   # noqa: BLE001 - any failure of one flight is that flight's row
        row.update(status="error", reason="raised", error=f"{type(e).__name__}: {e}")
    return row


@dataclass
class ChunkResult:
    rows: list[dict]
    wall_s: float            # inside the worker, flying and judging
    flight_s: list[float]    # per flight
    pid: int
    rss_kb: int              # resident set size of the worker after the chunk
    maxrss_kb: int


def _rss_kb() -> int:
    try:
        with open("/proc/self/statm") as f:
            return int(f.read().split()[1]) * (os.sysconf("SC_PAGE_SIZE") // 1024)
    except (OSError, ValueError, IndexError):
        return 0


def run_chunk(c: Campaign, ids: list[int]) -> ChunkResult:
    t0 = time.perf_counter()
    rows, per = [], []
    for i in ids:
        t1 = time.perf_counter()
        rows.append(fly_one(c, i))
        per.append(time.perf_counter() - t1)
    return ChunkResult(rows, time.perf_counter() - t0, per, os.getpid(), _rss_kb(),
                       resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)


# ---------------------------------------------------------------------------- the engines

class InlineEngine:
    """In this process, one chunk at a time (``--workers 1``): no pool to start."""
    name = "inline"
    workers = 1

    def submit(self, c, ids) -> Future:
        f: Future = Future()
        f.set_result(run_chunk(c, ids))
        return f

    def close(self, cancel: bool = False) -> None:
        pass


def _ignore_sigint() -> None:
    # Ctrl-C goes to the whole process group: the parent decides, workers finish their chunk
    signal.signal(signal.SIGINT, signal.SIG_IGN)


class LocalEngine:
    """A pool of worker processes on this machine (the default; no service to start)."""
    name = "local"

    def __init__(self, workers: int):
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor
        self.workers = workers
        # spawn: a clean interpreter per worker (no inherited threads or sockets)
        self.pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                                        initializer=_ignore_sigint)

    def submit(self, c, ids):
        return self.pool.submit(run_chunk, c, ids)

    def close(self, cancel: bool = False) -> None:
        self.pool.shutdown(wait=True, cancel_futures=cancel)


class DaskEngine:
    """An existing Dask distributed cluster (``--scheduler tcp://HOST:8786``)."""
    name = "dask"

    def __init__(self, address: str, timeout_s: float = 10.0):
        try:
            from distributed import Client
        except ImportError:
            raise EngineError("--scheduler needs dask.distributed: "
                              "pip install 'quadftc-sitl[dask]'") from None
        # a refused connection is reported once, by us, not as pages of retries
        for name in ("distributed", "distributed.client", "distributed.comm"):
            logging.getLogger(name).setLevel(logging.CRITICAL)
        try:
            self.client = Client(address, timeout=f"{timeout_s}s", set_as_default=False)
        except (OSError, TimeoutError, ValueError) as e:
            raise EngineError(f"cannot reach the Dask scheduler at {address}: "
                              f"{type(e).__name__}: {e}") from None
        except Exception as e:   # noqa: BLE001 - whatever the comm layer raises
            raise EngineError(f"cannot reach the Dask scheduler at {address}: "
                              f"{type(e).__name__}: {e}") from None
        self.address = address
        info = self.client.scheduler_info()
        self.workers = sum(w.get("nthreads", 1) for w in info.get("workers", {}).values())
        if self.workers == 0:
            self.client.close()
            raise EngineError(f"the Dask scheduler at {address} has no workers")

    def submit(self, c, ids):
        # pure=False: a chunk re-submitted after a resume is run, not looked up
        return self.client.submit(run_chunk, c, ids, pure=False)

    def close(self, cancel: bool = False) -> None:
        self.client.close()


def make_engine(workers: int | None = None, scheduler: str | None = None,
                timeout_s: float = 10.0):
    if scheduler:
        return DaskEngine(scheduler, timeout_s)
    n = workers or os.cpu_count() or 1
    return InlineEngine() if n == 1 else LocalEngine(n)
