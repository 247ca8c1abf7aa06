"""A plain pymavlink script flies the vehicle over a real socket, as it would against PX4 or ArduPilot SITL:
heartbeat, the full parameter list, GUIDED, arm, takeoff, a position target, land, disarm."""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import ardupilotmega as m

from mavlink_sitl import Gcs, SitlThread


def test_pymavlink_script_flies_a_full_sortie():
    """The script listens (on a port of its own, bound before the vehicle starts) and the vehicle sends to
    it, as PX4 SITL's default link does."""
    with Gcs("udpin:127.0.0.1:0") as gcs, SitlThread([f"udpout:127.0.0.1:{gcs.port}"], speedup=4.0) as sitl:
        hb = gcs.wait_heartbeat()
        assert (hb.type, hb.autopilot) == (m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_ARDUPILOTMEGA)
        assert hb.base_mode & m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and hb.custom_mode == 0     # STABILIZE
        assert gcs.conn.flightmode == "STABILIZE"

        params = gcs.params()
        store = sitl.sim.params
        assert sorted(params) == list(range(len(store)))
        for index, msg in params.items():
            assert msg.param_count == len(store) and msg.param_id == store.name_at(index)
            assert math.isclose(msg.param_value, store[msg.param_id], rel_tol=1e-6)
            integer = store.definition(msg.param_id).integer
            assert msg.param_type == (m.MAV_PARAM_TYPE_INT32 if integer else m.MAV_PARAM_TYPE_REAL32)
        gcs.mav.param_request_read_send(1, 1, b"RTL_ALT", -1)
        by_name = gcs.recv("PARAM_VALUE", 3, lambda p: p.param_id == "RTL_ALT")
        assert by_name is not None and by_name.param_index == store.index("RTL_ALT")
        gcs.mav.param_request_read_send(1, 1, b"", 3)
        by_index = gcs.recv("PARAM_VALUE", 3, lambda p: p.param_index == 3)
        assert by_index is not None and by_index.param_id == store.name_at(3)

        assert gcs.recv("SYS_STATUS", 30, lambda s: s.onboard_control_sensors_health & m.MAV_SYS_STATUS_PREARM_CHECK)
        assert gcs.set_mode("GUIDED").result == m.MAV_RESULT_ACCEPTED
        assert gcs.wait_mode("GUIDED") is not None
        assert gcs.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == m.MAV_RESULT_ACCEPTED
        assert gcs.recv("HEARTBEAT", 3, lambda h: h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED) is not None
        assert gcs.command(m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, 5.0).result == m.MAV_RESULT_ACCEPTED
        assert gcs.recv("GLOBAL_POSITION_INT", 20, lambda p: p.relative_alt > 4700) is not None
        assert gcs.recv("EXTENDED_SYS_STATE", 5,
                        lambda e: e.landed_state == m.MAV_LANDED_STATE_IN_AIR) is not None

        home = sitl.ap.home_ned_m
        target = (home[0] + 8.0, home[1] - 4.0, home[2] - 6.0)
        gcs.mav.set_position_target_local_ned_send(0, 1, 1, m.MAV_FRAME_LOCAL_NED, 0b110111111000, *target,
                                                   0, 0, 0, 0, 0, 0, 0, 0)
        arrived = gcs.recv("LOCAL_POSITION_NED", 30, lambda p: math.dist((p.x, p.y, p.z), target) < 0.5)
        assert arrived is not None
        assert math.dist(sitl.sim.truth.pos_ned_m, target) < 1.0

        assert gcs.command(m.MAV_CMD_NAV_LAND).result == m.MAV_RESULT_ACCEPTED
        assert gcs.recv("EXTENDED_SYS_STATE", 5, lambda e: e.landed_state == m.MAV_LANDED_STATE_LANDING)
        disarmed = gcs.recv("HEARTBEAT", 60, lambda h: h.get_srcComponent() == 1
                            and not h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)
        assert disarmed is not None and disarmed.custom_mode == 9 and disarmed.system_status == m.MAV_STATE_STANDBY
        assert sitl.altitude_m < 0.3
        texts = [e.text for e in sitl.ap.events.history]
        assert "Arming motors" in texts and "Landed" in texts
        ep = sitl.endpoint
        assert ep.handler_errors == ep.build_errors == 0 and not any(link.tx_errors for link in ep.links)
