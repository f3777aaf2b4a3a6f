"""link/fastmav.py and the compiled frames under it (core/wire.py): the sim link's per-step
frames are byte for byte pymavlink's, both ways."""
import random

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from quadftc_sitl.link.fastmav import SIM_CODECS, decode_sim
from quadftc_sitl.link.transport import new_mav

HSQ = M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
HAC = M.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS


def _f32(x):
    import struct
    return struct.unpack("<f", struct.pack("<f", x))[0]


def random_args(msgid, rng, zeros=False):
    def z(v):
        return 0 if zeros else v
    if msgid == HSQ:
        return (z(rng.randrange(2**63)), [z(_f32(rng.uniform(-1, 1))) for _ in range(4)],
                *(z(_f32(rng.uniform(-5, 5))) for _ in range(3)),
                *(z(rng.randrange(-2**31, 2**31)) for _ in range(3)),
                *(z(rng.randrange(-2**15, 2**15)) for _ in range(3)),
                *(z(rng.randrange(2**16)) for _ in range(2)),
                *(z(rng.randrange(-2**15, 2**15)) for _ in range(3)))
    ctl = [z(_f32(rng.random())) for _ in range(4)] + [0.0] * 12
    return (z(rng.randrange(2**63)), ctl, z(rng.randrange(256)), z(rng.randrange(2**63)))


@pytest.mark.parametrize("msgid", [HSQ, HAC])
def test_pack_is_pymavlinks_bytes_and_parses(msgid):
    rng = random.Random(msgid)
    codec = SIM_CODECS[msgid]
    for i in range(300):
        args = random_args(msgid, rng, zeros=i < 3)
        sysid, compid, seq = rng.randrange(256), rng.randrange(256), i & 255
        mav = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        mav.seq = seq
        ref = bytes(codec.cls(*args).pack(mav))
        mine = codec.pack(seq, sysid, compid, args)
        assert mine == ref
        # and pymavlink's parser reads it back
        (m,) = new_mav(1, 1).parse_buffer(mine)
        assert m.get_msgId() == msgid and m.get_seq() == seq and m.get_srcSystem() == sysid


@pytest.mark.parametrize("msgid", [HSQ, HAC])
def test_decode_equals_pymavlink_parser(msgid):
    rng = random.Random(msgid + 1)
    codec = SIM_CODECS[msgid]
    for i in range(300):
        args = random_args(msgid, rng, zeros=i < 3)
        mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
        mav.seq = i & 255
        frame = bytes(codec.cls(*args).pack(mav))
        (ref,) = new_mav(1, 1).parse_buffer(frame)
        m = decode_sim(frame)
        assert type(m) is type(ref)
        assert m.to_dict() == ref.to_dict()
        assert m.get_msgbuf() == ref.get_msgbuf() and m.get_crc() == ref.get_crc()
        assert m.get_payload() == ref.get_payload()
        assert vars(m.get_header()) == vars(ref.get_header())
        assert m.get_signed() == ref.get_signed() is False


def test_decode_declines_what_it_does_not_handle():
    rng = random.Random(7)
    args = random_args(HSQ, rng)
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    good = bytes(M.MAVLink_hil_state_quaternion_message(*args).pack(mav))
    assert decode_sim(good) is not None
    bad_crc = good[:-1] + bytes([good[-1] ^ 1])
    v1 = bytes(M.MAVLink_heartbeat_message(1, 2, 3, 4, 5, 3).pack(mav, force_mavlink1=True))
    other = bytes(M.MAVLink_heartbeat_message(1, 2, 3, 4, 5, 3).pack(mav))
    for data in (b"", good[:11], good[:-1], good + good, bad_crc, v1, other,
                 good[:2] + b"\x01" + good[3:]):   # signed flag
        assert decode_sim(data) is None
    signed = M.MAVLink(None, srcSystem=1, srcComponent=1)
    signed.signing.secret_key = bytes(32)
    signed.signing.sign_outgoing = True
    signed.signing.link_id = 0
    signed.signing.timestamp = 1
    assert decode_sim(bytes(M.MAVLink_hil_state_quaternion_message(*args).pack(signed))) is None


# -- the compiled frames themselves (core/wire.py), which FastCodec and the nodes' fast paths call
def _frame_of(msg, seq=7, sysid=1, compid=191):
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    mav.seq = seq
    return bytes(msg.pack(mav))


