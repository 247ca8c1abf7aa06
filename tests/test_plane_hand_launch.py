"""Hand launch of the fixed wing, as ArduPlane does it (TKOFF_THR_MINACC > 0), in the real JSBSim SITL:
a hand (a JSBSim external force) holds the plane at shoulder height and throws it; the autopilot, armed in
TAKEOFF with the motor off, detects the throw on its estimate's acceleration, starts the motor
TKOFF_THR_DELAY later and climbs out wings level. With TKOFF_THR_MINACC 0 the take-off stays a runway
take-off (tests/test_plane_modes.py and tests/test_plane_mission.py fly it)."""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as m

from flightstack.cli import build_parser
from flightstack.frames import ned_to_geodetic, quat_to_euler
from flightstack.navigation.mission import Cmd, Frame, MissionItem, MissionType
from flightstack.plane.modes import PlaneMode
from flightstack.plane.navigation.launch import CONFIRM_WINDOW_S, LaunchDetector, LaunchEvent, LaunchThresholds
from flightstack.plane.navigation.takeoff import TakeoffPhase
from mavlink_sitl import SitlThread
from mission_gcs import Gcs
from sitl.frontend import config_from_args
from sitl.hand_launch import HOLD_HEIGHT_M, Hand, HandPhase, HandThrow
from sitl.simulation import SimConfig, Simulation

TAKEOFF_ALT_M = 30.0
MIN_ACCEL_MPS2 = 15.0          # ArduPlane's suggestion for a hand launch
DELAY_DS = 4                   # 0.4 s: longer than any push (≤ 0.35 s), so the motor starts after release


def test_launch_detector_follows_arduplanes_sequence():
    det = LaunchDetector(LaunchThresholds(min_accel_mps2=15.0, delay_s=0.2, min_ground_speed_mps=5.0))
    assert det.update(0, 14.0, 0.0, 0.0, 0.0) is None                        # a nudge is no throw
    assert det.update(20_000, 30.0, 1.0, 0.0, 0.0) is LaunchEvent.THROW
    assert det.update(200_000, 0.0, 9.0, 0.0, 0.0) is None and not det.launched   # within the delay
    assert det.update(220_000, 0.0, 9.0, math.radians(40), 0.0) is None      # banked 40°: not yet
    assert det.update(240_000, 0.0, 9.0, 0.0, math.radians(10)) is LaunchEvent.LAUNCHED and det.launched
    slow = LaunchDetector(LaunchThresholds(15.0, 0.2, 5.0))
    slow.update(0, 20.0, 0.0, 0.0, 0.0)
    assert slow.update(round((0.2 + CONFIRM_WINDOW_S) * 1e6), 0.0, 3.0, 0.0, 0.0) is None
    assert slow.update(round((0.21 + CONFIRM_WINDOW_S) * 1e6), 0.0, 3.0, 0.0, 0.0) is LaunchEvent.EXPIRED
    assert slow.update(3_000_000, 20.0, 0.0, 0.0, 0.0) is LaunchEvent.THROW  # waiting for a new throw


class LaunchRecorder:
    """Per physics step (sim thread): sim time, hand phase, motor command, motor shaft power, on the ground,
    truth height above the ground, true airspeed, armed, bank angle."""

    def __init__(self) -> None:
        self.rows: list[tuple] = []

    def __call__(self, sim: Simulation) -> None:
        t = sim.truth
        self.rows.append((sim.time_s, sim.vehicle.hand.phase, float(sim.autopilot.throttle),
                          sim.vehicle.shaft_power_w, t.on_ground, -float(t.pos_ned_m[2]),
                          float(np.linalg.norm(t.airspeed_frd_mps)), sim.autopilot.armed, quat_to_euler(t.quat)[0]))


def heartbeat(gcs: Gcs) -> None:
    gcs.send(m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, m.MAV_STATE_ACTIVE, 3))


def set_param(gcs: Gcs, name: str, value: float) -> None:
    gcs.send(m.MAVLink_param_set_message(1, 1, name.encode(), value, m.MAV_PARAM_TYPE_REAL32))
    end = time.monotonic() + 5.0
    while time.monotonic() < end:
        msg = gcs.recv({"PARAM_VALUE"}, 0.5)
        if msg is not None and msg.param_id == name:
            assert msg.param_value == pytest.approx(value)
            return
    raise AssertionError(f"no PARAM_VALUE for {name}")


def command(gcs: Gcs, cmd: int, *params: float) -> int | None:
    p = (list(params) + [0.0] * 7)[:7]
    gcs.send(m.MAVLink_command_long_message(1, 1, cmd, 0, *p))
    end = time.monotonic() + 3.0
    while time.monotonic() < end:
        ack = gcs.recv({"COMMAND_ACK"}, 0.5)
        if ack is not None and ack.command == cmd:
            return ack.result
    return None


