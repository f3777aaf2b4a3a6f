"""Names a flight's MCAP file is read by: topics, metadata and attachments, in ONE place.

``quadftc run`` (:mod:`quadftc_sitl.link`) writes them and :mod:`.flightlog` reads them back;
``link/`` may import these constants instead of spelling the strings itself.

``/controller/internals`` (:data:`INTERNALS_TOPIC`), JSON, one message per controller step
    ``t_s`` (float, the state's time stamp), ``attitude``/``reference``/``error``/``torque``
    ([3] floats, rad / N m), ``thrust`` (float, N), ``motors`` ([4], the commands as the plant
    receives them), then the law's internals (``s``, ``eta_hat``, ``h_hat``, ``w_norm``,
    ``k_hat``: [3] each, as the law has them).  Floats are float64 (exact, JSON repr).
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

INTERNALS_TOPIC = "/controller/internals"
FAULTS_TOPIC = "/vehicle/faults"
RUN_METADATA = "quadftc.run"
VEHICLE_ATTACHMENT = "vehicle.toml"
TOML_MEDIA_TYPE = "application/toml"
# per-step fields of INTERNALS_TOPIC that are not the law's internals
INTERNALS_FIXED = ("t_s", "attitude", "reference", "error", "torque", "thrust", "motors")

_DOC = {
    "t_s": "simulated time of the state this step answers (s)",
    "attitude": "roll, pitch, yaw as the controller saw them (rad, paper frame)",
    "reference": "desired roll, pitch, yaw (rad)", "error": "attitude - reference, yaw wrapped (rad)",
    "torque": "commanded U_phi, U_theta, U_psi (N m)", "thrust": "commanded U_T (N)",
    "motors": "motor commands u_1..u_4 as the plant receives them",
    "s": "sliding variable per axis", "eta_hat": "switching-gain estimate per axis",
    "h_hat": "estimate of h = I / gamma per axis", "w_norm": "|W| of the RBF weights per axis",
    "k_hat": "ASMC adaptive gain per axis",
}


def _number_array(n: int, doc: str) -> dict:
    return {"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n,
            "description": doc}


def internals_schema(fields) -> dict:
    """JSON Schema of the ``/controller/internals`` rows for a law's ``[(name, n)]`` layout.

    Single-string types and ``items`` of one type, as Foxglove's schema reader wants (see
    :mod:`.schemas`), so its Plot panel can plot ``/controller/internals.s[0]``.
    """
    from .jsonrow import SCALARS
    props = {}
    for name, n in fields:
        doc = _DOC.get(name, name)
        props[name] = ({"type": "number", "description": doc} if name in SCALARS
                       else _number_array(int(n), doc))
    return {"$schema": "https://json-schema.org/draft/2020-12/schema",
            "title": "quadftc.controller.internals", "type": "object",
            "properties": props, "required": [name for name, _ in fields]}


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