def test_compiled_parse_zero_extends_truncated_payloads_and_checks_everything():
    from quadftc_sitl.core import wire
    buf, pay = np.zeros(wire.MAV_MAX_FRAME, np.uint8), np.zeros(256, np.uint8)
    h, c = np.zeros(wire.N_HDR, np.int64), np.zeros(16)
    # controls all zero after the first motor, mode 0: MAVLink 2 cuts the payload to its
    # last non-zero byte (flags 0, so 8 + 8 + 4 bytes); the reader puts the zeros back
    frame = _frame_of(M.MAVLink_hil_actuator_controls_message(2**40 + 3, [0.25] + [0.0] * 15,
                                                              0, 0))
    assert frame[1] < wire.HIL_ACTUATOR_CONTROLS_LEN
    pay[:] = 0xAA   # what a previous, longer frame left there
    c[:] = 9.0
    buf[:len(frame)] = np.frombuffer(frame, np.uint8)
    assert wire.parse_controls_frame(buf, len(frame), pay, h, c)
    assert c.tolist() == [0.25] + [0.0] * 15 and h[wire.H_MODE] == 0
    assert (h[wire.H_TIME_HI] << 32 | h[wire.H_TIME_LO]) == 2**40 + 3
    assert (h[wire.H_SEQ], h[wire.H_SYS], h[wire.H_COMP], h[wire.H_LEN]) == (7, 1, 191,
                                                                            frame[1])
    assert wire.frame_time_is(h, 2**40 + 3) and not wire.frame_time_is(h, 3)

    def parses(data):
        b = np.zeros(max(len(data), wire.MAV_MAX_FRAME), np.uint8)
        b[:len(data)] = np.frombuffer(data, np.uint8)
        return wire.parse_controls_frame(b, len(data), pay, h, c)

    assert parses(frame)
    signed = frame[:2] + b"\x01" + frame[3:]
    bad_crc = frame[:-1] + bytes([frame[-1] ^ 1])
    bad_len = frame[:1] + bytes([frame[1] + 1]) + frame[2:]
    state = _frame_of(M.MAVLink_hil_state_quaternion_message(1, [1, 0, 0, 0], *[0] * 14))
    v1 = bytes(M.MAVLink_hil_actuator_controls_message(1, [0.5] * 16, 0, 0).pack(
        M.MAVLink(None, 1, 1), force_mavlink1=True))
    for data in (b"", frame[:12], frame[:-1], frame + frame, signed, bad_crc, bad_len, state,
                 v1):
        assert not parses(data)


def test_compiled_frames_run_as_plain_python_too():
    """The same frame functions under NUMBA_DISABLE_JIT=1 (another process): pymavlink's
    bytes for both messages, and read back."""
    import os
    import subprocess
    import sys
    script = """
import random, struct, numpy as np
from pymavlink.dialects.v20 import common as M
from quadftc_sitl.core import wire
rng = random.Random(3)
f32 = lambda x: struct.unpack("<f", struct.pack("<f", x))[0]
buf, pay, h = np.zeros(300, np.uint8), np.zeros(256, np.uint8), np.zeros(wire.N_HDR, np.int64)
for k in range(20):
    f = np.array([f32(rng.uniform(-1, 1)) for _ in range(7)])
    i = np.array([rng.randrange(-2**31, 2**31) for _ in range(3)]
                 + [rng.randrange(-2**15, 2**15) for _ in range(6)]
                 + [rng.randrange(2**16) for _ in range(2)], dtype=np.int64)
    n = wire.pack_state_frame(buf, pay, k, 1, 1, 1000 * k, f, i)
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1); mav.seq = k
    ref = M.MAVLink_hil_state_quaternion_message(1000 * k, list(f[:4]), f[4], f[5], f[6],
        *i[:6].tolist(), i[9], i[10], i[7], i[8], i[6]).pack(mav)
    assert bytes(buf[:n]) == bytes(ref)
    f2, i2 = np.zeros(7), np.zeros(wire.N_INTS, np.int64)
    assert wire.parse_state_frame(buf, n, pay, h, f2, i2)
    assert (f2 == f).all() and (i2 == i).all()
    c = np.array([f32(rng.random()) for _ in range(16)])
    n = wire.pack_controls_frame(buf, pay, k, 1, 191, 1000 * k, c, 129, 1)
    mav = M.MAVLink(None, srcSystem=1, srcComponent=191); mav.seq = k
    assert bytes(buf[:n]) == bytes(M.MAVLink_hil_actuator_controls_message(
        1000 * k, list(c), 129, 1).pack(mav))
    c2 = np.zeros(16)
    assert wire.parse_controls_frame(buf, n, pay, h, c2) and (c2 == c).all()
print("ok")
"""
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    r = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0 and r.stdout.strip() == "ok", r.stderr
