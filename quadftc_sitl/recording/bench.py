"""Cost of :meth:`.recorder.FlightRecorder.frame`, for ``tools/bench.py`` and for tuning.

    python -m quadftc_sitl.recording.bench [N]

:func:`frame_cost_us` records the traffic of a lockstep flight (HIL_STATE_QUATERNION from the
vehicle, HIL_ACTUATOR_CONTROLS back, values changing every step as in a real flight, so the
compression figures mean something) into a temporary MCAP and returns the mean wall time per
``frame()`` call, per message type, plus the file size.  :func:`writer_cost_us` is the
baseline, measured in the same run: the same frames written with ``mcap.writer.Writer``
directly (pymavlink's parser and ``json`` for the decoded copy, as the first recorder did), so
the two figures can be compared on a noisy shared machine.
"""
from __future__ import annotations

import gc
import math
import os
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["flight_frames", "frame_cost_us", "compare"]


def flight_frames(n_steps: int) -> list[tuple[str, str, bytes]]:
    """(link, direction, raw) of ``n_steps`` lockstep steps: one HIL_STATE_QUATERNION
    (vehicle -> controller) and one HIL_ACTUATOR_CONTROLS (controller -> vehicle) per step,
    as the vehicle process records them."""
    from pymavlink.dialects.v20 import common as m

    veh = m.MAVLink(None, srcSystem=1, srcComponent=1)
    ctl = m.MAVLink(None, srcSystem=2, srcComponent=1)
    out = []
    for k in range(n_steps):
        t = k * 1e-3
        r, p, y = 0.2 * math.sin(0.6 * t), 0.15 * math.sin(0.4 * t + 1.0), 0.3 * math.sin(0.25 * t)
        cr, sr, cp, sp, cy, sy = (math.cos(r / 2), math.sin(r / 2), math.cos(p / 2),
                                  math.sin(p / 2), math.cos(y / 2), math.sin(y / 2))
        q = [cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
             cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy]
        hsq = m.MAVLink_hil_state_quaternion_message(
            k * 1000, q, 0.12 * math.cos(0.6 * t), -0.06 * math.cos(0.4 * t), 0.075 * math.cos(0.25 * t),
            473977420 + (k % 7), 85455940 - (k % 5), 498000 + (k % 11), k % 3, -(k % 2), 1, 0, 0, 0, 0,
            -1000 + (k % 13))
        controls = [0.5 + 0.1 * math.sin(t + i) for i in range(4)] + [0.0] * 12
        hac = m.MAVLink_hil_actuator_controls_message(k * 1000, controls, 0, 0)
        out.append(("sim", "rx", bytes(hsq.pack(veh))))
        out.append(("sim", "tx", bytes(hac.pack(ctl))))
    return out


