"""Failsafes, each triggered in the real SITL (MuJoCo, sensors, EKF, autopilot) with its action asserted:
the geofence (its geometry, pre-arm refusal, a fence uploaded over MAVLink and breached in flight → RTL with
STATUSTEXT, SYS_STATUS and HEARTBEAT showing it; the altitude fence → LAND), rally points (RTL lands at the
nearest one), low then critical battery (RTL, then LAND), lost offboard setpoints (hold, then RTL) and
lost joystick input in a stick-flown mode (RTL, or LAND by FS_THR_ENABLE). The GCS link-loss failsafe is
tested in tests/test_mavlink_failsafe.py, the estimator failsafe in tests/test_faults.py.

In-process flights hover at 10 m in GUIDED (seed 5); the MAVLink ones talk over real UDP on loopback.
"""

from __future__ import annotations

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as m

from flightstack.commander.geofence import (Circle, Polygon, breaches, inside_polygon,
                                            outside_by_m, shapes_from_items)
from flightstack.copter.modes import CopterMode
from flightstack.frames import ned_to_geodetic
from flightstack.navigation.mission import Cmd, Frame, MissionResult, MissionType, waypoint
from flightstack.navigation.rally import best_return_point, rally_points_ned_m
from flightstack.plane.modes import PlaneMode
from flightstack.plane.navigation.demand import PlaneTaskContext
from flightstack.plane.navigation.rtl import RtlTask as PlaneRtlTask
from flightstack.params import default_store
from flightstack.vehicle_state import VehicleState
from mavlink_sitl import Gcs, SitlThread
from mission_gcs import Gcs as MissionGcs
from scenario import hover_with_events, make_sim

HOVER_M = 10.0
ORIGIN = (47.397742, 8.545594, 488.0)


def _hover(seed: int = 5):
    return hover_with_events(seed, HOVER_M, settle_s=1.0)


def _geo(north_m: float, east_m: float, origin=ORIGIN) -> tuple[float, float]:
    lat, lon, _ = ned_to_geodetic(np.array([north_m, east_m, 0.0]), origin)
    return lat, lon


def _square(half_m: float, centre_ne=(0.0, 0.0), command=Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION, origin=ORIGIN,
            first_seq: int = 0):
    n0, e0 = centre_ne
    corners = [(n0 + half_m, e0 - half_m), (n0 + half_m, e0 + half_m), (n0 - half_m, e0 + half_m),
               (n0 - half_m, e0 - half_m)]
    return [waypoint(first_seq + i, *_geo(n, e, origin), 0.0, command, Frame.GLOBAL, (4, 0, 0, 0), MissionType.FENCE)
            for i, (n, e) in enumerate(corners)]


# ------------------------------------------------------------------------------------------ geometry
def test_fence_geometry_inclusion_exclusion_polygons_and_circles():
    """Polygons of either winding and circles, from the uploaded items; a breach is outside any inclusion
    shape or inside any exclusion shape, signed in metres; a polygon short of its vertices is reported."""
    square = np.array([[10.0, -10.0], [10.0, 10.0], [-10.0, 10.0], [-10.0, -10.0]])
    for vertices in (square, square[::-1]):
        assert inside_polygon(np.array([0.0, 0.0]), vertices) and not inside_polygon(np.array([0.0, 10.5]), vertices)
    assert outside_by_m(np.array([0.0, 13.0]), Polygon(square, True)) == pytest.approx(3.0)
    assert outside_by_m(np.array([0.0, 6.0]), Polygon(square, True)) == pytest.approx(-4.0)
    assert outside_by_m(np.array([0.0, 6.0]), Polygon(square, False)) == pytest.approx(4.0)
    assert outside_by_m(np.array([3.0, 4.0]), Circle(np.zeros(2), 4.0, False)) == pytest.approx(-1.0)

    items = _square(50.0) + [waypoint(4, *_geo(0.0, 20.0), 0.0, Cmd.NAV_FENCE_CIRCLE_EXCLUSION, Frame.GLOBAL,
                                      (5, 0, 0, 0), MissionType.FENCE)]
    shapes = shapes_from_items(items, ORIGIN)
    assert len(shapes.polygons) == 1 and len(shapes.circles) == 1 and not shapes.problems
    assert np.allclose(np.abs(shapes.polygons[0].vertices_ne_m), 50.0, atol=0.01)
    home = np.zeros(3)
    inside = breaches(np.array([0.0, 0.0, -20.0]), home, 7, 100.0, 300.0, shapes)
    assert set(inside) == {"altitude", "circle", "polygon"} and max(inside.values()) < 0
    in_hole = breaches(np.array([0.0, 22.0, -20.0]), home, 4, 100.0, 300.0, shapes)["polygon"]
    beyond = breaches(np.array([60.0, 0.0, -20.0]), home, 4, 100.0, 300.0, shapes)["polygon"]
    assert in_hole == pytest.approx(3.0, abs=0.01) and beyond == pytest.approx(10.0, abs=0.01)
    high = breaches(np.array([0.0, 0.0, -104.0]), home, 1 | 2, 100.0, 300.0, shapes)
    assert high == pytest.approx({"altitude": 4.0, "circle": -300.0})
    assert "circle" not in breaches(np.zeros(3), home, 7, 100.0, 300.0, shapes, horizontal=False)
    cut = shapes_from_items(_square(50.0)[:3], ORIGIN)
    assert cut.empty and cut.problems == ("polygon at item 0 has fewer than its 4 vertices",)


