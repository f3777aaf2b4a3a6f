"""A :class:`~quadftc_sitl.core.sim.FlightLog` rebuilt from a flight's MCAP file alone.

Reads ``/controller/internals`` (one message per controller step: t_s, attitude, reference,
error, torque, thrust, motors and the law's internals) and ``/vehicle/faults`` (t_s, step, loss
on every change). ``quadftc run`` builds its comparison from this, so a report computed later
from the file is the one printed live.
"""
from __future__ import annotations

import json
from pathlib import Path

from mcap.reader import make_reader

from ..core.sim import FlightLog, FlightRecorderArrays

FIXED = ("t_s", "attitude", "reference", "error", "torque", "thrust", "motors")


def read_topics(path, topics) -> dict[str, list[tuple[int, dict]]]:
    out: dict[str, list] = {t: [] for t in topics}
    with open(path, "rb") as f:
        reader = make_reader(f)
        for _schema, ch, msg in reader.iter_messages(topics=list(topics), log_time_order=True):
            out[ch.topic].append((msg.log_time, json.loads(msg.data)))
    return out


def channel_counts(path) -> dict[str, int]:
    """Messages per topic, from the file's summary (statistics and channels)."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        s = reader.get_summary()
        if s is None or s.statistics is None:
            raise ValueError(f"{path}: no summary (not closed cleanly?)")
        return {s.channels[cid].topic: n for cid, n in s.statistics.channel_message_counts.items()}


def metadata(path) -> dict[str, dict[str, str]]:
    with open(path, "rb") as f:
        reader = make_reader(f)
        return {m.name: dict(m.metadata) for m in reader.iter_metadata()}


def load_flightlog(path, scenario, law: str | None = None) -> FlightLog:
    data = read_topics(path, ("/controller/internals", "/vehicle/faults"))
    rows = data["/controller/internals"]
    faults = [(d["t_s"], d.get("step"), tuple(d["loss"])) for _, d in data["/vehicle/faults"]]
    faults.sort(key=lambda f: f[0])
    dt = scenario.dt_s
    rec = FlightRecorderArrays()
    fi, loss = 0, (0.0,) * 4
    seen = set()
    for _, d in rows:
        k = int(round(d["t_s"] / dt))
        if k in seen:
            continue   # never happens (the controller answers repeats from cache, unlogged)
        seen.add(k)
        t = k * dt
        while fi < len(faults) and (faults[fi][1] if faults[fi][1] is not None
                                    else round(faults[fi][0] / dt)) <= k:
            loss = faults[fi][2]
            fi += 1
        internals = {key: tuple(v) for key, v in d.items() if key not in FIXED}
        rec.add(t, tuple(d["attitude"]), tuple(d["reference"]), tuple(d["error"]),
                tuple(d["motors"]), loss, internals)
    log = rec.finish(law or Path(path).stem, scenario)
    log.extra["fault_changes"] = [(t, list(l)) for t, _, l in faults]
    log.extra["source"] = str(path)
    return log
