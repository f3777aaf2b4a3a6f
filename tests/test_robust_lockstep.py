"""Lockstep under a misbehaving network (real processes, real UDP on 127.0.0.1): a seeded
impairment drops, duplicates and reorders sim-link datagrams in both directions, the re-send
timeout (2 ms here) recovers, and the flight is IDENTICAL to the unimpaired one (tolerance 0);
the recording still holds every frame each process counted. A ground station that is not there
(udpout to a closed port) changes nothing either."""
import numpy as np
import pytest

from _sitl import (assert_recording_complete, assert_same_flight, free_udp_port, stats_of,
                     write_scenario)
from quadftc_sitl.link.options import LinkOptions
from quadftc_sitl.app.run import run_flights

pytestmark = pytest.mark.slow

LAW = "nn_anftsmc"


@pytest.fixture(scope="module")
def clean(tmp_path_factory):
    d = tmp_path_factory.mktemp("robust_lockstep")
    path = write_scenario(d)
    r = run_flights(str(path), [LAW], out=str(d / "clean"), gcs="none", quiet=True,
                    progress=False, report=False)
    return d, path, r


def test_impaired_lockstep_is_identical(clean):
    d, path, ref = clean
    spec = "loss=0.1,dup=0.02,reorder=0.02,seed=1"
    r = run_flights(str(path), [LAW], out=str(d / "impaired"), gcs="none", quiet=True,
                    progress=False, report=False,
                    link_options=LinkOptions(impair=spec, timeout_ms=2.0))
    assert_same_flight(ref["logs"][LAW], r["logs"][LAW])
    mcap = r["results"][LAW]["mcap"]
    st = stats_of(mcap)
    v, c = st["vehicle"], st["controller"]
    assert v["steps"] == c["steps"] == 1000
    # the impairment really acted, both ways, at about the rates asked for
    for proc in (v, c):
        imp = proc["impair"]
        assert imp["offered"] >= 1000
        assert 0.06 < imp["dropped"] / imp["offered"] < 0.14, imp
        assert imp["duplicated"] > 0 and imp["reordered"] > 0, imp
    assert v["resends"] > 50                     # the losses were recovered by re-sending
    assert c["repeats"] > 0                      # ... answered from the cache, law not stepped
    assert v["handler_errors"] == c["handler_errors"] == 0
    assert v["refused"] == 0
    assert_recording_complete(mcap)
    md = st.get("run", {})
    assert md.get("sim_s") == 1.0


def test_ground_station_gone_changes_nothing(clean):
    d, path, ref = clean
    port = free_udp_port()   # nobody listens: every send gets an ICMP port unreachable
    r = run_flights(str(path), [LAW], out=str(d / "nogcs"), gcs=f"udpout:127.0.0.1:{port}",
                    quiet=True, progress=False, report=False)
    assert_same_flight(ref["logs"][LAW], r["logs"][LAW])
    st = stats_of(r["results"][LAW]["mcap"])
    assert st["exit_codes"] == {"vehicle": 0, "controller": 0}
    assert st["vehicle"]["counts"].get("gcs/tx", 0) > 0   # it kept sending, unbothered
    assert np.isfinite(r["logs"][LAW].attitude).all()


@pytest.mark.parametrize("side", ["vehicle", "controller"])
def test_impaired_one_side_the_other_on_its_compiled_path(clean, side):
    """Only one side's sends impaired: the other side stays on its one-compiled-call path
    (link/simlink.py HalfSteps, link/controller_node.py FrameSteps) and must hand every
    duplicated, reordered or late frame to the general path (a repeated state answered from
    the cache, a stale answer counted): the flight is still identical, the recording whole."""
    d, path, ref = clean
    r = run_flights(str(path), [LAW], out=str(d / f"impaired-{side}"), gcs="none", quiet=True,
                    progress=False, report=False,
                    link_options=LinkOptions(impair="loss=0.1,dup=0.05,reorder=0.05,seed=2",
                                             timeout_ms=2.0, impair_side=side))
    assert_same_flight(ref["logs"][LAW], r["logs"][LAW])
    mcap = r["results"][LAW]["mcap"]
    st = stats_of(mcap)
    v, c = st["vehicle"], st["controller"]
    assert v["steps"] == c["steps"] == 1000
    impaired, other = (v, c) if side == "vehicle" else (c, v)
    assert impaired["impair"]["duplicated"] > 0 and other["impair"] is None
    if side == "vehicle":
        assert c["repeats"] > 0 or c["stale_states"] > 0   # duplicates reached the controller
    else:
        assert v["stale"] > 0                                # duplicated answers, counted
    assert v["handler_errors"] == c["handler_errors"] == 0 and v["refused"] == 0
    assert_recording_complete(mcap)
