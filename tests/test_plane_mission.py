"""The fixed wing flown over MAVLink as a ground station flies it: upload a mission, arm, start it, watch it
take off, fly a square, loiter and land, then disarm — in still air and in a 5 m/s crosswind with gusts;
and a lost ground-station link mid-mission turns the plane home (RTL)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as m

from flightstack.navigation.mission import MissionResult
from flightstack.plane.modes import PlaneMode
from mission_gcs import Gcs
from mavlink_sitl import SitlThread
from sitl.plane_mission import LAND_SEQ, MissionRecorder, mission
from sitl.simulation import WindConfig

HEARTBEAT_PERIOD_S = 0.5
FLIGHT_SIM_S = 420.0


def heartbeat(gcs: Gcs) -> None:
    gcs.send(m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, m.MAV_STATE_ACTIVE, 3))


def start_mission(sitl: SitlThread, gcs: Gcs) -> None:
    """As a GCS: see a fixed wing, wait for the filter, upload, arm, MISSION_START."""
    heartbeat(gcs)
    hb = gcs.recv({"HEARTBEAT"}, 5.0)
    assert hb is not None and hb.type == m.MAV_TYPE_FIXED_WING and hb.autopilot == m.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.custom_mode == PlaneMode.MANUAL
    assert sitl.wait(lambda: sitl.ap.estimator.converged, 30.0)
    assert gcs.upload(mission(sitl.sim.config.home)) is MissionResult.ACCEPTED
    deadline = time.monotonic() + 30.0
    while gcs.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1) != m.MAV_RESULT_ACCEPTED:
        assert time.monotonic() < deadline, "the plane never armed"
        heartbeat(gcs)
        time.sleep(0.2)
    assert gcs.command(m.MAV_CMD_MISSION_START, 0, 0) == m.MAV_RESULT_ACCEPTED


def fly(sitl: SitlThread, gcs: Gcs, until, heartbeats=lambda: True, wall_s: float = 120.0) -> None:
    """Keep the link alive (while ``heartbeats()``) until ``until()`` or the sim time runs out."""
    end = time.monotonic() + wall_s
    while not until() and sitl.sim.time_s < FLIGHT_SIM_S:
        assert time.monotonic() < end, "the flight took too long in wall time"
        if heartbeats():
            heartbeat(gcs)
        gcs.recv({"STATUSTEXT"}, HEARTBEAT_PERIOD_S)
        sitl.check()


#: (wind m/s, gust σ m/s, bars): the issue's bars, in still air and in a 5 m/s crosswind with 1 m/s (1σ)
#: gusts. The one reading of them: in gusts the airspeed bar is on the mean over the legs, with the RMS
#: allowed 1.5 m/s — the gusts alone move the true airspeed by about 1 m/s RMS, faster (2 s correlation)
#: than any airspeed loop follows. Over 16 crosswind draws (seeds 1–8, two arming times) the worst were:
#: loiter 1.8 m, touchdown 28 m from the point at 0.71 m/s (sitl.plane_mission.tracking).
CASES = {"still": (0.0, 0.0, dict(xtrack=3.0, height=2.0, airspeed_max=1.0, loiter=5.0, td=30.0, sink=1.0)),
         "crosswind": (5.0, 1.0, dict(xtrack=3.0, height=2.0, airspeed_rms=1.5, loiter=5.0, td=30.0, sink=1.0))}


@pytest.mark.parametrize("case", list(CASES))
def test_plane_flies_a_mission_over_mavlink(case):
    wind_mps, gust_mps, bars = CASES[case]
    wind = WindConfig(wind_mps, 90.0, gust_mps)               # from the east: across the square's N–S legs
    with SitlThread(["udpin:127.0.0.1:0"], speedup=0, vehicle="plane", seed=1, wind=wind) as sitl:
        rec = MissionRecorder()
        sitl.sim.step_hooks.append(rec)
        gcs = Gcs(sitl.endpoint.local_addresses[0][1])
        try:
            start_mission(sitl, gcs)
            airborne = []
            fly(sitl, gcs, lambda: (airborne.append(1) if not sitl.ap.landed else None) or
                (airborne and not sitl.ap.armed))
            ap = sitl.ap
            assert airborne and not ap.armed, (f"the mission did not end landed and disarmed: t={sitl.sim.time_s:.1f} s "
                                               f"{ap.mode.name} item {ap.auto.current_seq} at {sitl.sim.truth.pos_ned_m}")
            end = time.monotonic() + 2.0                          # what the vehicle sent as it stopped
            while time.monotonic() < end:
                gcs.recv({"MISSION_ITEM_REACHED"}, 0.2)
            modes = {msg.custom_mode for msg in gcs.received("HEARTBEAT") if msg.type == m.MAV_TYPE_FIXED_WING}
            reached = {msg.seq for msg in gcs.received("MISSION_ITEM_REACHED")}
            texts = [msg.text for msg in gcs.received("STATUSTEXT")]
            hud = [msg for msg in gcs.received("VFR_HUD") if msg.alt > sitl.sim.config.home[2] + 90.0]
            nav = gcs.received("NAV_CONTROLLER_OUTPUT")
        finally:
            gcs.close()
    assert PlaneMode.AUTO in modes
    # VFR_HUD: the pitot's indicated airspeed, below the 18 m/s true airspeed at ~590 m (ρ/ρ₀ ≈ 0.945)
    assert hud and 16.5 < float(np.median([msg.airspeed for msg in hud])) < 18.0
    assert nav and np.median([abs(msg.xtrack_error) for msg in nav]) < 5.0 and max(msg.wp_dist for msg in nav) > 300
    # a straight climb-out gives the compass-free yaw estimator nothing to go by: no yaw reset onto it
    assert not any("EKF yaw reset" in text for text in texts), texts
    assert set(range(1, LAND_SEQ + 1)) - {7} <= reached        # every NAV item (7 is DO_LAND_START)
    score = rec.tracking()
    print(f"{case}: {score}")
    assert score.crosstrack_rms_m <= bars["xtrack"]
    assert score.height_rms_m <= bars["height"]
    if "airspeed_max" in bars:
        assert score.airspeed_err_max_mps <= bars["airspeed_max"]
    else:
        assert abs(score.airspeed_err_mean_mps) <= 1.0 and score.airspeed_err_rms_mps <= bars["airspeed_rms"]
    assert score.loiter_radius_err_max_m <= bars["loiter"]
    assert score.touchdown_from_point_m <= bars["td"]
    assert score.touchdown_sink_mps <= bars["sink"]


def test_gcs_link_loss_mid_mission_returns_home():
    with SitlThread(["udpin:127.0.0.1:0"], speedup=0, vehicle="plane", seed=2) as sitl:
        gcs = Gcs(sitl.endpoint.local_addresses[0][1])
        try:
            start_mission(sitl, gcs)
            fly(sitl, gcs, lambda: sitl.ap.auto.current_seq >= 3)
            assert sitl.ap.mode == PlaneMode.AUTO
            fly(sitl, gcs, lambda: sitl.ap.mode != PlaneMode.AUTO, heartbeats=lambda: False)
            assert sitl.ap.mode == PlaneMode.RTL
            # the vehicle says why (a silent GCS may already be dropped as a peer: read it on board)
            assert any("GCS link lost" in e.text for e in sitl.ap.events.history)
        finally:
            gcs.close()
