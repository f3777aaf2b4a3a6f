"""The FDI over MAVLink (real processes, real UDP on 127.0.0.1): a vehicle at hover
(scenarios/motor_loss_hover.toml's vehicle, lockstep), a controller with ``--fdi supervise``, and
a ground station that switches motor 1 off (MAV_CMD_INJECT_FAILURE) at t >= 1 s. It sees the
detection as a STATUSTEXT, the per-motor estimates as NAMED_VALUE_FLOAT, both HEARTBEATs
(vehicle and controller) at MAV_STATE_EMERGENCY, and the vehicle still flying near its altitude
afterwards."""
from __future__ import annotations

import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from _sitl import free_udp_port, start_controller, start_vehicle

M = mavutil.mavlink
SCENARIO = str(Path(__file__).resolve().parents[1] / "scenarios" / "motor_loss_hover.toml")


# 8 s of flight, to judge the relaxed hover 5 s after the loss (tests/test_fdi.py checks the
# detector itself in the everyday tier)
@pytest.mark.slow
def test_detection_reported_and_flown_over_mavlink():
    port = free_udp_port()
    gcs = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255,
                                     source_component=190)
    v, urls = start_vehicle("--scenario", SCENARIO, gcs=f"udpout:127.0.0.1:{port}")
    c = start_controller(urls["sim"], "--scenario", SCENARIO, "--preset", "paper",
                         "--fdi", "supervise")
    texts, est, hb_vehicle, hb_ctl, heights = [], {}, set(), set(), []
    t_fail = None
    try:
        end = time.monotonic() + 120
        while time.monotonic() < end:
            m = gcs.recv_match(blocking=True, timeout=0.2)
            if m is None:
                continue
            t = m.get_type()
            if t == "STATUSTEXT":
                texts.append(m.text)
            elif t == "NAMED_VALUE_FLOAT" and m.name.startswith("fdi_m"):
                est[m.name] = m.value
            elif t == "HEARTBEAT":
                src = (m.get_srcSystem(), m.get_srcComponent())
                (hb_vehicle if src == (1, 1) else hb_ctl).add(m.system_status)
            elif t == "LOCAL_POSITION_NED":
                heights.append((m.time_boot_ms / 1000.0, -m.z))
                if t_fail is None and heights[-1][0] >= 1.0:
                    t_fail = heights[-1][0]
                    gcs.mav.command_long_send(1, 1, M.MAV_CMD_INJECT_FAILURE, 0,
                                              M.FAILURE_UNIT_SYSTEM_MOTOR, M.FAILURE_TYPE_OFF,
                                              1, 0, 0, 0, 0)
            elif t == "COMMAND_ACK" and m.command == M.MAV_CMD_INJECT_FAILURE:
                assert m.result == M.MAV_RESULT_ACCEPTED
            if t_fail is not None and heights[-1][0] > t_fail + 7.0:
                break
    finally:
        for p in (v, c):
            p.terminate()
        for p in (v, c):
            p.wait(timeout=10)
        gcs.close()
    fdi = [x for x in texts if x.startswith("FDI: motor 1 failed")]
    assert fdi and "relaxed hover" in "".join(texts), texts
    assert M.MAV_STATE_EMERGENCY in hb_vehicle and M.MAV_STATE_EMERGENCY in hb_ctl
    assert set(est) == {"fdi_m1", "fdi_m2", "fdi_m3", "fdi_m4"} and est["fdi_m1"] > 0.5
    assert t_fail is not None
    late = [z for t, z in heights if t > t_fail + 5.0]
    assert late, heights[-3:]
    # LOCAL_POSITION_NED's z is the height (down) from the ground: the hover's 10 m, within
    # 0.5 m 5 s after the loss; never more than 2 m lost on the way (sampled at 10 Hz wall)
    assert all(abs(z - 10.0) < 0.5 for z in late), late[:5]
    assert min(z for t, z in heights if t >= t_fail) > 8.0
