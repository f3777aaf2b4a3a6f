"""Flight recording: MAVLink traffic into MCAP files, and tools for them.

See :mod:`.recorder` for the file conventions (topics, encodings, times,
signing-key blanking) and :mod:`.logtools` for check/recover/export/replay.
"""

from .logtools import CheckResult, LogError, check, export_csv, export_tlog, iter_frames, recover, replay
from .recorder import RAW_ENCODING, FlightRecorder, message_topic, raw_topic
from .schemas import message_schema, message_to_json

__all__ = [
    "RAW_ENCODING",
    "CheckResult",
    "FlightRecorder",
    "LogError",
    "check",
    "export_csv",
    "export_tlog",
    "iter_frames",
    "message_schema",
    "message_to_json",
    "message_topic",
    "raw_topic",
    "recover",
    "replay",
]
