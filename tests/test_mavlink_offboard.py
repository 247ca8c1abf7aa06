"""Offboard control and joystick input over MAVLink, in one flight: velocity streams whose timeout runs on
wall time, position targets in the local, body and global frames, commands that move the vehicle,
attitude targets, MANUAL_CONTROL and RC_CHANNELS_OVERRIDE, and refusals of invalid setpoints.

Each test starts from a GUIDED hover it establishes itself (so each passes alone and in any order), and
streams for a span of sim time rather than of wall time (the pace the loop achieves varies)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as m

from flightstack.copter.modes import CopterMode
from flightstack.frames import ned_to_geodetic, quat_from_euler, quat_to_euler, quat_to_wxyz
from mavlink_sitl import Gcs, SitlThread

VEL_ONLY = 0b110111000111            # position, acceleration, yaw rate ignored; yaw given
POS_ONLY = 0b110111111000            # velocity, acceleration, yaw, yaw rate ignored
SPEEDUP = 4.0


@pytest.fixture(scope="module")
def flight():
    with SitlThread(["udpin:127.0.0.1:0"], speedup=SPEEDUP) as sitl:
        gcs = Gcs(f"udpout:127.0.0.1:{sitl.endpoint.local_addresses[0][1]}")
        gcs.mav.heartbeat_send(m.MAV_TYPE_ONBOARD_CONTROLLER, m.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        gcs.wait_heartbeat()
        sitl.wait_armable()
        assert gcs.set_mode("GUIDED").result == m.MAV_RESULT_ACCEPTED
        assert gcs.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == m.MAV_RESULT_ACCEPTED
        takeoff = (m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0)
        assert gcs.command(*takeoff).result == m.MAV_RESULT_ACCEPTED
        assert sitl.wait(lambda: not sitl.ap.landed, 2)
        # a retransmission (confirmation > 0) gets the first answer; a new takeoff is refused: flying
        assert gcs.command(*takeoff, confirmation=1, tries=1).result == m.MAV_RESULT_ACCEPTED
        assert gcs.command(*takeoff).result == m.MAV_RESULT_TEMPORARILY_REJECTED
        assert sitl.wait(lambda: abs(sitl.altitude_m - 5.0) < 0.2, 20)
        yield sitl, gcs
        gcs.close()
        assert sitl.endpoint.handler_errors == 0, sitl.endpoint.last_error


def _pos(sitl) -> np.ndarray:
    return sitl.sim.truth.pos_ned_m.copy()


def _goto_local(gcs: Gcs, target) -> None:
    gcs.mav.set_position_target_local_ned_send(0, 1, 1, m.MAV_FRAME_LOCAL_NED, POS_ONLY, *target, 0, 0, 0,
                                               0, 0, 0, 0, 0)


def _settle(sitl, target, tol_m: float = 0.5, timeout_s: float = 15.0) -> None:
    assert sitl.wait(lambda: np.linalg.norm(_pos(sitl) - target) < tol_m, timeout_s), (_pos(sitl), target)


def _guided_hover(sitl: SitlThread, gcs: Gcs, height_m: float = 5.0) -> None:
    """GUIDED, airborne and holding still where it is (taking off again if an earlier test left it landed)."""
    gcs.drain()                                              # a full receive buffer would drop the ACK
    ack = gcs.command(m.MAV_CMD_DO_SET_MODE, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, CopterMode.GUIDED)
    assert ack is not None and ack.result == m.MAV_RESULT_ACCEPTED
    if not sitl.ap.armed or sitl.ap.landed:
        assert gcs.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == m.MAV_RESULT_ACCEPTED
        assert gcs.command(m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, height_m).result == m.MAV_RESULT_ACCEPTED
        assert sitl.wait(lambda: abs(sitl.altitude_m - height_m) < 0.2, 20)
    _goto_local(gcs, sitl.ap.state.pos_ned_m.copy())
    assert sitl.wait(lambda: np.linalg.norm(sitl.sim.truth.vel_ned_mps) < 0.3 and sitl.ap.pilot is None, 15)


def _stream_for(sitl: SitlThread, sim_s: float, send: Callable[[], None], period_s: float,
                timeout_s: float = 60.0) -> None:
    """Call ``send()`` every ``period_s`` of wall time until ``sim_s`` of sim time have passed."""
    end_us = sitl.sim.t_us + round(sim_s * 1e6)
    deadline = time.monotonic() + timeout_s
    while sitl.sim.t_us < end_us:
        assert time.monotonic() < deadline, "the simulation stopped advancing"
        sitl.check()
        send()
        time.sleep(period_s)


def test_velocity_stream_keeps_going_on_wall_time_then_holds(flight):
    sitl, gcs = flight
    _guided_hover(sitl, gcs)
    timeout_s = sitl.sim.params["GUID_TIMEOUT"]
    start, sim0_us = _pos(sitl), sitl.sim.t_us
    sent_s = [0.0]

    def north() -> None:
        sent_s[0] = time.monotonic()                         # just before sending: the vehicle hears it later
        gcs.mav.set_position_target_local_ned_send(0, 1, 1, m.MAV_FRAME_LOCAL_NED, VEL_ONLY, 0, 0, 0,
                                                   1.5, 0, 0, 0, 0, 0, 0, 0)

    _stream_for(sitl, 6.0, north, 0.25)                      # 4 Hz of wall time
    streamed_s, last_sim_us = (sitl.sim.t_us - sim0_us) * 1e-6, sitl.sim.t_us
    moved = _pos(sitl) - start
    assert moved[0] > 1.5 * (streamed_s - 2.0) and abs(moved[1]) < 1.0, (moved, streamed_s)   # 2 s to speed up
    assert abs(sitl.sim.truth.vel_ned_mps[0] - 1.5) < 0.3
    # More than GUID_TIMEOUT of sim time without a setpoint, but less of wall time: still going.
    assert sitl.wait(lambda: sitl.sim.t_us - last_sim_us > (timeout_s + 1.0) * 1e6, 10)
    still_mps = sitl.sim.truth.vel_ned_mps[0]
    quiet_s = time.monotonic() - sent_s[0]
    assert quiet_s < timeout_s, f"the loop ran too slowly ({quiet_s:.1f} s of wall time) to tell the clocks apart"
    assert still_mps > 1.0
    assert sitl.wait(lambda: np.linalg.norm(sitl.sim.truth.vel_ned_mps) < 0.3, timeout_s + 10)   # then holds
    assert sitl.ap.mode == CopterMode.GUIDED


def test_position_targets_in_local_body_and_global_frames(flight):
    sitl, gcs = flight
    _guided_hover(sitl, gcs)
    home = sitl.ap.home_ned_m
    target = home + np.array([2.0, 2.0, -6.0])
    _goto_local(gcs, target)
    _settle(sitl, target)
    assert gcs.command(m.MAV_CMD_CONDITION_YAW, 90, 0, 1, 0).result == m.MAV_RESULT_ACCEPTED
    assert sitl.wait(lambda: abs(math.degrees(quat_to_euler(sitl.sim.truth.quat)[2]) - 90) < 3, 10)
    here = _pos(sitl)
    gcs.mav.set_position_target_local_ned_send(0, 1, 1, m.MAV_FRAME_BODY_OFFSET_NED, POS_ONLY, 3.0, 0, 0,
                                               0, 0, 0, 0, 0, 0, 0, 0)           # 3 m ahead = east at yaw 90
    _settle(sitl, here + np.array([0.0, 3.0, 0.0]))

    origin = sitl.ap.estimator.origin
    lat, lon, _ = ned_to_geodetic(home + np.array([-3.0, 1.0, 0.0]), origin)
    gcs.mav.set_position_target_global_int_send(0, 1, 1, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, POS_ONLY,
                                                round(lat * 1e7), round(lon * 1e7), 7.0, 0, 0, 0, 0, 0, 0, 0, 0)
    _settle(sitl, home + np.array([-3.0, 1.0, -7.0]))

    lat, lon, alt = ned_to_geodetic(home + np.array([1.0, -2.0, -5.0]), origin)
    ack = gcs.command_int(m.MAV_CMD_DO_REPOSITION, m.MAV_FRAME_GLOBAL_INT, -1, 0, 0, math.nan,
                          round(lat * 1e7), round(lon * 1e7), alt)
    assert ack.result == m.MAV_RESULT_ACCEPTED
    _settle(sitl, home + np.array([1.0, -2.0, -5.0]))
    assert gcs.command(m.MAV_CMD_DO_CHANGE_SPEED, 1, 3.0, -1).result == m.MAV_RESULT_ACCEPTED
    assert sitl.sim.params["WPNAV_SPEED"] == 3.0


def test_attitude_target(flight):
    sitl, gcs = flight
    _guided_hover(sitl, gcs)
    hover = sitl.ap.hover.value
    q = quat_to_wxyz(quat_from_euler(math.radians(6.0), 0.0, quat_to_euler(sitl.sim.truth.quat)[2]))
    rolls = []                                               # (sim s, roll deg)

    def tilt() -> None:
        gcs.mav.set_attitude_target_send(0, 1, 1, 0b00000011, q, 0, 0, 0, hover)
        rolls.append((sitl.sim.time_s, math.degrees(quat_to_euler(sitl.sim.truth.quat)[0])))

    _stream_for(sitl, 4.0, tilt, 0.1)
    settled = [roll for t_s, roll in rolls if t_s > rolls[-1][0] - 1.5]       # the last 1.5 s of sim time
    assert abs(np.median(settled) - 6.0) < 1.5, rolls
    here = _pos(sitl)
    _goto_local(gcs, here)
    assert sitl.wait(lambda: abs(math.degrees(quat_to_euler(sitl.sim.truth.quat)[0])) < 2, 10)


@pytest.mark.parametrize("send, complaint", [
    (lambda g: g.mav.set_position_target_local_ned_send(0, 1, 1, m.MAV_FRAME_LOCAL_NED, 0b110111111100, 1, 2, 3,
                                                        0, 0, 0, 0, 0, 0, 0, 0), "all three axes"),
    (lambda g: g.mav.set_position_target_local_ned_send(0, 1, 1, m.MAV_FRAME_LOCAL_NED, POS_ONLY, math.nan, 0, 0,
                                                        0, 0, 0, 0, 0, 0, 0, 0), "not finite"),
    (lambda g: g.mav.set_position_target_local_ned_send(0, 1, 1, m.MAV_FRAME_LOCAL_NED, 0b110000111111, 0, 0, 0,
                                                        0, 0, 0, 1, 0, 0, 0, 0), "acceleration"),
    (lambda g: g.mav.set_position_target_local_ned_send(0, 1, 1, m.MAV_FRAME_GLOBAL_INT, POS_ONLY, 0, 0, 0,
                                                        0, 0, 0, 0, 0, 0, 0, 0), "frame"),
    (lambda g: g.mav.set_position_target_global_int_send(0, 1, 1, m.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT, POS_ONLY,
                                                         0, 0, 10, 0, 0, 0, 0, 0, 0, 0, 0), "terrain"),
    (lambda g: g.mav.set_attitude_target_send(0, 1, 1, 0b10000000, [1, 0, 0, 0], 0, 0, 0, 0.5), "attitude"),
    (lambda g: g.mav.manual_control_send(1, 0, 0, 2000, 0, 0), "MANUAL_CONTROL"),
    (lambda g: g.mav.rc_channels_override_send(1, 1, 3000, 1500, 1500, 1500, 0, 0, 0, 0), "RC_CHANNELS"),
])
def test_invalid_setpoints_are_refused_and_reported(flight, send, complaint):
    sitl, gcs = flight
    _guided_hover(sitl, gcs)
    before = _pos(sitl)
    gcs.drain()
    send(gcs)
    assert gcs.recv("STATUSTEXT", 3, lambda t: complaint in t.text) is not None
    assert np.linalg.norm(_pos(sitl) - before) < 0.5 and sitl.ap.pilot is None


def test_joystick_manual_control_and_rc_override(flight):
    sitl, gcs = flight
    _guided_hover(sitl, gcs)
    assert gcs.set_mode("LOITER").result == m.MAV_RESULT_ACCEPTED
    yaw = quat_to_euler(sitl.sim.truth.quat)[2]
    start = _pos(sitl)

    def forward_stick() -> None:                             # pitch forward, throttle centred
        gcs.mav.manual_control_send(1, 600, 0, 500, 0, 0)

    _stream_for(sitl, 6.0, forward_stick, 0.1)
    pilot = sitl.ap.pilot
    assert (pilot.pitch, pilot.roll, pilot.throttle, pilot.yaw) == (0.6, 0.0, 0.5, 0.0)
    moved = _pos(sitl) - start
    forward = moved[0] * math.cos(yaw) + moved[1] * math.sin(yaw)
    assert forward > 3.0 and abs(moved[2]) < 0.5
    gcs.drain()
    lost = gcs.recv("STATUSTEXT", 5, lambda t: "Pilot input" in t.text)       # RC_OVERRIDE_TIME, wall
    assert lost is not None and sitl.ap.pilot is None
    assert sitl.wait(lambda: sitl.ap.mode == CopterMode.RTL, 1)                # the radio failsafe, FS_THR_ENABLE 1

    gcs.mav.rc_channels_override_send(1, 1, 1600, 1400, 1500, 1500, 0, 0, 0, 0)
    assert sitl.wait(lambda: sitl.ap.pilot is not None, 2)
    p = sitl.ap.pilot
    assert (round(p.roll, 6), round(p.pitch, 6), p.throttle, p.yaw) == (0.2, 0.2, 0.5, 0.0)   # low RC2 = forward
    gcs.mav.rc_channels_override_send(1, 1, 65535, 65535, 1700, 65535, 0, 0, 0, 0)           # throttle only
    assert sitl.wait(lambda: sitl.ap.pilot.throttle == 0.7 and round(sitl.ap.pilot.roll, 6) == 0.2, 2)
    gcs.mav.rc_channels_override_send(1, 1, 0, 0, 0, 0, 0, 0, 0, 0)                           # release all
    assert sitl.wait(lambda: sitl.ap.pilot is None, 2)
    assert gcs.command(m.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == m.MAV_RESULT_ACCEPTED
    assert gcs.wait_mode("RTL") is not None