def test_rally_point_choice_as_ardupilot():
    """The nearest rally point; home instead when nearer and RALLY_INCL_HOME, or when the nearest rally point
    lies beyond RALLY_LIMIT_KM and home is nearer; relative altitudes above home."""
    home = np.array([0.0, 0.0, -1.0])
    rally = np.array([[100.0, 0.0, -30.0], [0.0, 400.0, -30.0]])
    assert np.array_equal(best_return_point(np.array([90.0, 0.0, -20.0]), home, rally, 0.3, True), rally[0])
    assert np.array_equal(best_return_point(np.array([20.0, 0.0, -20.0]), home, rally, 0.3, True), home)
    assert np.array_equal(best_return_point(np.array([20.0, 0.0, -20.0]), home, rally, 0.3, False), rally[0])
    far = np.array([0.0, 250.0, -20.0])                       # nearest rally 150 m off, home 250 m
    assert np.array_equal(best_return_point(far, home, rally, 0.1, False), rally[1])
    assert np.array_equal(best_return_point(np.array([0.0, 120.0, -20.0]), home, rally, 0.1, False), home)
    assert np.array_equal(best_return_point(far, home, np.zeros((0, 3)), 0.3, True), home)
    items = [waypoint(0, *_geo(100.0, 0.0), 30.0, Cmd.NAV_RALLY_POINT, Frame.GLOBAL_RELATIVE_ALT, (0, 0, 0, 0),
                      MissionType.RALLY)]
    assert np.allclose(rally_points_ned_m(items, ORIGIN, home), [[100.0, 0.0, -31.0]], atol=0.01)


def test_plane_rtl_circles_the_rally_point_it_is_given():
    params = default_store(vehicle="plane")
    state = VehicleState(valid=True)
    ctx = PlaneTaskContext(0, state, params, np.zeros(3), None, False, return_point=lambda: np.array([300.0, -50.0, 0]))
    task = PlaneRtlTask()
    task.activate(ctx)
    assert task.centre_ne_m == (300.0, -50.0)
    assert task.update(ctx, 0.02).path is not None


# ------------------------------------------------------------------------------------------ in flight
def test_altitude_fence_breach_lands_and_marks_the_failsafe():
    """FENCE_TYPE 1, FENCE_ALT_MAX 12 m, FENCE_ACTION 2 (LAND): a climb to 15 m breaches it, the autopilot
    says so and lands (as a failsafe: HEARTBEAT critical), and it disarms on the ground."""
    sim, events = _hover()
    ap = sim.autopilot
    for name, value in (("FENCE_TYPE", 1), ("FENCE_ALT_MAX", 12.0), ("FENCE_ACTION", 2), ("FENCE_ENABLE", 1)):
        sim.params.set(name, value)
    assert ap.fence_status() == (True, True, True)
    ap.goto(ap.home_ned_m + np.array([0.0, 0.0, -15.0]))
    assert sim.wait_until(lambda: ap.mode == CopterMode.LAND, 10.0)
    breach = [e for e in events if e.startswith("Fence breach: altitude")]
    assert breach and ap.failsafe_active and ap.fence_status() == (True, True, False), events
    assert ap.home_ned_m[2] - sim.truth.pos_ned_m[2] < 13.5                  # caught within 1.5 m of it
    assert sim.wait_until(lambda: not ap.armed, 30.0) and sim.truth.on_ground


