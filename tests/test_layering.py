"""Package layering: the link nodes do not import recording/, and recording/ imports light."""
import subprocess
import sys


def _modules_after(stmt: str) -> set[str]:
    code = f"import sys; {stmt}; print(' '.join(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout
    return set(out.split())


def test_nodes_do_not_import_recording():
    mods = _modules_after("import quadftc_sitl.link.controller_node, "
                          "quadftc_sitl.link.vehicle_node, quadftc_sitl.link.fastmav")
    assert not [m for m in mods if m.startswith("quadftc_sitl.recording")]


def test_recording_package_import_is_light():
    mods = _modules_after("import quadftc_sitl.recording")
    assert "numpy" not in mods and "mcap" not in mods and "foxglove" not in mods
    mods = _modules_after("from quadftc_sitl.recording import check")
    assert "quadftc_sitl.recording.logtools" in mods
