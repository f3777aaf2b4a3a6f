"""Fault campaigns: thousands of flights over randomly sampled motor faults.

A campaign file (``campaigns/*.toml``, read by :mod:`.spec`) names a base scenario (vehicle and
reference), the laws, the number of flights, a root seed and a distribution per sampled
quantity. Case ``j``'s parameters come from the root seed and ``j`` alone
(``numpy.random.SeedSequence(entropy=seed, spawn_key=(j,))``), and every law flies every case,
so the laws are compared on the same faults and a result never depends on the worker count, the
chunk size or the engine.

    spec.py      campaign file -> Campaign; case j -> FlightParams -> Scenario (and TOML)
    outcome.py   FlightLog -> one row: kept control or lost (why, when), errors, effort
    store.py     one SQLite database per campaign (WAL), one row per flight
    engines.py   where chunks of flights run: a local process pool, or a Dask cluster
    runner.py    chunks, progress, resume, Ctrl-C
    report.py    success rates with Wilson intervals, quantiles, figures, CSV export
    cli.py       ``quadftc campaign ...``
"""