def test_rtl_lands_at_the_nearest_rally_point():
    """A rally point 30 m north and 10 m east of home, the vehicle 20 m north: RTL climbs to RTL_ALT, flies to
    the rally point (14 m off, nearer than home at 20 m, so RALLY_INCL_HOME does not send it home) and lands
    there."""
    sim, events = _hover()
    ap = sim.autopilot
    origin = ap.estimator.origin
    rally = [waypoint(0, *_geo(30.0, 10.0, origin), 20.0, Cmd.NAV_RALLY_POINT, Frame.GLOBAL_RELATIVE_ALT,
                      (0, 0, 0, 0), MissionType.RALLY)]
    assert ap.missions.replace(MissionType.RALLY, rally)[0] is MissionResult.ACCEPTED
    ap.goto(ap.home_ned_m + np.array([20.0, 0.0, -HOVER_M]))
    assert sim.wait_until(lambda: np.linalg.norm(sim.truth.pos_ned_m[:2] - ap.home_ned_m[:2] - [20, 0]) < 0.5, 15.0)
    assert ap.rtl().ok
    assert sim.wait_until(lambda: not ap.armed, 40.0), ap.mode
    landed_ne = sim.truth.pos_ned_m[:2] - ap.home_ned_m[:2]
    assert np.linalg.norm(landed_ne - [30.0, 10.0]) < 1.5, landed_ne


def test_rtl_altitude_stays_under_the_altitude_fence():
    """FENCE_ALT_MAX 13 m with FENCE_MARGIN 2 m: RTL from a 10 m hover climbs to 11 m, not RTL_ALT's 15 m,
    and lands without breaching the fence (as ArduCopter caps its return altitude)."""
    sim, events = _hover()
    ap = sim.autopilot
    for name, value in (("FENCE_TYPE", 1), ("FENCE_ALT_MAX", 13.0), ("FENCE_ENABLE", 1)):
        sim.params.set(name, value)
    assert ap.rtl().ok
    heights = []
    assert sim.wait_until(lambda: heights.append(ap.home_ned_m[2] - sim.truth.pos_ned_m[2]) or not ap.armed, 30.0)
    assert 10.5 < max(heights) < 11.5 and not any("Fence" in e for e in events), (max(heights), events)


def test_low_then_critical_battery_rtl_then_land():
    """SIM_BATT_RES_OHM 0.3 sags the pack to 10.0 V, below BATT_LOW_VOLT: after the 5 s persistence RTL
    (BATT_FS_LOW_ACT 2); 0.36 Ω then sags it to ≈ 9.3 V, below BATT_CRT_VOLT: once it has stayed there 5 s
    (measured 10.8 s after the change: the RTL climb's draw swings the voltage) LAND (BATT_FS_CRT_ACT 1),
    each announced. (0.4 Ω sags it so far that a motor saturates and the motor-failure check lands first.)"""
    sim, events = _hover()
    ap = sim.autopilot
    sim.params.set("SIM_BATT_RES_OHM", 0.3)
    assert sim.wait_until(lambda: ap.mode == CopterMode.RTL, 7.0)
    assert any(e.startswith("Failsafe: Battery low") for e in events) and ap.failsafe_active
    sim.params.set("SIM_BATT_RES_OHM", 0.36)
    assert sim.wait_until(lambda: ap.mode == CopterMode.LAND, 15.0)
    assert any(e.startswith("Failsafe: Battery critical") for e in events)
    assert any(e.startswith("Mode LAND (Battery critical") for e in events), events


def test_plane_circle_fence_breach_rtl_loiters_the_rally_point():
    """The plane after its TAKEOFF-mode climb, cruising north: the 250 m circle fence (FENCE_TYPE 2) is breached,
    it says so and RTLs to the rally point 380 m off (RALLY_INCL_HOME 0; RALLY_LIMIT_KM 1, as the default 0.3
    would send it home, 250 m off), which it circles at WP_LOITER_RAD (60 m):
    over the last 15 s of 50 s, measured 58.9-60.7 m from it (asserted 45-75 m)."""
    sim = make_sim(seed=5, vehicle="plane")
    ap = sim.autopilot
    events: list[str] = []
    ap.events.subscribe(lambda e: events.append(e.text))
    assert sim.wait_until(lambda: ap.estimator.converged, 30)
    assert ap.set_mode("TAKEOFF").ok and ap.arm().ok
    assert sim.wait_until(lambda: ap.tasks[PlaneMode.TAKEOFF].done, 60)
    rally_ned = ap.home_ned_m + np.array([-100.0, 150.0, 0.0])
    lat, lon, _ = ned_to_geodetic(rally_ned, ap.estimator.origin)
    rally = [waypoint(0, lat, lon, 60.0, Cmd.NAV_RALLY_POINT, Frame.GLOBAL_RELATIVE_ALT, (0, 0, 0, 0),
                      MissionType.RALLY)]
    assert ap.missions.replace(MissionType.RALLY, rally)[0] is MissionResult.ACCEPTED
    for name, value in (("FENCE_TYPE", 2), ("FENCE_RADIUS", 250.0), ("RALLY_INCL_HOME", 0), ("RALLY_LIMIT_KM", 1.0),
                        ("FENCE_ENABLE", 1)):
        sim.params.set(name, value)
    assert ap.set_mode("CRUISE").ok
    assert sim.wait_until(lambda: ap.mode == PlaneMode.RTL, 30)
    assert any(e.startswith("Fence breach: circle") for e in events), events
    dist = []
    sim.wait_until(lambda: dist.append(np.linalg.norm(sim.truth.pos_ned_m[:2] - rally_ned[:2])) and False, 50.0)
    last = dist[-round(15.0 / (sim.dt_us * 1e-6)):]
    assert 45.0 < min(last) and max(last) < 75.0, (min(last), max(last))
    sim.close()


