"""The rigid-body plant (core/rigid_body.py, ``[plant] model = "rigid_body"``) flies: in
process (the compiled whole-flight loop equals the per-step functions the two SITL processes
call, to the bit), over the lockstep UDP link between real processes (equal to the in-process
flight to the bit), and its wire state is the true quaternion and body rates in NED/FRD."""
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from _sitl import scenario_text
from quadftc_sitl import sim
from quadftc_sitl.config import ConfigError
from quadftc_sitl.controllers.closedloop import flight_arrays
from quadftc_sitl.core.plant import Plant
from quadftc_sitl.core.rigid_body import QW, QZ, WP, WR
from quadftc_sitl.app.run import run_flights
from quadftc_sitl.scenario import DEFAULT_SCENARIO, load_scenario
from quadftc_sitl.vehicle_file import DEFAULT_VEHICLE, load_vehicle


ROOT = Path(__file__).resolve().parents[1]


def _rigid(sc):
    return replace(sc, vehicle=replace(sc.vehicle, plant_model="rigid_body"))


@pytest.mark.parametrize("law", ["nn_anftsmc", "smc"])
def test_compiled_loop_equals_the_link_steps(law):
    sc = _rigid(load_scenario(DEFAULT_SCENARIO))
    n = 1500
    log = _assert_compiled_equals_steps(sc, law, "tuned", n)
    # it holds the attitude as on Eq. 8 (scenario 2's reference, 1.5 s), and is another plant
    paper = sim.simulate(load_scenario(DEFAULT_SCENARIO), law, steps=n)
    assert np.max(np.abs(log.error[500:])) < 0.01
    assert 1e-7 < np.max(np.abs(log.attitude - paper.attitude)) < 0.01


@pytest.mark.parametrize("law", ["nn_anftsmc", "smc"])
def test_compiled_loop_flies_the_rotor_speed_map(law):
    """Gazebo's Iris (``command = "speed"``: the motor channel is rotor speed, u = ω², with
    spin-up/down lag and the lag compensator) in the compiled loop equals the per-step
    functions the SITL processes call, to the bit (it used to fly the slow Python loop)."""
    sc = replace(load_scenario(DEFAULT_SCENARIO),
                 vehicle=load_vehicle(ROOT / "vehicles" / "gazebo_iris.toml"))
    assert sc.vehicle.command_map == "speed"
    log = _assert_compiled_equals_steps(sc, law, "tuned_iris", 1500)
    assert np.max(np.abs(log.error[500:])) < 0.01
    lo, hi = sc.vehicle.u_min, sc.vehicle.u_max
    assert np.all((log.motors >= lo) & (log.motors <= hi))
    assert np.ptp(log.motors) > 0.01 * (hi - lo)     # the motors are commanded, not held


def _assert_compiled_equals_steps(sc, law, preset, n):
    log = sim.simulate(sc, law, preset, steps=n)
    fc = sim.assemble_controller(sc, law, preset)
    plant = sim.assemble_plant(sc)
    out = flight_arrays(n, len(fc.law.INTERNALS))
    assert sim._python_loop(sc, fc, plant, n, out, None) == n
    assert np.array_equal(log.attitude, out.attitude[:n])
    assert np.array_equal(log.motors, out.motors[:n])
    for i, k in enumerate(fc.law.INTERNALS):
        assert np.array_equal(log.internals[k], out.internals[:n, i]), k
    return log