def test_a_thrown_plane_climbs_out_over_mavlink():
    """As a ground station: TKOFF_THR_MINACC set, TAKEOFF mode, arm; the motor stays off in the hand, the
    throw is announced, and the plane climbs to TKOFF_ALT without touching the ground."""
    with SitlThread(["udpin:127.0.0.1:0"], speedup=0, vehicle="plane", launch="hand", seed=3) as sitl:
        rec = LaunchRecorder()
        sitl.sim.step_hooks.append(rec)
        gcs = Gcs(sitl.endpoint.local_addresses[0][1])
        try:
            heartbeat(gcs)
            for name, value in (("TKOFF_THR_MINACC", MIN_ACCEL_MPS2), ("TKOFF_THR_DELAY", DELAY_DS),
                                ("TKOFF_ALT", TAKEOFF_ALT_M)):
                set_param(gcs, name, value)
            assert sitl.wait(lambda: sitl.ap.estimator.converged, 30.0)
            assert command(gcs, m.MAV_CMD_DO_SET_MODE, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                           PlaneMode.TAKEOFF) == m.MAV_RESULT_ACCEPTED
            deadline = time.monotonic() + 30.0
            while command(gcs, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) != m.MAV_RESULT_ACCEPTED:
                assert time.monotonic() < deadline, "the plane never armed"
                heartbeat(gcs)
                time.sleep(0.2)
            takeoff = sitl.ap.tasks[PlaneMode.TAKEOFF]
            end = time.monotonic() + 60.0
            while not takeoff.done and sitl.sim.time_s < 60.0:
                assert time.monotonic() < end, "the climb-out took too long in wall time"
                heartbeat(gcs)
                gcs.recv({"STATUSTEXT"}, 0.2)
                sitl.check()
            assert takeoff.done, f"no climb to TKOFF_ALT: {sitl.sim.truth.pos_ned_m}"
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                gcs.recv({"STATUSTEXT"}, 0.2)
            texts = [msg.text for msg in gcs.received("STATUSTEXT")]
            mode = sitl.ap.mode
        finally:
            gcs.close()
    assert mode == PlaneMode.TAKEOFF
    assert any(t.startswith("Launch detected") for t in texts) and any(t.startswith("Launched") for t in texts), texts
    t_s, phase, throttle, power, on_ground, height, airspeed, armed, roll = (np.array(c) for c in zip(*rec.rows))
    held = phase == HandPhase.HOLD
    armed_in_hand = held & armed
    assert np.ptp(t_s[armed_in_hand]) >= 1.0, "the hand threw before it had waited a second armed"
    in_hand = phase != HandPhase.RELEASED
    assert np.all(throttle[in_hand] == 0.0) and np.all(power[in_hand] == 0.0), "the motor ran in the hand"
    assert not on_ground.any(), "the plane touched the ground"
    released = ~in_hand
    i_release = int(np.argmax(released))
    i_motor = int(np.argmax(throttle > 0.0))
    assert i_motor > i_release
    lost_m = height[i_release] - height[released].min()
    top = HOLD_HEIGHT_M + TAKEOFF_ALT_M
    i_top = int(np.argmax(height >= top - 2.0))
    climb_s = t_s[i_top] - t_s[i_release]
    level = released & (height < HOLD_HEIGHT_M + 10.0)        # below TKOFF_LVL_ALT: wings level
    bank_deg = math.degrees(np.abs(roll[level]).max())
    print(f"hand launch (seed 3): released at {height[i_release]:.2f} m, {airspeed[i_release]:.1f} m/s; "
          f"motor on {t_s[i_motor] - t_s[i_release]:.2f} s later at {airspeed[i_motor]:.1f} m/s; "
          f"height lost after release {lost_m:.2f} m; bank below 10 m ≤ {bank_deg:.1f}°; "
          f"{TAKEOFF_ALT_M:.0f} m reached {climb_s:.1f} s after release")
    assert height[i_top] >= top - 2.0 and i_top > i_release
    assert lost_m < 1.0 and airspeed[i_motor] >= 9.0
    assert climb_s < 10.0 and bank_deg < 10.0


def test_without_a_throw_the_motor_stays_off_and_the_plane_stays_armed():
    """Armed in TAKEOFF with TKOFF_THR_MINACC set and a thrower who never throws: no motor, no take-off,
    and no auto-disarm (DISARM_DELAY) while it waits."""
    sim = Simulation(SimConfig(vehicle="plane", seed=4, speedup=0, launch="hand"))
    hand = sim.vehicle.hand
    hand.throw = replace(hand.throw, wait_after_arm_s=math.inf)
    ap = sim.autopilot
    sim.params.set("TKOFF_THR_MINACC", MIN_ACCEL_MPS2, persist=False)
    assert sim.wait_until(lambda: ap.estimator.converged, 30)
    assert ap.set_mode("TAKEOFF").ok and ap.arm().ok
    motor = []
    sim.step_hooks.append(lambda s: motor.append((s.autopilot.throttle, s.vehicle.shaft_power_w)))
    sim.run_for(ap.params["DISARM_DELAY"] + 3.0)
    assert ap.armed and ap.mode == PlaneMode.TAKEOFF
    assert ap.tasks[PlaneMode.TAKEOFF].run.phase is TakeoffPhase.LAUNCH
    assert not np.any(np.array(motor))
    assert abs(-sim.truth.pos_ned_m[2] - HOLD_HEIGHT_M) < 0.01      # still in the hand


