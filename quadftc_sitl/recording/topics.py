"""Names a flight's MCAP file is read by: topics, metadata and attachments, in ONE place.

``quadftc run`` (:mod:`quadftc_sitl.link`) writes them and :mod:`.flightlog` reads them back;
``link/`` may import these constants instead of spelling the strings itself.

``/controller/internals`` (:data:`INTERNALS_TOPIC`), JSON, one message per controller step
    the fields of ``quadftc_sitl.logrow.STEP_FIELDS`` (defined there once: ``t_s``,
    ``attitude``, ``reference``, ``error``, ``torque``, ``thrust``, ``motors``), then the law's
    internals (``s``, ``eta_hat``, ``h_hat``, ``w_norm``, ``k_hat``: [3] each, as the law has
    them).  Floats are float64 (exact, JSON repr).
``/vehicle/faults`` (:data:`FAULTS_TOPIC`), JSON, on every change of a motor's loss
    ``t_s`` (float), ``step`` (int, the plant step from which it applies; optional),
    ``loss`` ([4] floats in [0, 1]).
Metadata ``quadftc.run`` (:data:`RUN_METADATA`)
    ``law``, ``preset``, ``scenario`` (name), ``scenario_path``, ``dt_s``, ``steps``,
    ``duration_s``, ``mode``... (all strings, MCAP metadata is str -> str).
Attachments (media type ``application/toml``)
    the scenario file under its own file name and the vehicle file as ``vehicle.toml``
    (:data:`VEHICLE_ATTACHMENT`).  The scenario's ``vehicle = "..."`` path is relative to
    its own folder; :mod:`.flightlog` points it at the attached vehicle instead.
"""

from ..logrow import INTERNALS_FIXED, INTERNALS_TOPIC, internals_schema  # noqa: F401  (defined once)

FAULTS_TOPIC = "/vehicle/faults"
RUN_METADATA = "quadftc.run"
VEHICLE_ATTACHMENT = "vehicle.toml"
TOML_MEDIA_TYPE = "application/toml"


def _number_array(n: int, doc: str) -> dict:
    return {"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n,
            "description": doc}


FAULTS_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "quadftc.vehicle.faults", "type": "object",
    "properties": {
        "t_s": {"type": "number", "description": "simulated time of the change (s)"},
        "step": {"type": "integer", "description": "plant step from which it applies"},
        "loss": _number_array(4, "loss of effectiveness of motors 1..4, in [0, 1]"),
    },
    "required": ["t_s", "loss"],
}

__all__ = ["FAULTS_SCHEMA", "FAULTS_TOPIC", "INTERNALS_FIXED", "INTERNALS_TOPIC", "RUN_METADATA",
           "TOML_MEDIA_TYPE", "VEHICLE_ATTACHMENT", "internals_schema"]