def test_wire_carries_true_quaternion_and_body_rates():
    """HIL_STATE_QUATERNION of the rigid body: q_NED = (w, x, -y, -z) of the plant's own
    quaternion and the FRD body rates (p, -q, -r), at float32, not made from Euler angles."""
    v = replace(load_vehicle(DEFAULT_VEHICLE), plant_model="rigid_body")
    p = Plant(v, 0.001, initial_attitude=(0.3, -0.2, 0.5))
    u = np.full(4, v.hover_u)
    u[0] += 40.0
    u[3] -= 25.0
    for _ in range(300):
        p.step(u.tolist())
    rb = p.arrays.rb
    q = rb[QW:QZ + 1]
    assert abs(np.linalg.norm(q) - 1.0) < 1e-12
    h = p.hil_state()
    want = np.float32([q[0], q[1], -q[2], -q[3]]).astype(float)
    assert tuple(h.attitude_quaternion) == tuple(want)
    pqr = rb[WP:WR + 1]
    assert abs(pqr).min() > 1e-3                 # every rate non-zero: the signs are seen
    assert (h.rollspeed, h.pitchspeed, h.yawspeed) == tuple(
        float(np.float32(x)) for x in (pqr[0], -pqr[1], -pqr[2]))
    assert p.quaternion_ned == (q[0], q[1], -q[2], -q[3])


def test_plant_file_keys(tmp_path):
    """[plant] in a vehicle or scenario file, checked strictly."""
    text = DEFAULT_VEHICLE.read_text()
    f = tmp_path / "v.toml"
    assert load_vehicle(DEFAULT_VEHICLE).plant_model == "paper"
    f.write_text(text + '\n[plant]\nmodel = "rigid_body"\n')
    assert load_vehicle(f).plant_model == "rigid_body"
    for bad, what in (('model = "euler"', "plant.model"), ('model = 1', "plant.model"),
                      ('modle = "rigid_body"', "plant.modle")):
        f.write_text(text + f"\n[plant]\n{bad}\n")
        with pytest.raises(ConfigError, match=what.replace(".", r"\.")):
            load_vehicle(f)
    # what only the rigid body models is refused on Eq. 8
    f.write_text(text.replace("[rotor]\n", "[rotor]\ntime_constant_up_s = 0.01\n"))
    with pytest.raises(ConfigError, match="time_constant_up_s"):
        load_vehicle(f)
    f.write_text(text.replace("[inertia]\n", "[inertia]\nixy_kg_m2 = 1e-5\n"))
    with pytest.raises(ConfigError, match="ixy_kg_m2"):
        load_vehicle(f)
    f.write_text(text.replace("[inertia]\n", "[inertia]\nixy_kg_m2 = 1e-5\n")
                 .replace("[rotor]\n", "[rotor]\ntime_constant_up_s = 0.01\n"
                          "time_constant_down_s = 0.02\n") + '\n[plant]\nmodel = "rigid_body"\n')
    v = load_vehicle(f)
    assert v.inertia_products_kg_m2 == (1e-5, 0.0, 0.0)
    assert v.rotor_time_constants_s() == (0.01, 0.02)
    # a scenario's [plant] overrides the vehicle file's
    s = tmp_path / "s.toml"
    s.write_text(scenario_text("robust", 1.0)
                 + '\n[plant]\nmodel = "rigid_body"\n')
    assert load_scenario(s).vehicle.plant_model == "rigid_body"
    assert load_scenario(s).plant_vehicle().plant_model == "rigid_body"
    s.write_text(scenario_text("robust", 1.0)
                 + '\n[plant]\nmodel = "rigid"\n')
    with pytest.raises(ConfigError, match="plant.model"):
        load_scenario(s)


@pytest.mark.slow
def test_lockstep_link_equals_in_process(tmp_path):
    """Two real processes over UDP on 127.0.0.1 in lockstep fly the rigid body to the bit as the
    in-process loop does (a fault at 0.5 s; the scenario's [plant] picks the model)."""
    path = tmp_path / "rigid.toml"
    path.write_text(scenario_text("robust", 1.0) + '\n[plant]\nmodel = "rigid_body"\n')
    sc = load_scenario(path)
    assert sc.vehicle.plant_model == "rigid_body"
    r = run_flights(str(path), ["nn_anftsmc"], out=str(tmp_path / "f"), gcs="none", quiet=True,
                    progress=False, report=False)
    log = r["logs"]["nn_anftsmc"]
    ref = sim.simulate(sc, "nn_anftsmc")
    assert log.attitude.shape == ref.attitude.shape == (1000, 3)
    assert np.array_equal(log.attitude, ref.attitude)
    assert np.array_equal(log.motors, ref.motors)
    assert np.array_equal(log.losses, ref.losses)
    paper = sim.simulate(replace(sc, vehicle=replace(sc.vehicle, plant_model="paper")),
                         "nn_anftsmc")
    assert np.max(np.abs(paper.attitude - ref.attitude)) > 1e-7


