"""Vehicle and scenario files: the shipped ones load, broken ones are refused by name."""
import numpy as np
import pytest

from quadftc_sitl.config import ConfigError
from quadftc_sitl.sim import simulate
from quadftc_sitl.vehicle_file import load_vehicle
from quadftc_sitl.scenario import load_scenario

GOOD = """
name = "t"
duration_s = 2.0
vehicle = "{vehicle}"
[reference]
roll = {{ amplitude_rad = 0.1, frequency_hz = 0.2 }}
[[fault]]
t_s = 0.5
motor = 4
loss = 0.2
"""


def _write(tmp_path, root, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text.format(vehicle=(root / "vehicles" / "nguyen2020.toml").as_posix()))
    return p


@pytest.mark.parametrize("name", ["nominal", "scenario1", "scenario2", "scenario3"])
def test_shipped_scenarios_load(root, name):
    sc = load_scenario(root / "scenarios" / f"{name}.toml")
    assert sc.duration_s == 100.0 and sc.dt_s == 0.001 and sc.steps == 100_000


def test_fdi_mode_of_a_scenario(tmp_path, root):
    """[fdi] mode: the motor-loss scenarios fly with the supervisor, the paper's without FDI."""
    assert load_scenario(root / "scenarios" / "motor_loss_hover.toml").fdi == "supervise"
    assert load_scenario(root / "scenarios" / "motor_loss_hover_iris.toml").fdi == "supervise"
    assert load_scenario(root / "scenarios" / "scenario2.toml").fdi == "off"
    p = _write(tmp_path, root, GOOD.replace("[[fault]]", "[fdi]\nmode = \"watch\"\n[[fault]]"))
    assert load_scenario(p).fdi == "watch"


def test_paper_scenarios_as_reading_lists_them(root):
    s1 = load_scenario(root / "scenarios" / "scenario1.toml")
    assert [(e.t_s, e.motor, e.loss) for e in s1.faults.events] == [(22, 4, 0.2), (52, 3, 0.25)]
    assert s1.inertia_mismatch == 0 and s1.disturbance.offset_rad_s2 == (0, 0, 0)
    s2 = load_scenario(root / "scenarios" / "scenario2.toml")
    assert s2.faults == s1.faults
    assert s2.inertia_mismatch == pytest.approx(0.1)
    assert s2.disturbance.offset_rad_s2 == (0.1, 0.1, 0.1)
    s3 = load_scenario(root / "scenarios" / "scenario3.toml")
    assert s3.faults.losses_at(30) == (0, 0, 0, 0.4) and s3.faults.losses_at(50) == (0, 0, 0, 0)
    assert s3.faults.losses_at(70) == (0, 0, 0, 0.4) and s3.faults.losses_at(90) == (0, 0, 0, 0)
    assert s3.disturbance.offset_rad_s2 == (0.15, 0.15, 0.15)
    assert s3.plant_vehicle().inertia_kg_m2[0] == pytest.approx(0.0035 * 1.1)


@pytest.mark.parametrize("change,needle", [
    (("motor = 4", "motor = 7"), "fault[0].motor"),
    (("loss = 0.2", "loss = 1.5"), "fault[0].loss"),
    (("loss = 0.2", "loss = -0.2"), "fault[0].loss"),
    (("t_s = 0.5", "t_s = 0.5\nwhen = 3"), "unknown key 'fault[0].when'"),
    (("duration_s = 2.0", "duration_s = 2.0\ndurtion_s = 3"), "unknown key 'durtion_s'"),
    (("roll = {", "rol = {"), "unknown key 'reference.rol'"),
    (("duration_s = 2.0", "duration_s = \"long\""), "duration_s"),
    (("[[fault]]", "[[fault]\n"), "not valid TOML"),
    (("loss = 0.2", "loss = nan"), "fault[0].loss"),
    (("[[fault]]", "[fdi]\nmode = \"on\"\n[[fault]]"), "fdi.mode"),
    (("[[fault]]", "[fdi]\nmodes = \"watch\"\n[[fault]]"), "unknown key 'fdi.modes'"),
])
def test_bad_scenarios_refused_by_name(tmp_path, root, change, needle):
    text = GOOD.replace(*change)
    p = _write(tmp_path, root, text)
    with pytest.raises(ConfigError) as ei:
        load_scenario(p)
    msg = str(ei.value)
    assert str(p) in msg and needle in msg, msg


def test_message_says_what_is_allowed(tmp_path, root):
    p = _write(tmp_path, root, GOOD.replace("motor = 4", "motor = 7"))
    with pytest.raises(ConfigError, match=r"1\.\.4"):
        load_scenario(p)


def test_missing_and_broken_vehicle(tmp_path, root):
    with pytest.raises(ConfigError, match="no such file"):
        load_scenario(tmp_path / "missing.toml")
    bad_vehicle = (root / "vehicles" / "nguyen2020.toml").read_text().replace(
        'spin = "ccw"', 'spin = "left"', 1)
    vp = tmp_path / "v.toml"
    vp.write_text(bad_vehicle)
    with pytest.raises(ConfigError, match="spin"):
        load_vehicle(vp)
    p = tmp_path / "s.toml"
    p.write_text(GOOD.format(vehicle=vp.as_posix()))
    with pytest.raises(ConfigError, match="key 'vehicle'"):
        load_scenario(p)


def test_two_runs_bit_identical(tmp_path, root):
    sc = load_scenario(_write(tmp_path, root, GOOD))
    a = simulate(sc, "nn_anftsmc", steps=800)
    b = simulate(sc, "nn_anftsmc", steps=800)
    assert np.array_equal(a.attitude, b.attitude) and np.array_equal(a.motors, b.motors)
    assert a.losses[499, 3] == 0 and a.losses[500, 3] == pytest.approx(0.2)