def writer_cost_us(n: int = 20000, repeat: int = 3) -> dict:
    """The baseline: raw frame + pymavlink-decoded JSON per frame through ``mcap.writer.Writer``
    (zstd, its default chunking), mean µs per frame, best of ``repeat``."""
    import json
    from mcap.writer import CompressionType, Writer
    from pymavlink.dialects.v20 import common as m
    from .schemas import message_schema_bytes, message_to_json, schema_name

    frames = flight_frames(max(1, n // 2))
    clock = time.perf_counter_ns
    best = None
    for _ in range(max(1, repeat)):
        with tempfile.TemporaryDirectory() as d:
            path = Path(d) / "base.mcap"
            with open(path, "wb") as fh:
                w = Writer(fh, compression=CompressionType.ZSTD)
                w.start(profile="", library="bench")
                raw_ch, msg_ch = {}, {}
                mav = m.MAVLink(None)
                t0 = clock()
                for i, (link, direction, raw) in enumerate(frames):
                    key = (link, direction)
                    if key not in raw_ch:
                        raw_ch[key] = w.register_channel(f"/{link}/{direction}/raw", "mavlink", 0)
                    w.add_message(raw_ch[key], i * 500_000, raw, 0)
                    for msg in mav.parse_buffer(raw) or []:
                        cls = type(msg)
                        ck = (key, cls.id)
                        if ck not in msg_ch:
                            sid = w.register_schema(schema_name(cls), "jsonschema",
                                                    message_schema_bytes(cls))
                            msg_ch[ck] = w.register_channel(
                                f"/{link}/{direction}/{cls.msgname}", "json", sid)
                        w.add_message(msg_ch[ck], i * 500_000,
                                      json.dumps(message_to_json(msg, True),
                                                 separators=(",", ":")).encode(), 0)
                t_all = clock() - t0
                w.finish()
            res = {"frames": len(frames), "mean_us": t_all / len(frames) / 1e3,
                   "bytes_per_frame": os.path.getsize(path) / len(frames)}
        if best is None or res["mean_us"] < best["mean_us"]:
            best = res
    return best


def frame_cost_us(n: int = 20000, *, repeat: int = 3, **recorder_kw) -> dict:
    """Mean µs per ``frame()`` over ``n`` frames (half HIL_STATE_QUATERNION, half
    HIL_ACTUATOR_CONTROLS), best of ``repeat`` runs; the close (summary/index) is timed apart.

    Returns {"frames", "mean_us", "HIL_STATE_QUATERNION_us", "HIL_ACTUATOR_CONTROLS_us",
    "close_ms", "bytes_per_frame", ...recorder options}.
    """
    from .recorder import FlightRecorder

    frames = flight_frames(max(1, n // 2))
    clock = time.perf_counter_ns
    best: dict | None = None
    for _ in range(max(1, repeat)):
        with tempfile.TemporaryDirectory() as d:
            path = Path(d) / "bench.mcap"
            rec = FlightRecorder(path, **recorder_kw)
            per = {"sim/rx": 0, "sim/tx": 0}
            gc_was = gc.isenabled()
            gc.disable()
            try:
                t_all = clock()
                for i, (link, direction, raw) in enumerate(frames):
                    t0 = clock()
                    rec.frame(link, direction, raw, i * 500_000, 0)
                    per[direction == "rx" and "sim/rx" or "sim/tx"] += clock() - t0
                t_all = clock() - t_all
                t0 = clock()
                rec.close()
                t_close = clock() - t0
            finally:
                if gc_was:
                    gc.enable()
            size = os.path.getsize(path)
            assert rec.internal_errors == 0 and not any(rec.undecodable.values())
        n_each = len(frames) / 2
        res = {
            "frames": len(frames),
            # frame() calls only; the loop's own overhead (perf_counter, indexing) is left out
            "mean_us": (per["sim/rx"] + per["sim/tx"]) / len(frames) / 1e3,
            "loop_mean_us": t_all / len(frames) / 1e3,
            "HIL_STATE_QUATERNION_us": per["sim/rx"] / n_each / 1e3,
            "HIL_ACTUATOR_CONTROLS_us": per["sim/tx"] / n_each / 1e3,
            "close_ms": t_close / 1e6,
            "bytes_per_frame": size / len(frames),
        }
        if best is None or res["mean_us"] < best["mean_us"]:
            best = res
    assert best is not None
    best.update({k: str(v) for k, v in recorder_kw.items()})
    return best


def compare(n: int = 20000, repeat: int = 3) -> dict:
    """``mcap.writer.Writer`` directly (:func:`writer_cost_us`) and the recorder, alternated
    ``repeat`` times in one run (best of each), so a machine that slows down mid-run hits
    both; ``speedup`` = before / after."""
    before = after = None
    for _ in range(max(1, repeat)):
        b = writer_cost_us(n, repeat=1)
        a = frame_cost_us(n, repeat=1)
        before = b if before is None or b["mean_us"] < before["mean_us"] else before
        after = a if after is None or a["mean_us"] < after["mean_us"] else after
    assert before is not None and after is not None
    return {"before": before, "after": after, "speedup": before["mean_us"] / after["mean_us"]}


def _main(argv: list[str]) -> int:
    n = int(argv[0]) if argv else 20000
    res = compare(n)
    b, r = res["before"], res["after"]
    print(f"mcap.Writer mean {b['mean_us']:6.2f} µs/frame  {b['bytes_per_frame']:5.1f} B/frame")
    print(f"recorder    mean {r['mean_us']:6.2f} µs/frame  HIL_STATE_QUATERNION {r['HIL_STATE_QUATERNION_us']:6.2f}"
          f"  HIL_ACTUATOR_CONTROLS {r['HIL_ACTUATOR_CONTROLS_us']:6.2f}  close {r['close_ms']:6.1f} ms"
          f"  {r['bytes_per_frame']:5.1f} B/frame")
    print(f"speedup {res['speedup']:.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