@pytest.mark.parametrize("state", ["estimate", "truth"])
@pytest.mark.slow
def test_px4_protocol_over_tcp_flies_the_rigid_body(tmp_path, state):
    """PX4's simulator protocol (real processes, TCP on 127.0.0.1) on PX4's SIH airframe flown
    as a rigid body: the autopilot's law gets Euler-angle rates from the gyro's body rates (on
    the estimator) or from HIL_STATE_QUATERNION's (on the truth), and holds the reference."""
    from test_px4_link import SCENARIO as PX4_SCENARIO, _att, _fly_to
    s = tmp_path / "sih_rigid.toml"
    sih = DEFAULT_VEHICLE.parent / "px4_sih_quadx.toml"
    s.write_text(PX4_SCENARIO.format(vehicle=sih.as_posix()) + '\n[plant]\nmodel = "rigid_body"\n')
    a = _fly_to(s, 1.0, "--state", state, "--preset", "tuned_sih")   # SIH's own gains
    for x, ref in zip(_att(a)[:3], (0.1176, -0.1348, -0.0753)):
        assert abs(x - ref) < 0.05, (_att(a), ref)


FLY_PLAIN = """
import sys
from dataclasses import replace
import numpy as np
from quadftc_sitl.scenario import DEFAULT_SCENARIO, load_scenario
from quadftc_sitl.sim import simulate
sc = load_scenario(DEFAULT_SCENARIO)
sc = replace(sc, vehicle=replace(sc.vehicle, plant_model="rigid_body",
                                 rotor_time_constant_up_s=0.01, rotor_time_constant_down_s=0.02))
log = simulate(sc, "smc", steps=int(sys.argv[1]))
np.save(sys.argv[2], np.concatenate([log.attitude, log.motors], axis=1))
"""


@pytest.mark.slow
def test_compiled_equals_plain_python(tmp_path):
    """The rigid body (with its rotor lag up and down) compiled and under NUMBA_DISABLE_JIT=1
    in another process: one source, the same flight (to 1e-9 rad: compiled math may round the
    last bit differently)."""
    import os
    import subprocess
    import sys
    out = tmp_path / "plain.npy"
    env = dict(os.environ, NUMBA_DISABLE_JIT="1")
    n = 800
    r = subprocess.run([sys.executable, "-c", FLY_PLAIN, str(n), str(out)], env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    plain = np.load(out)
    sc = load_scenario(DEFAULT_SCENARIO)
    sc = replace(sc, vehicle=replace(sc.vehicle, plant_model="rigid_body",
                                     rotor_time_constant_up_s=0.01,
                                     rotor_time_constant_down_s=0.02))
    log = sim.simulate(sc, "smc", steps=n)
    assert plain.shape == (n, 7)
    assert np.max(np.abs(plain[:, :3] - log.attitude)) <= 1e-9
    assert np.max(np.abs(plain[:, 3:] - log.motors)) <= 1e-6


def test_campaign_scenario_file_keeps_the_plant(tmp_path):
    """A scenario written back by the campaign (``campaign.spec.scenario_toml``: 'campaign
    scenario', the stored base) keeps a [plant] the base scenario set."""
    from quadftc_sitl.campaign.spec import scenario_toml
    s = tmp_path / "s.toml"
    s.write_text(scenario_text("robust", 1.0)
                 + '\n[plant]\nmodel = "rigid_body"\n')
    sc = load_scenario(s)
    out = tmp_path / "back.toml"
    out.write_text(scenario_toml(sc, DEFAULT_VEHICLE.as_posix()))
    back = load_scenario(out)
    assert back.vehicle == sc.vehicle and back.vehicle.plant_model == "rigid_body"
