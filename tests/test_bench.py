"""tools/bench.py --quick produces every figure (not how fast: that is the benchmark's job)."""
import json
import subprocess
import sys

import pytest

pytestmark = [pytest.mark.slow, pytest.mark.external_client]


def test_bench_quick_produces_every_figure(root, tmp_path):
    out = tmp_path / "bench.json"
    p = subprocess.run([sys.executable, str(root / "tools" / "bench.py"), "--quick", "--json",
                        str(out)], capture_output=True, text=True, timeout=840, cwd=tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    res = json.loads(out.read_text())
    # 1 raw UDP round trip, blocking and spinning
    for k in ("raw_udp", "raw_udp_spin"):
        assert res[k]["round_trips_per_s"] > 0 and res[k]["us_per_round_trip"] > 0
    # 2, 3 lockstep with and without recording, and the one-change-back flights
    flights = [res["lockstep_recorded"], res["lockstep_unrecorded"]]
    for k in ("ab_pymavlink", "ab_full", "ab_nospin"):
        flights += [res[k]["before"], res[k]["now"]]
    for x in flights:
        assert x["steps_per_s"] > 0 and x["real_time_factor"] > 0 and not x["errors"], x
        assert x["resends"] is not None
    assert res["lockstep_unrecorded"]["record"] == "off"
    assert res["ab_pymavlink"]["before"]["codec"] == "pymavlink"
    assert res["ab_full"]["before"]["record"] == "full"
    assert res["ab_nospin"]["before"]["spin_us"] == 0
    # 4 in-process, 5 every law
    assert res["in_process"]["steps_per_s"] > 0
    laws = {"nn_anftsmc", "anftsmc", "asmc", "smc", "plant"}
    assert set(res["controller"]) == set(res["compiled"]) == laws
    for v in (*res["controller"].values(), *res["compiled"].values()):
        assert 0 < v["median_us"] <= v["p99_us"]
    # "today" (the pre-change source, extracted from git: absent without the repository's
    # history, which the table then says) and the same source with the JIT off
    if res["baseline"] is not None:
        today = res["today"]
        assert today["in_process"]["steps_per_s"] > 0
        assert {"nn_anftsmc", "anftsmc", "asmc", "smc"} <= set(today["controller"])
        for k in ("lockstep_recorded", "lockstep_unrecorded"):
            assert today[k]["steps_per_s"] > 0 and not today[k]["errors"]
        assert res["compile"]["start_s_today"] > 0
        assert "lockstep SITL + MCAP: today" in p.stdout
    else:
        assert "baseline source not available" in p.stdout
    assert res["jit_off"]["in_process"]["steps_per_s"] > 0
    # 8 process start with a warm cache (the cold compile: full run only)
    assert res["compile"]["start_s"] > 0
    # 6 MCAP throughput, old vs new frame path, report from the recorded flight
    mc = res["mcap"]
    assert mc["write_frames_per_s"] > 0 and mc["read_frames_per_s"] > 0
    assert mc["frame_path_us"]["before"] > 0 and mc["frame_path_us"]["after"] > 0
    assert res["lockstep_recorded"]["report"]["s_per_flight_minute"] > 0
    # 7 peak RSS of every process, memory flatness short vs long
    rss = res["lockstep_recorded"]["peak_rss_mib"]
    assert {"vehicle", "controller", "run (flying + recording)"} <= set(rss)
    assert any(k.startswith("run (") and k != "run (flying + recording)" for k in rss)
    assert all(v > 0 for v in rss.values())
    for k in ("short", "long"):
        assert all(v > 0 for v in res["memory"][k]["peak_rss_mib"].values())
    # 9 real-time pace (a figure, not a verdict on this machine)
    rt = res["realtime"]
    assert rt["pace"] > 0 and rt["sim_s"] > 0 and rt["steps"] == 1000 and rt["overruns"] >= 0
    # 10 Foxglove: well-known channels off/on, live server with one client
    assert res["ab_wellknown"]["before"]["steps_per_s"] > 0
    live = res["ab_live"]["now"]["live"]
    assert "error" not in live["client"], live["client"]   # the client's own words if it failed
    # the server's count of subscriptions and the client's of messages, not a time bound
    assert live["subscriptions"] >= 1 and live["client"]["counts"], live
    # 11 campaigns: local pool and Dask, chunk overhead, memory per worker
    camp = res["campaign"]
    for k in ("local", "dask"):
        assert camp[k]["flights"] > 0 and camp[k]["flights_per_min"] > 0, camp[k]
        assert camp[k]["overhead_s"] > 0 and camp[k]["worker_rss_mib"]
    assert camp["dask_over_local"] > 0
    # 12 the PX4 sensor frame and filter update, compiled, beside the plain-Python ones
    assert res["sensors"]["compiled"] is True
    for k in ("frame", "filter"):
        assert 0 < res["sensors"][k]["median_us"] <= res["sensors"][k]["p99_us"]
    if res.get("sensors_before") is not None:
        assert res["sensors_before"]["compiled"] is False
        assert "plain Python" in p.stdout
    # 13 the rigid-body plant step and flight beside Eq. 8's
    rb = res["rigid_body"]
    for k in ("paper", "rigid_body"):
        assert 0 < rb["compiled"][k]["median_us"] <= rb["compiled"][k]["p99_us"]
        assert 0 < rb["shell"][k]["median_us"] <= rb["shell"][k]["p99_us"]
        assert rb["flight"][k]["real_time_factor"] > 0
    for k in ("px4_sih_quadx", "gazebo_iris"):   # the PX4 airframes as published, beside them
        assert rb["flight"][k]["real_time_factor"] > 0
    # the table has every row and the verdict column
    for label in ("1 raw UDP round trip, spinning", "2 lockstep SITL + MCAP",
                  "3 lockstep SITL, no MCAP", "recording cost", "4 in-process",
                  "5 controller step nn_anftsmc", "6 MCAP write", "6 recorder frame path",
                  "6 report from the MCAP", "7 peak RSS vehicle", "7 memory flat: controller",
                  "9 real-time pace", "5 plant step, compiled", "8 process start, warm cache",
                  "NUMBA_DISABLE_JIT=1", "10 + well-known channels", "10 + --live, one client",
                  "11 campaign, local pool", "11 campaign, Dask", "11 chunk overhead, dask",
                  "12 PX4 sensor frame", "13 plant step, compiled: rigid body",
                  "13 in-process flight on the rigid body",
                  "13 in-process flight: px4_sih_quadx as published",
                  "13 in-process flight: gazebo_iris as published", "met?"):
        assert label in p.stdout, label
