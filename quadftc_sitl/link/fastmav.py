"""MAVLink 2 framing of the sim link's two per-step messages without pymavlink's per-frame work.

Every lockstep step sends one HIL_STATE_QUATERNION and one HIL_ACTUATOR_CONTROLS. pymavlink
spends about 4 µs packing each (a header object, a CRC object, bytearray appends) and 7-11 µs
parsing each (``parse_buffer`` walks the frame byte by byte state-machine style, then
``decode``). The frames are built and read by the compiled functions of ``core/wire.py``
(``pack_state_frame``, ``parse_controls_frame`` ...), the ones the nodes' per-step fast paths
call; this module is their shell for everything else (a resent state, a repeated answer,
the general receive path), byte-compatible with pymavlink in both directions:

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

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from ..core import wire
from ..core.jit import Fast

__all__ = ["FAST", "FastCodec", "SIM_CODECS", "decode_sim"]

_U64 = (1 << 64) - 1


def _buffers():
    return (np.zeros(wire.MAV_MAX_FRAME, np.uint8), np.zeros(256, np.uint8),
            np.zeros(wire.N_HDR, np.int64))


_pack_state = Fast(wire.pack_state_frame, lambda: (*_buffers()[:2], 0, 0, 0, 0, np.zeros(7),
                                                   np.zeros(wire.N_INTS, np.int64)))
_pack_controls = Fast(wire.pack_controls_frame, lambda: (*_buffers()[:2], 0, 0, 0, 0,
                                                         np.zeros(16), 0, 0))
_parse_state = Fast(wire.parse_state_frame, lambda: (*_buffers()[:1], 0, *_buffers()[1:],
                                                     np.zeros(7),
                                                     np.zeros(wire.N_INTS, np.int64)))
_parse_controls = Fast(wire.parse_controls_frame, lambda: (*_buffers()[:1], 0,
                                                           *_buffers()[1:], np.zeros(16)))


def _u64(v) -> int:
    v = int(v)
    if not 0 <= v <= _U64:
        raise ValueError(f"not a uint64: {v}")
    return v - (1 << 64) if v >> 63 else v   # the same bits as an int64


class FastCodec:
    """Pack and decode one of the two per-step message classes (fields in pymavlink's
    constructor order), on the compiled frames of core/wire.py."""

    def __init__(self, cls) -> None:
        self.cls = cls
        self.msgid = cls.id
        self.state = cls.id == wire.HIL_STATE_QUATERNION_ID
        self.buf, self.pay, self.h = _buffers()
        self.f = np.zeros(16 if not self.state else 7)
        self.i = np.zeros(wire.N_INTS, np.int64)

    def pack(self, seq: int, src_system: int, src_component: int, args) -> bytes:
        """``cls(*args).pack(mav)`` with mav's seq, ids, unsigned."""
        buf = self.buf
        if self.state:
            (tu, q, roll, pitch, yaw, lat, lon, alt, vx, vy, vz, ias, tas, xacc, yacc,
             zacc) = args
            f, i = self.f, self.i
            f[0:4] = q
            f[4], f[5], f[6] = roll, pitch, yaw
            i[:] = (lat, lon, alt, vx, vy, vz, zacc, xacc, yacc, ias, tas)
            n = _pack_state(buf, self.pay, seq, src_system, src_component, _u64(tu), f, i)
        else:
            tu, controls, mode, flags = args
            self.f[:] = controls
            n = _pack_controls(buf, self.pay, seq, src_system, src_component, _u64(tu),
                               self.f, int(mode), _u64(flags))
        return buf[:n].tobytes()

    def decode(self, data: bytes):
        """One whole unsigned MAVLink 2 frame of this class -> its pymavlink message, else None."""
        n = len(data)
        if n > wire.MAV_MAX_FRAME:
            return None
        buf, h = self.buf, self.h
        buf[:n] = np.frombuffer(data, np.uint8)
        if self.state:
            if not _parse_state(buf, n, self.pay, h, self.f, self.i):
                return None
        elif not _parse_controls(buf, n, self.pay, h, self.f):
            return None
        hv = h.tolist()
        tu = hv[wire.H_TIME_LO] | (hv[wire.H_TIME_HI] << 32)
        fl = self.f.tolist()
        if self.state:
            iv = self.i.tolist()
            m = self.cls(tu, fl[0:4], fl[4], fl[5], fl[6], iv[wire.I_LAT], iv[wire.I_LON],
                         iv[wire.I_ALT], iv[wire.I_VX], iv[wire.I_VY], iv[wire.I_VZ],
                         iv[wire.I_IND_AIRSPEED], iv[wire.I_TRUE_AIRSPEED], iv[wire.I_XACC],
                         iv[wire.I_YACC], iv[wire.I_ZACC])
        else:
            m = self.cls(tu, fl, hv[wire.H_MODE],
                         hv[wire.H_FLAGS_LO] | (hv[wire.H_FLAGS_HI] << 32))
        m._signed = False
        m._msgbuf = bytearray(data)
        m._payload = m._msgbuf[6:n - 2]
        m._crc = hv[wire.H_CRC]
        m._header = mavlink.MAVLink_header(self.msgid, 0, hv[wire.H_COMPAT], hv[wire.H_LEN],
                                           hv[wire.H_SEQ], hv[wire.H_SYS], hv[wire.H_COMP])
        return m


