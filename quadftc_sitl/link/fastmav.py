"""MAVLink 2 framing of the sim link's two per-step messages without pymavlink's per-frame work.

Every lockstep step sends one HIL_STATE_QUATERNION and one HIL_ACTUATOR_CONTROLS. pymavlink
spends about 4 µs packing each (a header object, a CRC object, bytearray appends) and 7-11 µs
parsing each (``parse_buffer`` walks the frame byte by byte state-machine style, then
``decode``). :class:`FastCodec` does the same work with one ``struct`` call and the C CRC
pymavlink itself uses (``fastcrc``), and is byte-compatible with it in both directions:

* :meth:`FastCodec.pack` gives exactly ``msg.pack(mav)``'s bytes (MAVLink 2, trailing zero bytes
  of the payload stripped but at least one kept, CRC-16/MCRF4XX with the class's crc_extra),
  unsigned only;
* :meth:`FastCodec.decode` takes one datagram and gives a real pymavlink message object (same
  class, fields, ``_header``, ``_msgbuf``, ``_crc``), or None for anything it does not handle
  (another message, MAVLink 1, signed, truncated, several frames, bad CRC): the caller then
  uses pymavlink, so unusual input behaves exactly as before.

Signing: an endpoint whose ``mav.signing`` is active must not use either (the fast path neither
signs nor checks signatures); :class:`~.transport.Endpoint` checks that per frame.
``tests/test_link_fastmav.py`` checks both directions against pymavlink.
"""
from __future__ import annotations

import os
import struct

from pymavlink.dialects.v20 import common as mavlink

from ..mavcrc import crc16 as _crc16   # one CRC for the recorder and the sim link

__all__ = ["FAST", "FastCodec", "SIM_CODECS", "decode_sim"]

_V2_HEADER = struct.Struct("<BBBBBBBHB")   # magic, len, incompat, compat, seq, sys, comp, id
_CRC = struct.Struct("<H")
_HEADER_LEN = 10


class FastCodec:
    """Pack and decode one message class (fields in pymavlink's constructor order)."""

    def __init__(self, cls) -> None:
        self.cls = cls
        self.msgid = cls.id
        self.crc_extra = bytes([cls.crc_extra])
        self.payload = cls.unpacker          # wire order, arrays spread out
        self.size = cls.unpacker.size
        self.zeros = bytes(self.size)
        # constructor field i sits at wire slot orders[i]: (start in the flat tuple, length)
        lengths = list(cls.lengths)
        self.fields = [(sum(lengths[:o]), lengths[o]) for o in cls.orders]
        # wire slot -> constructor field index, to flatten constructor arguments
        self.wire = sorted(range(len(cls.orders)), key=lambda i: cls.orders[i])
        self.arrays = [n > 1 for _, n in self.fields]

    def pack(self, seq: int, src_system: int, src_component: int, args) -> bytes:
        """``cls(*args).pack(mav)`` with mav's seq, ids, unsigned."""
        flat = []
        for i in self.wire:
            if self.arrays[i]:
                flat.extend(args[i])
            else:
                flat.append(args[i])
        payload = self.payload.pack(*flat).rstrip(b"\x00") or b"\x00"
        mid = self.msgid
        frame = _V2_HEADER.pack(0xFD, len(payload), 0, 0, seq, src_system, src_component,
                                mid & 0xFFFF, mid >> 16) + payload
        return frame + _CRC.pack(_crc16(self.crc_extra, _crc16(frame[1:])))

    def decode(self, data: bytes):
        """One whole unsigned MAVLink 2 frame of this class -> its pymavlink message, else None."""
        n = len(data)
        if n < _HEADER_LEN + 3 or data[0] != 0xFD or data[2] or n != data[1] + _HEADER_LEN + 2:
            return None
        if (data[7] | (data[8] << 8) | (data[9] << 16)) != self.msgid:
            return None
        crc = data[n - 2] | (data[n - 1] << 8)
        if _crc16(self.crc_extra, _crc16(data[1:n - 2])) != crc:
            return None
        plen = data[1]
        if plen >= self.size:
            t = self.payload.unpack_from(data, _HEADER_LEN)
        else:
            t = self.payload.unpack(data[_HEADER_LEN:_HEADER_LEN + plen] + self.zeros[plen:])
        m = self.cls(*[list(t[a:a + k]) if k > 1 else t[a] for a, k in self.fields])
        m._signed = False
        m._msgbuf = bytearray(data)
        m._payload = m._msgbuf[6:n - 2]
        m._crc = crc
        m._header = mavlink.MAVLink_header(self.msgid, 0, data[3], plen, data[4], data[5],
                                           data[6])
        return m


# the two messages of every lockstep step
SIM_CODECS = {c.id: FastCodec(c) for c in (mavlink.MAVLink_hil_state_quaternion_message,
                                            mavlink.MAVLink_hil_actuator_controls_message)}
# QUADFTC_SIM_CODEC=pymavlink: pymavlink for everything (benchmarks measure both in one run)
FAST = os.environ.get("QUADFTC_SIM_CODEC", "fast") != "pymavlink"


def decode_sim(data: bytes):
    """A datagram holding one of the sim link's per-step messages -> its message, else None."""
    if len(data) < _HEADER_LEN:
        return None
    codec = SIM_CODECS.get(data[7] | (data[8] << 8) | (data[9] << 16))
    return None if codec is None else codec.decode(data)
