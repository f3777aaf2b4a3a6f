"""Small readers of a flight's MCAP (topics, per-channel counts, metadata) for the link's checks.

The FlightLog itself is rebuilt by :func:`quadftc_sitl.recording.flightlog.load_flight`, the one
loader that both ``quadftc run`` and ``quadftc report`` use, so a later report from the file is
the one printed live.
"""
from __future__ import annotations

import json

from mcap.reader import make_reader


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