def test_the_throw_is_seeded_and_the_launch_option_is_the_planes():
    throws = [Simulation(SimConfig(vehicle="plane", seed=s, launch="hand")).vehicle.throw for s in (7, 7, 8)]
    assert throws[0] == throws[1] != throws[2]
    with pytest.raises(ValueError, match="plane only"):
        Simulation(SimConfig(vehicle="quad", launch="hand"))
    args = build_parser().parse_args(["sitl", "--vehicle", "plane", "--launch", "hand", "--no-log"])
    assert config_from_args(args).launch == "hand"
    assert config_from_args(build_parser().parse_args(["sitl", "--no-log"])).launch == "runway"


def test_a_missions_nav_takeoff_is_hand_launched_too():
    """AUTO: a mission's NAV_TAKEOFF waits for the throw the same way, then the mission goes on."""
    sim = Simulation(SimConfig(vehicle="plane", seed=5, speedup=0, launch="hand"))
    ap = sim.autopilot
    texts: list[str] = []
    ap.events.subscribe(lambda e: texts.append(e.text))
    sim.params.set("TKOFF_THR_MINACC", MIN_ACCEL_MPS2, persist=False)
    sim.params.set("TKOFF_THR_DELAY", DELAY_DS, persist=False)
    assert sim.wait_until(lambda: ap.estimator.converged, 30)
    lat, lon, _ = ned_to_geodetic(np.array([1500.0, 0.0, 0.0]), sim.config.home)
    rel = Frame.GLOBAL_RELATIVE_ALT_INT
    items = [MissionItem(0, rel, int(Cmd.NAV_WAYPOINT)), MissionItem(1, rel, int(Cmd.NAV_TAKEOFF), z=25.0),
             MissionItem(2, rel, int(Cmd.NAV_WAYPOINT), x=round(lat * 1e7), y=round(lon * 1e7), z=40.0)]
    ap.missions.replace(MissionType.MISSION, items)
    assert ap.arm().ok and ap.mission_start().ok
    rec = LaunchRecorder()
    sim.step_hooks.append(rec)
    assert sim.wait_until(lambda: ap.auto.current_seq == 2, 30), (texts, sim.truth.pos_ned_m)
    t_s, phase, throttle, power, on_ground, height, *_ = (np.array(c) for c in zip(*rec.rows))
    in_hand = phase != HandPhase.RELEASED
    assert in_hand.any() and np.all(power[in_hand] == 0.0) and not on_ground.any()
    assert height[-1] >= HOLD_HEIGHT_M + 25.0 - 2.5
    assert any(t.startswith("Launched") for t in texts), texts
    sim.close()


def test_a_weak_level_throw_still_climbs_out_wings_level():
    """10 m/s, level, 0.3 s: the slowest throw that climbs out for every seed tried (1–6); at 9.5 m/s two
    of six drop a wing at the stall and crash, at 8.5 m/s all do."""
    sim = Simulation(SimConfig(vehicle="plane", seed=6, speedup=0, launch="hand"))
    v = sim.vehicle
    v.hand = Hand(HandThrow(wait_after_arm_s=1.0, push_s=0.3, release_speed_mps=10.0, climb_angle_rad=0.0,
                            pitch_rad=v.throw.pitch_rad), v.hand.hold_ned_m, 0.0, v.params.mass_kg)
    ap = sim.autopilot
    for name, value in (("TKOFF_THR_MINACC", MIN_ACCEL_MPS2), ("TKOFF_THR_DELAY", DELAY_DS), ("TKOFF_ALT", 15.0)):
        sim.params.set(name, value, persist=False)
    assert sim.wait_until(lambda: ap.estimator.converged, 30)
    assert ap.set_mode("TAKEOFF").ok and ap.arm().ok
    rec = LaunchRecorder()
    sim.step_hooks.append(rec)
    assert sim.wait_until(lambda: ap.tasks[PlaneMode.TAKEOFF].done, 20)
    _, phase, _, _, on_ground, height, _, _, roll = (np.array(c) for c in zip(*rec.rows))
    released = phase == HandPhase.RELEASED
    lost_m = height[int(np.argmax(released))] - height[released].min()
    bank_deg = math.degrees(np.abs(roll[released & (height < HOLD_HEIGHT_M + 10.0)]).max())
    print(f"weak throw: height lost {lost_m:.2f} m, bank ≤ {bank_deg:.1f}°")
    assert not on_ground.any() and lost_m < 0.3 and bank_deg < 10.0
