"""Flight recording: MAVLink traffic into MCAP files, and tools for them.

See :mod:`.recorder` for the file conventions (topics, encodings, times,
signing-key blanking), :mod:`.logtools` for check/recover/export/replay,
:mod:`.flightlog` for rebuilding a FlightLog (and its Scenario) from a flight's
file, :mod:`.topics` for the names a flight file is read by, :mod:`.cli` for the
``quadftc log | replay | export | report`` commands and :mod:`.bench` for the
recorder's cost per frame.
"""

from .flightlog import load_flight, write_flight
from .logtools import CheckResult, LogError, check, export_csv, export_tlog, iter_frames, recover, replay
from .recorder import RAW_ENCODING, FlightRecorder, message_topic, raw_topic
from .schemas import message_schema, message_to_json
from .topics import FAULTS_TOPIC, INTERNALS_TOPIC, RUN_METADATA, VEHICLE_ATTACHMENT

__all__ = [
    "FAULTS_TOPIC",
    "INTERNALS_TOPIC",
    "RAW_ENCODING",
    "RUN_METADATA",
    "VEHICLE_ATTACHMENT",
    "CheckResult",
    "FlightRecorder",
    "LogError",
    "check",
    "export_csv",
    "export_tlog",
    "iter_frames",
    "load_flight",
    "message_schema",
    "message_to_json",
    "message_topic",
    "raw_topic",
    "recover",
    "replay",
    "write_flight",
]