# ------------------------------------------------------------------------------------------ over MAVLink
@pytest.fixture(scope="module")
def flight():
    with SitlThread(["udpin:127.0.0.1:0"], speedup=8.0, seed=3) as sitl:
        port = sitl.endpoint.local_addresses[0][1]
        gcs = Gcs(f"udpout:127.0.0.1:{port}")
        gcs.heartbeat()
        gcs.wait_heartbeat()
        sitl.ap.params.set("FS_GCS_ENABLE", 0)      # one heartbeat only: its loss is tests/test_mavlink_failsafe.py's
        sitl.wait_armable()
        yield sitl, gcs, port
        gcs.close()
        assert sitl.endpoint.handler_errors == 0, sitl.endpoint.last_error


def _sys_status_fence(gcs: Gcs) -> tuple[bool, bool, bool]:
    gcs.drain()
    s = gcs.recv("SYS_STATUS", 3)
    bit = m.MAV_SYS_STATUS_GEOFENCE
    return (bool(s.onboard_control_sensors_present & bit), bool(s.onboard_control_sensors_enabled & bit),
            bool(s.onboard_control_sensors_health & bit))


def _take_off(sitl: SitlThread, gcs: Gcs, height_m: float = 5.0) -> None:
    gcs.drain()                                              # a full receive buffer would drop the ACK
    assert gcs.set_mode("GUIDED").result == m.MAV_RESULT_ACCEPTED
    sitl.wait_armable()
    assert gcs.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == m.MAV_RESULT_ACCEPTED
    assert gcs.command(m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, height_m).result == m.MAV_RESULT_ACCEPTED
    assert sitl.wait(lambda: abs(sitl.altitude_m - height_m) < 0.3, 20)


def test_uploaded_polygon_fence_refuses_arming_outside_and_rtls_on_a_breach(flight):
    """A 30 m square inclusion polygon uploaded with the fence mission type, FENCE_ENABLE set with PARAM_SET:
    SYS_STATUS shows the geofence enabled and healthy. A square away from the vehicle refuses arming
    ("PreArm: Vehicle breaching polygon fence"); around it, the vehicle arms, takes off, is sent 40 m east
    and at the boundary says "Fence breach: polygon" and RTLs (HEARTBEAT critical, the geofence unhealthy);
    back inside by FENCE_MARGIN the breach clears."""
    sitl, gcs, port = flight
    origin = sitl.ap.estimator.origin
    here = sitl.ap.state.pos_ned_m
    fence_gcs = MissionGcs(port, system_id=254)
    try:
        away = _square(15.0, (here[0] + 60.0, here[1]), origin=origin)
        assert fence_gcs.upload(away, MissionType.FENCE) is MissionResult.ACCEPTED
        gcs.mav.param_set_send(1, 1, b"FENCE_ENABLE", 1, m.MAV_PARAM_TYPE_REAL32)
        assert sitl.wait(lambda: sitl.ap.params["FENCE_ENABLE"] == 1, 3)
        assert _sys_status_fence(gcs) == (True, True, True)
        gcs.drain()
        assert gcs.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == m.MAV_RESULT_DENIED
        assert gcs.recv("STATUSTEXT", 3, lambda t: t.text == "PreArm: Vehicle breaching polygon fence") is not None
        around = _square(15.0, (here[0], here[1]), origin=origin)
        assert fence_gcs.upload(around, MissionType.FENCE) is MissionResult.ACCEPTED
    finally:
        fence_gcs.close()
    _take_off(sitl, gcs)
    home = sitl.ap.home_ned_m
    gcs.drain()
    target = home + np.array([0.0, 40.0, -5.0])
    gcs.mav.set_position_target_local_ned_send(0, 1, 1, m.MAV_FRAME_LOCAL_NED, 0b110111111000, *target, 0, 0, 0,
                                               0, 0, 0, 0, 0)
    text = gcs.recv("STATUSTEXT", 15, lambda t: t.text.startswith("Fence breach: polygon"))
    assert text is not None and text.severity == m.MAV_SEVERITY_CRITICAL
    assert gcs.wait_mode("RTL") is not None
    east_m = sitl.sim.truth.pos_ned_m[1] - home[1]
    assert 15.0 < east_m < 20.0, east_m                  # caught at the boundary (braking takes it a little over)
    assert gcs.recv("HEARTBEAT", 3).system_status == m.MAV_STATE_CRITICAL
    assert _sys_status_fence(gcs) == (True, True, False)
    assert sitl.wait(lambda: not sitl.ap.geofence.breached, 20)
    assert sitl.ap.home_ned_m[1] + 15.0 - sitl.sim.truth.pos_ned_m[1] > sitl.ap.params["FENCE_MARGIN"] - 0.3
    assert _sys_status_fence(gcs) == (True, True, True)
    sitl.ap.params.set("FENCE_ENABLE", 0)
    assert sitl.wait(lambda: not sitl.ap.armed, 40)


