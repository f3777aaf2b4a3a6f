"""JSON Schemas for MAVLink messages, and message -> JSON conversion.

Schemas are generated from pymavlink's ``dialects.v20.common`` message classes
(``fieldnames``, ``fieldtypes``, ``array_lengths``, ``fieldenums_by_name``,
``fieldunits_by_name``), so they always match the pymavlink the decoder uses.

Conventions (JSON Schema draft 2020-12, Foxglove-compatible):

* one object per message; properties in XML field order, all required, no
  additional properties; the MAVLink header (sysid, compid, seq) is *not* in
  the JSON, it stays in the raw frame;
* integer fields (enums and bitmasks too, they are plain ints) are
  ``integer`` with the C type's min/max;
* ``float``/``double`` fields are ``number``.  JSON has no NaN or infinity
  (and MAVLink uses NaN for "not set", so they occur in normal traffic):
  a NaN/inf *scalar* field is left out of the object (float fields are
  therefore not ``required``) and a NaN/inf *array element* becomes ``null``
  (allowed by ``prefixItems``).  Why not ``"type": ["number", "null"]``:
  Foxglove's JSON-schema reader only accepts a single string ``type`` per
  field and ``items`` (it ignores ``prefixItems``), and rejects the whole
  schema otherwise, so the Plot panel would get nothing.  A missing value
  shows as a gap in the plot;
* ``float`` (float32 on the wire) values are written with 9 significant digits
  (``float("%.9g" % v)``): that is exactly the float32 the frame carried (9 digits round-trip
  any float32) without the 8 meaningless digits of its float64 ``repr``
  (``0.1`` on the wire is ``0.100000001``, not ``0.10000000149011612``), and formatting it is
  several times cheaper, which matters at 30k messages/s.  ``double`` fields keep ``repr``;
* ``char[N]`` fields are strings (trailing NULs stripped, decoded as UTF-8
  with replacement characters; the raw frame keeps the exact bytes);
* other arrays are JSON arrays of exactly N items;
* ``title`` is ``mavlink.common.<MSGNAME>``; enum names and units are put in
  each field's ``description``.
"""

from __future__ import annotations

import json
import math
from functools import lru_cache
from typing import Any, Callable

from pymavlink.dialects.v20 import common as mavlink_dialect

__all__ = [
    "DIALECT_NAME",
    "message_class",
    "message_schema",
    "message_schema_bytes",
    "message_to_json",
    "schema_name",
]

DIALECT_NAME = "common"
JSON_SCHEMA_DRAFT = "https://json-schema.org/draft/2020-12/schema"

