"""recording.recorder.JsonRow: the controller-internals row written with a template is the
very bytes FlightRecorder.json writes for the same dict (and NaN/inf still become null)."""
import json
import math
import random

from mcap.reader import make_reader

from quadftc_sitl.recording.recorder import _DUMPS, FlightRecorder, JsonRow

LAYOUT = [("t_s", None), ("attitude", 3), ("thrust", None), ("motors", 4), ("k_hat", 1)]


def _values(rng):
    pick = [0.0, -0.0, 1.0, 1e-300, -2.5e17, 5e-324, 1 / 3, 0.1 + 0.2]
    return tuple(rng.choice(pick) if rng.random() < 0.3 else rng.uniform(-1e3, 1e3) * 10 **
                 rng.randint(-8, 8) for _ in range(10))


def test_template_bytes_equal_json_dumps():
    row = JsonRow(LAYOUT)
    rng = random.Random(3)
    for _ in range(2000):
        v = _values(rng)
        d = row.as_dict(v)
        assert list(d) == ["t_s", "attitude", "thrust", "motors", "k_hat"]
        assert isinstance(d["t_s"], float) and d["k_hat"] == [v[9]]
        assert row.encode(v) == _DUMPS(d).encode()


def test_every_exponent_and_notation_boundary_as_json_writes_it():
    """orjson writes the floats; where its notation is not Python's (exponents, 1e-5 <= |x| <
    1e-4) the row must still be json's bytes: random bit patterns (every exponent), the
    decades and their neighbours on both sides of every notation switch."""
    import struct
    row = JsonRow([("a", None), ("b", 3)])
    rng = random.Random(7)
    xs = []
    for _ in range(20000):
        x = struct.unpack("<d", rng.getrandbits(64).to_bytes(8, "little"))[0]
        if math.isfinite(x):
            xs.append(x)
    for e in range(-324, 309):
        for m in ("1", "9.999999999999999", "1.0000000000000002", "5", "1.2345678901234567"):
            x = float(f"{m}e{e}")
            if math.isfinite(x):
                xs += [x, -x, math.nextafter(x, 0.0), math.nextafter(x, math.inf)]
    xs += [0.0, -0.0, 5e-324, 1e16, 9999999999999998.0, 1e-4, 1e-5, 0.00009999999999999999]
    for i in range(0, len(xs) - 3, 4):
        v = tuple(xs[i:i + 4])
        got = row.encode(v)
        if got is None:   # the sum overflowed: the json() path, which writes these bytes
            assert not math.isfinite(sum(v)), v
        else:
            assert got == _DUMPS(row.as_dict(v)).encode(), v


def test_nonfinite_rows_take_the_json_path(tmp_path):
    row = JsonRow(LAYOUT)
    good = tuple(float(i) for i in range(10))
    bad = (math.nan,) + good[1:]
    inf = good[:4] + (math.inf,) + good[5:]
    assert row.encode(bad) is None and row.encode(inf) is None
    path = tmp_path / "rows.mcap"
    rec = FlightRecorder(path)
    for i, v in enumerate((good, bad, inf)):
        rec.json_row("/controller/internals", row, v, i)
        rec.json("/ref", row.as_dict(v), i)
    rec.close()
    with open(path, "rb") as f:
        got = {}
        for _, ch, msg in make_reader(f).iter_messages():
            got.setdefault(ch.topic, []).append(msg.data)
    assert got["/controller/internals"] == got["/ref"]
    assert json.loads(got["/ref"][1])["t_s"] is None