def test_lost_offboard_setpoints_hold_then_rtl(flight):
    """A velocity stream that stops: after GUID_TIMEOUT (1 s here, wall time) the vehicle holds ("Offboard
    setpoints lost: holding"), after COM_OF_LOSS_T more (2 s here) it RTLs ("Failsafe: offboard setpoints
    lost"), which HEARTBEAT reports as MAV_STATE_CRITICAL."""
    sitl, gcs, _ = flight
    sitl.ap.params.set("FENCE_ENABLE", 0)
    sitl.ap.params.set("COM_OF_LOSS_T", 2.0)
    sitl.ap.params.set("GUID_TIMEOUT", 1.0)
    _take_off(sitl, gcs)
    gcs.drain()
    for _ in range(10):
        gcs.mav.set_position_target_local_ned_send(0, 1, 1, m.MAV_FRAME_LOCAL_NED, 0b110111000111, 0, 0, 0,
                                                   1.0, 0, 0, 0, 0, 0, 0, 0)
        sitl.wait(lambda: False, 0.2)
    hold = gcs.recv("STATUSTEXT", 3, lambda t: t.text == "Offboard setpoints lost: holding")
    assert hold is not None and sitl.ap.mode == CopterMode.GUIDED
    lost = gcs.recv("STATUSTEXT", 5, lambda t: t.text == "Failsafe: offboard setpoints lost")
    assert lost is not None and gcs.wait_mode("RTL") is not None
    assert gcs.recv("HEARTBEAT", 3).system_status == m.MAV_STATE_CRITICAL
    assert sitl.wait(lambda: not sitl.ap.armed, 40)


def test_lost_joystick_in_a_stick_mode_rtl_or_land_by_fs_thr_enable(flight):
    """MANUAL_CONTROL in LOITER, then silence: after RC_OVERRIDE_TIME (1 s here, wall time) the radio failsafe
    takes FS_THR_ENABLE's action, 1 → RTL; again in ALT_HOLD with FS_THR_ENABLE 3 → LAND."""
    sitl, gcs, _ = flight
    sitl.ap.params.set("FENCE_ENABLE", 0)
    sitl.ap.params.set("RC_OVERRIDE_TIME", 1.0)
    _take_off(sitl, gcs)
    for mode, fs_thr, action in (("LOITER", 1, "RTL"), ("ALT_HOLD", 3, "LAND")):
        sitl.ap.params.set("FS_THR_ENABLE", fs_thr)
        assert gcs.set_mode(mode).result == m.MAV_RESULT_ACCEPTED
        for _ in range(5):
            gcs.mav.manual_control_send(1, 0, 0, 500, 0, 0)
            sitl.wait(lambda: False, 0.1)
        assert sitl.ap.pilot is not None
        gcs.drain()
        lost = gcs.recv("STATUSTEXT", 3, lambda t: t.text == "Failsafe: pilot input lost")
        assert lost is not None and gcs.wait_mode(action) is not None, mode
        if action == "RTL":
            assert gcs.set_mode("GUIDED").result == m.MAV_RESULT_ACCEPTED
    assert sitl.wait(lambda: not sitl.ap.armed, 30)
