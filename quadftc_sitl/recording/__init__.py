"""Flight recording: MAVLink traffic into MCAP files, and tools for them.

See :mod:`.recorder` for the file conventions (topics, encodings, times, signing-key
blanking), :mod:`.wellknown` for Foxglove's 3D/Log channels, :mod:`.live` for the live
WebSocket server, :mod:`.logtools` for check/recover, :mod:`.exports` for tlog/CSV export and
replay, :mod:`.flightlog` for rebuilding a FlightLog (and its Scenario) from a flight's file,
:mod:`.topics` for the names a flight file is read by (and the logged fields), :mod:`.cli` for
the ``quadftc log | replay | export | report`` commands and :mod:`.bench` for the recorder's
cost per frame.

Importing the package is light (no numpy, no mcap): the names below load their module on
first use.
"""
from __future__ import annotations

import importlib

_WHERE = {
    "load_flight": "flightlog", "write_flight": "flightlog",
    "CheckResult": "logtools", "LogError": "logtools", "check": "logtools",
    "iter_frames": "logtools", "recover": "logtools",
    "export_csv": "exports", "export_tlog": "exports", "replay": "exports",
    "replay_sim": "exports",
    "RAW_ENCODING": "recorder", "FlightRecorder": "recorder", "message_topic": "recorder",
    "raw_topic": "recorder",
    "message_schema": "schemas", "message_to_json": "schemas",
    "FAULTS_TOPIC": "topics", "INTERNALS_TOPIC": "topics", "RUN_METADATA": "topics",
    "VEHICLE_ATTACHMENT": "topics",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str):
    mod = _WHERE.get(name)
    if mod is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{mod}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(list(globals()) + __all__)
