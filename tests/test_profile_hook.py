"""QUADFTC_PROFILE (link/node.run_loop): each node of a real lockstep flight writes the cProfile
statistics of its flight loop, which tools/bench.py --only profile splits per step."""
import pstats

from quadftc_sitl.app.run import run_flights

STEPS = 400


def test_each_node_profiles_its_loop(tmp_path, monkeypatch):
    prof = tmp_path / "prof"
    prof.mkdir()
    monkeypatch.setenv("QUADFTC_PROFILE", str(prof))
    run_flights("nominal", ["smc"], out=str(tmp_path / "out"), gcs="none", quiet=True,
                progress=False, report=False, record="off", steps=STEPS)
    files = {f.name.split("-")[0]: f for f in prof.glob("*.pstats")}
    assert set(files) == {"vehicle", "controller"}, sorted(prof.iterdir())
    for name, f in files.items():
        st = pstats.Stats(str(f)).stats
        sends = sum(nc for (_f, _l, fn), (_cc, nc, *_r) in st.items()
                    if "'sendto' of '_socket.socket'" in fn)
        # one HIL_STATE_QUATERNION (vehicle) or HIL_ACTUATOR_CONTROLS (controller) a step, at
        # least: the loop was profiled, not the start (whose imports would dominate)
        assert sends >= STEPS, (name, sends)
        assert not any(fn in ("assemble_plant", "assemble_controller", "ensure_compiled")
                       for (_f, _l, fn) in st), name   # the node's start is not in it


def test_no_profile_without_the_variable(tmp_path, monkeypatch):
    monkeypatch.delenv("QUADFTC_PROFILE", raising=False)
    run_flights("nominal", ["smc"], out=str(tmp_path / "out"), gcs="none", quiet=True,
                progress=False, report=False, record="off", steps=50)
    assert not list(tmp_path.rglob("*.pstats"))
