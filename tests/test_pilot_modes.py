"""The stick-flown modes with a simulated joystick: STABILIZE, ALT_HOLD, LOITER."""

from __future__ import annotations

import math

import numpy as np

from flightstack.frames import quat_to_euler
from flightstack.pilot_input import PilotInput
from scenario import fly_to_hover, make_sim, record


def sticks(sim, **kw) -> None:
    sim.autopilot.set_pilot_input(PilotInput(sim.t_us, **kw))


def test_stabilize_manual_throttle_takeoff_and_self_levelling():
    with make_sim(seed=21) as sim:
        ap = sim.autopilot
        assert sim.wait_until(lambda: ap.estimator.converged and not ap.prearm_failures(), 15)
        sticks(sim, throttle=0.0)
        assert sim.set_mode("STABILIZE").ok and sim.arm().ok
        sticks(sim, throttle=0.62)                      # above mid-stick (hover): climbs
        sim.run_for(4.0)
        assert sim.truth.pos_ned_m[2] < -1.5
        sticks(sim, roll=0.3, throttle=0.5)             # 30 % of ANGLE_MAX right
        sim.run_for(1.0)
        roll_deg = math.degrees(quat_to_euler(sim.truth.quat)[0])
        assert abs(roll_deg - 0.3 * ap.params["ANGLE_MAX"]) < 1.5
        sticks(sim, throttle=0.5)                       # sticks released: levels itself
        sim.run_for(1.0)
        assert abs(math.degrees(quat_to_euler(sim.truth.quat)[0])) < 1.0


def test_throttle_up_in_stabilize_refuses_arming():
    with make_sim(seed=22) as sim:
        ap = sim.autopilot
        assert sim.wait_until(lambda: ap.estimator.converged, 15)
        sticks(sim, throttle=0.8)
        result = sim.arm()
        assert not result.ok and "Throttle" in result.reason


def test_alt_hold_holds_height_with_centred_throttle_and_climbs_on_stick():
    with make_sim(seed=23) as sim:
        fly_to_hover(sim, settle_s=2.0)
        assert sim.set_mode("ALT_HOLD").ok
        sticks(sim)                                     # centred
        _, est, _, _ = record(sim, 5.0)
        assert np.ptp(est[:, 2]) < 0.3
        sticks(sim, throttle=1.0)                       # full up: PILOT_SPEED_UP
        sim.run_for(2.0)
        vz = sim.autopilot.state.vel_ned_mps[2]
        assert abs(-vz - sim.params["PILOT_SPEED_UP"]) < 0.3


def test_loiter_holds_position_and_flies_with_the_sticks():
    with make_sim(seed=24) as sim:
        fly_to_hover(sim, settle_s=2.0)
        assert sim.set_mode("LOITER").ok
        sticks(sim)
        _, est, _, _ = record(sim, 5.0)
        assert np.max(np.linalg.norm(est[:, :2] - est[0, :2], axis=1)) < 0.3
        yaw = quat_to_euler(sim.autopilot.state.quat)[2]
        sticks(sim, pitch=0.5)                          # half forward: half LOIT_SPEED along the heading
        sim.run_for(4.0)
        v = sim.autopilot.state.vel_ned_mps
        expected = 0.5 * sim.params["LOIT_SPEED"] * np.array([math.cos(yaw), math.sin(yaw)])
        assert np.linalg.norm(v[:2] - expected) < 0.3
        sticks(sim)
        sim.run_for(3.0)
        assert np.linalg.norm(sim.autopilot.state.vel_ned_mps[:2]) < 0.2
