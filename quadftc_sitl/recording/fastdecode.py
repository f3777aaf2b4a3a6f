"""Fast path of the recorder: one whole, unsigned MAVLink frame -> its JSON, without pymavlink's
parser.

pymavlink's ``MAVLink.parse_buffer`` + :func:`.schemas.message_to_json` + ``json`` cost about
15 µs per frame; the lockstep SITL records 20-30k frames/s.  For the common case this module
does the same work in about 2 µs:

* the datagram is exactly one frame: MAVLink 2 (``0xFD``, ``incompat_flags == 0``, i.e. not
  signed, length ``10 + len + 2``) or MAVLink 1 (``0xFE``, length ``6 + len + 2``);
* its message id is in the dialect (``common``) and is not SETUP_SIGNING (whose key must be
  blanked: that stays with the slow path);
* its CRC (CRC-16/MCRF4XX over header and payload plus the class's ``crc_extra``, as
  ``pymavlink.generator.mavcrc``) matches;
* every float in it is finite (NaN/inf have special JSON rules, see :mod:`.schemas`), and
  no float32 -0.0 may be in it (bytes ``00 00 00 80``: the encoder writes zeros as ``0``
  without formatting them, which would lose the sign).

The payload is zero-padded to the class's full size (MAVLink 2 strips trailing zero bytes;
MAVLink 1 frames have no extension fields) and cut to it, as pymavlink's ``decode`` does,
then unpacked with the class's own ``struct`` format.  The JSON comes from a ``%``-template
generated per class from the same field lists as :mod:`.schemas` (XML order, char arrays as
NUL-stripped UTF-8 strings, arrays as lists), with ``%r`` for floats and ``%d`` for integers
(what ``json`` itself uses: ``float.__repr__``/``int.__repr__``), so the bytes are identical
to ``json.dumps(message_to_json(msg), separators=(",", ":"))``; ``tests/test_recording.py``
checks that on random messages of every type, truncated payloads and MAVLink 1.

Anything else returns ``None`` and the caller uses pymavlink, so behaviour on unusual frames
(garbage, several frames in one datagram, signed frames, unknown ids, bad CRCs) is exactly
pymavlink's.
"""

from __future__ import annotations

import json.encoder
import struct
from typing import Any, Callable

from pymavlink.dialects.v20 import common as mavlink_dialect

from .schemas import _base_type, _FLOAT_TYPES

__all__ = ["FastSpec", "crc16", "fast_decoder", "spec_for"]

from ..mavcrc import crc16  # one CRC for the recorder and the sim link

SETUP_SIGNING_ID = 256
_esc = json.encoder.encode_basestring_ascii  # what json.dumps uses (ensure_ascii=True)


def _jstr(b: bytes) -> str:
    return _esc(b.rstrip(b"\x00").decode("utf-8", errors="replace"))


class FastSpec:
    """Everything the fast path needs about one message class."""

    __slots__ = ("cls", "msgid", "msgname", "crc_extra", "size", "unpack_from", "encode", "zeros", "f32")

    def __init__(self, cls: type) -> None:
        self.cls = cls
        self.msgid = cls.id
        self.msgname = cls.msgname
        self.crc_extra = bytes([cls.crc_extra])
        st = struct.Struct(cls.unpacker.format)
        self.size = st.size
        self.unpack_from = st.unpack_from
        self.zeros = bytes(st.size)
        self.encode = _make_encoder(cls)
        self.f32 = any(_base_type(t) == "float" for t in cls.fieldtypes)