# the two messages of every lockstep step
SIM_CODECS = {c.id: FastCodec(c) for c in (mavlink.MAVLink_hil_state_quaternion_message,
                                            mavlink.MAVLink_hil_actuator_controls_message)}
# QUADFTC_SIM_CODEC=pymavlink: pymavlink for everything (benchmarks measure both in one run)
FAST = os.environ.get("QUADFTC_SIM_CODEC", "fast") != "pymavlink"


def decode_sim(data: bytes):
    """A datagram holding one of the sim link's per-step messages -> its message, else None."""
    if len(data) < wire.MAV_HEADER_LEN:
        return None
    codec = SIM_CODECS.get(data[7] | (data[8] << 8) | (data[9] << 16))
    return None if codec is None else codec.decode(data)


# -- PX4's simulator link over TCP: the frames core.wire.take_frames read from the stream ------
class StreamMessage:
    """A frame ``core.wire.take_frames`` read, as the handlers read a pymavlink message: the
    fields by name, ``get_type``, ``get_msgId``, the sender's ids. Only what the simulator
    link's handlers use (they take pymavlink's own messages from the general path alike)."""

    __slots__ = ("_src",)
    NAME = ""
    MSGID = -1

    def get_type(self) -> str:
        return self.NAME

    def get_msgId(self) -> int:
        return self.MSGID

    def get_srcSystem(self) -> int:
        return self._src[0]

    def get_srcComponent(self) -> int:
        return self._src[1]


class HilSensor(StreamMessage):
    __slots__ = ("time_usec", "xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro", "xmag", "ymag",
                 "zmag", "abs_pressure", "diff_pressure", "pressure_alt", "temperature",
                 "fields_updated", "id")
    NAME, MSGID = "HIL_SENSOR", wire.HIL_SENSOR_ID

    def __init__(self, tu, src, v, i):
        self.time_usec, self._src = tu, src
        (self.xacc, self.yacc, self.zacc, self.xgyro, self.ygyro, self.zgyro, self.xmag,
         self.ymag, self.zmag, self.abs_pressure, self.diff_pressure, self.pressure_alt,
         self.temperature) = v[:wire.N_SENSOR_FLOATS]
        self.fields_updated, self.id = i[0], i[1]


class HilGps(StreamMessage):
    __slots__ = ("time_usec", "fix_type", "lat", "lon", "alt", "eph", "epv", "vel", "vn", "ve",
                 "vd", "cog", "satellites_visible", "id", "yaw")
    NAME, MSGID = "HIL_GPS", wire.HIL_GPS_ID

    def __init__(self, tu, src, v, i):
        self.time_usec, self._src = tu, src
        (self.fix_type, self.lat, self.lon, self.alt, self.eph, self.epv, self.vel, self.vn,
         self.ve, self.vd, self.cog, self.satellites_visible, self.id,
         self.yaw) = i[:wire.N_GPS_FIELDS]


class HilStateQuaternion(StreamMessage):
    __slots__ = ("time_usec", "attitude_quaternion", "rollspeed", "pitchspeed", "yawspeed",
                 "lat", "lon", "alt", "vx", "vy", "vz", "ind_airspeed", "true_airspeed", "xacc",
                 "yacc", "zacc")
    NAME, MSGID = "HIL_STATE_QUATERNION", wire.HIL_STATE_QUATERNION_ID

    def __init__(self, tu, src, v, i):
        self.time_usec, self._src = tu, src
        self.attitude_quaternion = v[0:4]
        self.rollspeed, self.pitchspeed, self.yawspeed = v[4:7]
        (self.lat, self.lon, self.alt, self.vx, self.vy, self.vz, self.zacc, self.xacc,
         self.yacc, self.ind_airspeed, self.true_airspeed) = i[:wire.N_INTS]


class HilActuatorControls(StreamMessage):
    __slots__ = ("time_usec", "controls", "mode", "flags")
    NAME, MSGID = "HIL_ACTUATOR_CONTROLS", wire.HIL_ACTUATOR_CONTROLS_ID

    def __init__(self, tu, src, v, i):
        self.time_usec, self._src = tu, src
        self.controls = v[:16]
        self.mode, self.flags = i[0], i[1] & _U64


STREAM_MESSAGES = {c.MSGID: c for c in (HilSensor, HilGps, HilStateQuaternion,
                                         HilActuatorControls)}