_INT_RANGES = {
    "int8_t": (-(2**7), 2**7 - 1),
    "uint8_t": (0, 2**8 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
    "uint64_t": (0, 2**64 - 1),
}
_FLOAT_TYPES = {"float", "double"}

_BY_NAME = {cls.msgname: cls for cls in mavlink_dialect.mavlink_map.values()}


def _base_type(fieldtype: str) -> str:
    # pymavlink has used decorated types such as "uint8_t_mavlink_version";
    # the C type is the prefix.
    for t in ("uint64_t", "int64_t", "uint32_t", "int32_t", "uint16_t", "int16_t", "uint8_t", "int8_t"):
        if fieldtype.startswith(t):
            return t
    return fieldtype


def _fields(cls: type) -> list[tuple[str, str, int]]:
    """(name, C type, array length or 0) in XML order.

    pymavlink lists ``fieldtypes`` in ``fieldnames`` (XML) order but
    ``array_lengths`` in ``ordered_fieldnames`` (wire) order.
    """
    alen = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    return [(n, t, alen.get(n, 0)) for n, t in zip(cls.fieldnames, cls.fieldtypes)]


def message_class(msg_or_name: Any) -> type:
    """pymavlink class for a message name ("ATTITUDE"), id (30), class or instance."""
    if isinstance(msg_or_name, str):
        try:
            return _BY_NAME[msg_or_name]
        except KeyError:
            raise KeyError(f"unknown MAVLink message {msg_or_name!r} in dialect {DIALECT_NAME}") from None
    if isinstance(msg_or_name, int):
        return mavlink_dialect.mavlink_map[msg_or_name]
    if isinstance(msg_or_name, type):
        return msg_or_name
    return type(msg_or_name)


def schema_name(msg_or_name: Any) -> str:
    return f"mavlink.{DIALECT_NAME}.{message_class(msg_or_name).msgname}"


@lru_cache(maxsize=None)
def _schema_for_class(cls: type) -> dict:
    props: dict[str, dict] = {}
    optional: set[str] = set()
    for name, ftype, alen in _fields(cls):
        base = _base_type(ftype)
        desc = [f"MAVLink {ftype}" + (f"[{alen}]" if alen else "")]
        if name in cls.fieldenums_by_name:
            desc.append(f"enum {cls.fieldenums_by_name[name]}")
        if name in cls.fieldunits_by_name:
            desc.append(f"unit {cls.fieldunits_by_name[name]}")
        if base == "char":
            prop: dict[str, Any] = {"type": "string", "maxLength": max(alen, 1)}
        elif base in _FLOAT_TYPES:
            if alen:
                prop = {
                    "type": "array",
                    "items": {"type": "number"},  # what Foxglove reads
                    # what validators apply (2020-12): each element may be null (was NaN/inf)
                    "prefixItems": [{"type": ["number", "null"]}] * alen,
                    "minItems": alen,
                    "maxItems": alen,
                }
            else:
                prop = {"type": "number"}
                optional.add(name)  # left out when NaN/inf
        else:
            # every other C type in common.xml is an integer type
            lo, hi = _INT_RANGES.get(base, (None, None))
            item: dict[str, Any] = {"type": "integer"}
            if lo is not None:
                item.update(minimum=lo, maximum=hi)
            prop = {"type": "array", "items": item, "minItems": alen, "maxItems": alen} if alen else item
        prop["description"] = ", ".join(desc)
        props[name] = prop
    return {
        "$schema": JSON_SCHEMA_DRAFT,
        "title": schema_name(cls),
        "description": f"MAVLink message {cls.msgname} (id {cls.id}), decoded by pymavlink",
        "type": "object",
        "properties": props,
        "required": [n for n in cls.fieldnames if n not in optional],
        "additionalProperties": False,
    }


def message_schema(msg_or_name: Any) -> dict:
    """JSON Schema (a dict; cached: do not mutate) for a MAVLink message type."""
    return _schema_for_class(message_class(msg_or_name))


@lru_cache(maxsize=None)
def _schema_bytes_for_class(cls: type) -> bytes:
    return json.dumps(_schema_for_class(cls), separators=(",", ":")).encode()


def message_schema_bytes(msg_or_name: Any) -> bytes:
    """The schema serialised once, for MCAP Schema records."""
    return _schema_bytes_for_class(message_class(msg_or_name))


# --- message -> JSON ------------------------------------------------------
# Per message class we precompute one converter per field so the hot path
# (thousands of messages per second) does no type dispatch on field types.


_FLOAT = object()  # marker: scalar double, dropped when not finite
_FLOAT32 = object()  # marker: scalar float32, dropped when not finite, 9 digits


def _conv_float_list(v: Any) -> Any:
    isfinite = math.isfinite
    return [x if isfinite(x) else None for x in v]


def _conv_float32_list(v: Any) -> Any:
    isfinite = math.isfinite
    return [float("%.9g" % x) if isfinite(x) else None for x in v]


def _conv_str(v: Any) -> Any:
    if isinstance(v, (bytes, bytearray)):
        return bytes(v).rstrip(b"\x00").decode("utf-8", errors="replace")
    return str(v)


def _conv_list(v: Any) -> Any:
    return list(v)


@lru_cache(maxsize=None)
def _converters(cls: type, short_floats: bool = True) -> tuple[tuple[str, Callable[[Any], Any] | None], ...]:
    out = []
    for name, ftype, alen in _fields(cls):
        base = _base_type(ftype)
        if base == "char":
            conv: Callable[[Any], Any] | None = _conv_str
        elif base == "float" and short_floats:
            conv = _conv_float32_list if alen else _FLOAT32  # type: ignore[assignment]
        elif base in _FLOAT_TYPES:
            conv = _conv_float_list if alen else _FLOAT  # type: ignore[assignment]
        elif alen:
            conv = _conv_list
        else:
            conv = None  # plain int, already JSON-safe
        out.append((name, conv))
    return tuple(out)


def message_to_json(msg: Any, short_floats: bool = True) -> dict:
    """JSON-safe dict of a decoded pymavlink message; validates against
    :func:`message_schema` of its type.  ``short_floats=False``: float32 fields as
    pymavlink's float64 values (the recorder before its fast path did that)."""
    d = {}
    isfinite = math.isfinite
    for name, conv in _converters(type(msg), short_floats):
        v = getattr(msg, name)
        if conv is None:
            d[name] = v
        elif conv is _FLOAT32:
            if isfinite(v):  # NaN/inf: leave the field out (see module docstring)
                d[name] = float("%.9g" % v)
        elif conv is _FLOAT:
            if isfinite(v):
                d[name] = v
        else:
            d[name] = conv(v)
    return d