def _make_encoder(cls: type) -> Callable[[tuple], bytes | None]:
    """Generate ``encode(t) -> JSON bytes`` (None if a float is not finite) for a class.

    ``t`` is the flat tuple ``struct.unpack`` gives (wire order, arrays spread out, char
    arrays as one bytes object).  Field positions follow pymavlink's ``decode``: XML field i
    is wire field ``orders[i]``, which starts at ``sum(lengths[:orders[i]])`` in ``t``.
    """
    alen = dict(zip(cls.ordered_fieldnames, cls.array_lengths))
    lengths = list(cls.lengths)
    parts: list[str] = []
    exprs: list[str] = []
    floats: list[str] = []
    for i, (name, ftype) in enumerate(zip(cls.fieldnames, cls.fieldtypes)):
        order = cls.orders[i]
        tip = sum(lengths[:order])
        n = lengths[order]
        base = _base_type(ftype)
        key = f'"{name}":'
        if base == "char":
            parts.append(key + "%s")
            exprs.append(f"_jstr(t[{tip}])")
            continue
        is_float = base in _FLOAT_TYPES
        # float32: 9 significant digits (exactly the wire value, see .schemas); double: repr
        fmt = ("%.9g" if base == "float" else "%r") if is_float else "%d"
        if alen.get(name, 0) and n > 1:
            idx = [f"t[{tip + k}]" for k in range(n)]
        else:
            idx = [f"t[{tip}]"]
        if base == "float":
            # zeros are common (unused channels, MAVLink 2 truncation) and formatting a
            # float costs ~0.15 us: "0" without formatting (what "%.9g" % 0.0 gives)
            item, vals = "%s", [f'("%.9g" % {x} if {x} else "0")' for x in idx]
        else:
            item, vals = fmt, idx
        parts.append(key + ("[" + ",".join([item] * n) + "]" if len(idx) > 1 else item))
        exprs.extend(vals)
        if is_float:
            floats.extend(idx)
    template = "{" + ",".join(parts) + "}"
    lines = ["def encode(t):"]
    if floats:
        lines.append("    s = " + " + ".join(floats))
        lines.append("    if s - s:")  # NaN (from a NaN, an inf or an overflow): slow path
        lines.append("        return None")
    if exprs == [f"t[{k}]" for k in range(sum(lengths))]:
        lines.append("    return (T % t).encode()")
    else:
        lines.append("    return (T % (" + ", ".join(exprs) + ",)).encode()")
    ns: dict[str, Any] = {"T": template, "_jstr": _jstr}
    exec("\n".join(lines), ns)  # noqa: S102 - generated from pymavlink's own field tables
    return ns["encode"]


_SPECS: dict[int, FastSpec] = {}


def spec_for(msgid: int) -> FastSpec | None:
    """The fast-path spec of a message id (built on first use), None if it has none."""
    spec = _SPECS.get(msgid)
    if spec is None:
        cls = mavlink_dialect.mavlink_map.get(msgid)
        if cls is None or msgid == SETUP_SIGNING_ID:
            return None
        spec = _SPECS[msgid] = FastSpec(cls)
    return spec


def fast_decoder() -> Callable[[bytes], tuple[FastSpec, tuple, bytes] | None]:
    """``decode(raw) -> (spec, values, json_bytes)`` or None (use pymavlink)."""
    specs: dict[int, FastSpec | None] = {}

    def decode(raw: bytes) -> tuple[FastSpec, tuple, bytes] | None:
        n = len(raw)
        if n < 8:
            return None
        b0 = raw[0]
        if b0 == 0xFD:
            plen = raw[1]
            if raw[2] or n != plen + 12:  # signed / unknown incompat flag / not one frame
                return None
            msgid = raw[7] | (raw[8] << 8) | (raw[9] << 16)
            start = 10
        elif b0 == 0xFE:
            plen = raw[1]
            if n != plen + 8:
                return None
            msgid = raw[5]
            start = 6
        else:
            return None
        try:
            spec = specs[msgid]
        except KeyError:
            spec = specs[msgid] = spec_for(msgid)
        if spec is None:
            return None
        if spec.f32 and b"\x00\x00\x00\x80" in raw:
            # maybe a float32 -0.0, which the encoder's zero shortcut would write as "0":
            # let the slow path keep the sign (the pattern may be anything else too)
            return None
        if crc16(spec.crc_extra, crc16(raw[1 : n - 2])) != raw[n - 2] | (raw[n - 1] << 8):
            return None
        size = spec.size
        if plen >= size:
            values = spec.unpack_from(raw, start)
        else:
            values = spec.unpack_from(raw[start : start + plen] + spec.zeros[plen:])
        payload = spec.encode(values)
        if payload is None:
            return None
        return spec, values, payload

    return decode
