"""Fault injection (sitl.faults): every SIM_* fault injected in flight, in the real SITL (MuJoCo, sensors,
EKF, autopilot), with the outcome asserted — and the two ways users inject them: MAVProxy's ``param set``
and PX4's MAV_CMD_INJECT_FAILURE from pymavlink, over real UDP on loopback.

The in-process flights hover at 10 m in GUIDED (seed 5) and then set the parameters through the vehicle's
own parameter table, the path a PARAM_SET takes; the figures they assert were measured on these flights
and carry margins (say which in each test).
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as m

from flightstack.actuator_command import ActuatorCommand
from flightstack.command_result import Result
from flightstack.copter.copter import Copter
from flightstack.copter.modes import CopterMode
from flightstack.estimation.ins import InertialNav
from flightstack.frames import geodetic_to_ned, ned_to_geodetic, quat_to_euler, wrap_pi
from flightstack.navigation.mission import Cmd, MissionResult, MissionType, home_item, waypoint
from flightstack.params import default_store
from mavlink_sitl import Gcs, SitlThread, mavproxy_session
from scenario import hover_with_events, make_sim
from sitl.simulation import SimConfig, Simulation, WindConfig

HOVER_M = 10.0


def _hover(seed: int = 5):
    return hover_with_events(seed, HOVER_M, settle_s=3.0)


def _set(sim: Simulation, **values: float) -> None:
    for name, value in values.items():
        sim.params.set(name, value)


def _yaw_rad(quat) -> float:
    return float(quat_to_euler(np.asarray(quat))[2])


# ------------------------------------------------------------------------------------------ the table
def test_sim_params_sit_in_the_vehicle_table_and_load_from_the_parameter_file(tmp_path):
    """Registered after the autopilot's own (whose order is unchanged), saved with them, and a SIM_ value in
    the ``--params`` file acts from the start (as ArduPilot SITL keeps SIM_ in its EEPROM)."""
    own = default_store().names()
    path = tmp_path / "sitl.parm"
    path.write_text("SIM_GPS_DISABLE 1\nSIM_WIND_SPD 3\n")
    with Simulation(SimConfig(seed=1, speedup=0, params_path=path)) as sim:
        names = sim.params.names()
        assert names[:len(own)] == own and "SIM_ENGINE_FAIL" in names[len(own):]
        assert sim.params["SIM_GPS_DISABLE"] == 1 and sim.params["SIM_WIND_SPD"] == 3
        sim.run_for(2.0)
        assert not sim.autopilot.health.present("gps") and sim.autopilot.health.healthy("baro")
        assert np.linalg.norm(sim.wind_ned_mps) == pytest.approx(3.0)
    windy = SimConfig(seed=1, speedup=0, params_path=path, wind=WindConfig(6.0, 90.0))
    with Simulation(windy) as sim:                                  # a wind given by --wind wins over the file's
        sim.step()
        assert sim.params["SIM_WIND_SPD"] == 6.0 and sim.wind_ned_mps == pytest.approx([0.0, -6.0, 0.0])


def test_plane_engine_fail_takes_its_shaft_power():
    """The plane's one motor: SIM_ENGINE_FAIL 1 (SIM_ENGINE_MUL 0 by default, ArduPilot's) at full throttle on
    the runway — the propeller, at speed before, winds down (JSBSim's engine given no power)."""
    with Simulation(SimConfig(vehicle="plane", seed=1, speedup=0)) as sim:
        assert sim.params.definition("SIM_ENGINE_FAIL").max == 1
        full = ActuatorCommand(t_us=0, armed=True, motor=np.ones(1), servo=np.zeros(3))
        for _ in range(round(1.0 / (sim.dt_us * 1e-6))):
            sim.vehicle.step(full, np.zeros(3))
        spinning = sim.vehicle.prop_speed_radps
        sim.params.set("SIM_ENGINE_FAIL", 1)
        for _ in range(round(1.0 / (sim.dt_us * 1e-6))):
            sim.vehicle.step(full, np.zeros(3))
        assert spinning > 300.0 and sim.vehicle.prop_speed_radps < 0.5 * spinning, \
            (spinning, sim.vehicle.prop_speed_radps)


def test_fault_noise_is_seeded_and_leaves_the_other_streams_alone():
    """Extra IMU noise draws from its own stream of the seed: the same seed gives the same noisy readings,
    and the barometer's readings are those of the unfaulted run (on the ground, disarmed: same physics)."""
    runs = []
    for gyro_rnd_dps in (2.0, 2.0, 0.0):
        with make_sim(seed=3) as sim:
            sim.params.set("SIM_GYR1_RND", gyro_rnd_dps)
            gyro, baro = [], []
            for _ in range(400):
                sim.step()
                gyro.append(sim.last_sample.imu.gyro_radps.copy())
                if sim.last_sample.baro is not None:
                    baro.append(sim.last_sample.baro.pressure_pa)
            runs.append((np.array(gyro), np.array(baro)))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.std(runs[0][0] - runs[2][0]) > 0.02
    assert np.array_equal(runs[0][1], runs[2][1])


def test_inject_failure_is_denied_when_disabled_and_unsupported_without_a_simulator():
    """PX4's gate SYS_FAILURE_EN (off by default); a vehicle with no failure injector (a real one) answers
    UNSUPPORTED."""
    params = default_store()
    real = Copter(params, InertialNav(params))
    assert real.inject_failure(m.FAILURE_UNIT_SENSOR_GPS, m.FAILURE_TYPE_OFF, 0).result is Result.DENIED
    params.set("SYS_FAILURE_EN", 1)
    assert real.inject_failure(m.FAILURE_UNIT_SENSOR_GPS, m.FAILURE_TYPE_OFF, 0).result is Result.UNSUPPORTED


# ------------------------------------------------------------------------------------------ sensors
def test_gps_loss_lands_on_the_estimator_failsafe():
    """SIM_GPS_DISABLE: GPS health goes bad within its 1 s timeout, the estimator loses position (measured
    5 s of dead reckoning), EKF_FS_ACT LANDs it near where it was (dead reckoning: measured 2.2 m; asserted 5 m), and it disarms."""
    sim, events = _hover()
    ap = sim.autopilot
    here = sim.truth.pos_ned_m.copy()
    _set(sim, SIM_GPS_DISABLE=1)
    assert sim.wait_until(lambda: not ap.health.healthy("gps"), 1.3)
    assert sim.wait_until(lambda: ap.mode == CopterMode.LAND, 8.0)
    assert "Failsafe: EKF failsafe: position estimate lost" in events
    assert sim.wait_until(lambda: not ap.armed, 20.0) and sim.truth.on_ground
    assert np.linalg.norm(sim.truth.pos_ned_m[:2] - here[:2]) < 5.0


def test_gps_glitch_is_rejected_by_the_estimator_until_its_failsafe_lands():
    """SIM_GPS_GLITCH_X of 50 m north: the estimator's GPS gate rejects every fix and the vehicle stays put
    (measured 0.1 m) until the rejection outlasts its retry time; then the estimator failsafe lands it."""
    sim, events = _hover()
    ap = sim.autopilot
    here = sim.truth.pos_ned_m.copy()
    lat, _, _ = ned_to_geodetic(np.array([50.0, 0.0, 0.0]), sim.config.home)
    _set(sim, SIM_GPS_GLITCH_X=lat - sim.config.home[0])
    rejected = ap.estimator.stats["gps_pos"].rejected
    drift = []
    assert sim.wait_until(lambda: drift.append(np.linalg.norm(sim.truth.pos_ned_m - here)) or ap.mode == CopterMode.LAND,
                          8.0)
    assert max(drift) < 1.0 and len(drift) * sim.dt_us * 1e-6 > 4.0
    assert ap.estimator.stats["gps_pos"].rejected > rejected + 30                # ≈ 10 Hz fixes for ~5 s
    assert "Failsafe: EKF failsafe: position estimate lost" in events


def test_baro_failure_holds_height_on_gps_and_baro_drift_pulls_it_down():
    """SIM_BARO_DISABLE: baro health bad, the height holds on GPS (measured ±0.1 m over 6 s). Back, and
    SIM_BARO_DRIFT 1 m/s for 8 s: the estimator's gate rejects the drifting baro for its retry time (5 s),
    then resets onto it, and the vehicle truly sinks (measured 3.0 m two seconds after the drift stops;
    asserted 1.5-6 m) while it believes it holds 10 m."""
    sim, _ = _hover()
    ap = sim.autopilot
    _set(sim, SIM_BARO_DISABLE=1)
    assert sim.wait_until(lambda: not ap.health.healthy("baro"), 0.7)
    heights = []
    sim.wait_until(lambda: heights.append(-sim.truth.pos_ned_m[2]) and False, 6.0)
    assert max(abs(h - HOVER_M) for h in heights) < 0.5 and ap.estimator.healthy
    _set(sim, SIM_BARO_DISABLE=0)
    sim.run_for(2.0)
    before = -sim.truth.pos_ned_m[2]
    rejected = ap.estimator.stats["baro"].rejected
    _set(sim, SIM_BARO_DRIFT=1.0)
    sim.run_for(5.0)
    assert ap.estimator.stats["baro"].rejected - rejected > 150          # 50 Hz readings, ~4 s of them
    sim.run_for(3.0)
    _set(sim, SIM_BARO_DRIFT=0.0)
    sim.run_for(2.0)
    sunk = before + sim.truth.pos_ned_m[2]
    assert 1.5 < sunk < 6.0, sunk
    assert abs(ap.home_ned_m[2] - ap.state.pos_ned_m[2] - HOVER_M) < 1.0       # it thinks it is still at 10 m


def test_compass_failure_and_heading_error_leave_yaw_on_the_gyros():
    """SIM_MAG1_FAIL: compass health bad, yaw held (measured 0.1° truth drift in 8 s). SIM_MAG_ERROR 60°:
    the estimator rejects every compass reading (innovation gate) and yaw stays (asserted within 3°)."""
    sim, _ = _hover()
    ap = sim.autopilot
    yaw0 = _yaw_rad(sim.truth.quat)
    _set(sim, SIM_MAG1_FAIL=1)
    assert sim.wait_until(lambda: not ap.health.healthy("mag"), 0.7)
    sim.run_for(8.0)
    assert abs(wrap_pi(_yaw_rad(sim.truth.quat) - yaw0)) < np.radians(3.0)
    _set(sim, SIM_MAG1_FAIL=0, SIM_MAG_ERROR=60.0)
    stats = ap.estimator.stats["mag"]
    accepted = stats.accepted
    sim.run_for(8.0)
    assert ap.health.healthy("mag") and stats.accepted - accepted < 5 and stats.rejecting_since_us is not None
    assert abs(wrap_pi(_yaw_rad(sim.truth.quat) - yaw0)) < np.radians(3.0)
    assert abs(wrap_pi(_yaw_rad(ap.state.quat) - _yaw_rad(sim.truth.quat))) < np.radians(3.0)


def test_imu_noise_increase_is_flown_through():
    """SIM_GYR1_RND 2°/s, SIM_ACC1_RND 1 m/s²: the IMU's sample scatter grows more than tenfold and the
    vehicle still holds its hover (measured 0.4 m; asserted 1.5 m) on a healthy estimator."""
    sim, _ = _hover()

    def scatter(seconds: float) -> tuple[float, float]:
        gyro, accel = [], []
        sim.wait_until(lambda: gyro.append(sim.last_sample.imu.gyro_radps.copy())
                       or accel.append(sim.last_sample.imu.accel_mps2.copy()) and False, seconds)
        return float(np.std(np.diff(gyro, axis=0))), float(np.std(np.diff(accel, axis=0)))

    quiet = scatter(1.0)
    here = sim.truth.pos_ned_m.copy()
    _set(sim, SIM_GYR1_RND=2.0, SIM_ACC1_RND=1.0)
    noisy = scatter(1.0)
    assert noisy[0] > 10 * quiet[0] and noisy[1] > 10 * quiet[1], (quiet, noisy)
    drift = []
    sim.wait_until(lambda: drift.append(np.linalg.norm(sim.truth.pos_ned_m - here)) and False, 12.0)
    assert max(drift) < 1.5 and sim.autopilot.estimator.healthy and sim.autopilot.mode == CopterMode.GUIDED


# ------------------------------------------------------------------------------------------ power, air, motors
def test_battery_sag_takes_the_low_battery_failsafe():
    """SIM_BATT_RES_OHM 0.3: the pack sags from 12.2 V to 10.0 V at hover power (below BATT_LOW_VOLT 10.2,
    above BATT_CRT_VOLT 9.9); after the 5 s persistence the low-battery failsafe flies RTL."""
    sim, events = _hover()
    ap = sim.autopilot
    assert ap.health.battery_voltage_v > 12.0
    _set(sim, SIM_BATT_RES_OHM=0.3)
    assert sim.wait_until(lambda: ap.health.battery_voltage_v < ap.params["BATT_LOW_VOLT"], 1.0)
    assert sim.wait_until(lambda: ap.mode == CopterMode.RTL, 6.0)
    assert any(e.startswith("Failsafe: Battery low") for e in events)


def test_wind_step_is_held_against():
    """SIM_WIND_SPD 8 m/s from the east (SIM_WIND_DIR 90), a step in flight: the wind is 8 m/s westward the
    next step, the vehicle leans into it (east-side down, measured ≈ 10° of roll) and holds its position
    (measured 0.4 m; asserted 1.5 m)."""
    sim, _ = _hover()
    here = sim.truth.pos_ned_m.copy()
    _set(sim, SIM_WIND_SPD=8.0, SIM_WIND_DIR=90.0)
    sim.step()
    assert sim.wind_ned_mps == pytest.approx([0.0, -8.0, 0.0], abs=1e-9)
    drift = []
    sim.wait_until(lambda: drift.append(np.linalg.norm(sim.truth.pos_ned_m - here)) and False, 10.0)
    roll = quat_to_euler(sim.truth.quat)[0]
    assert max(drift) < 1.5 and np.degrees(roll) > 5.0, (max(drift), np.degrees(roll))


def test_motor_at_70_percent_keeps_control_and_finishes_a_mission():
    """SIM_ENGINE_FAIL 1 with SIM_ENGINE_MUL 0.7 (motor 1 gives 70 % thrust) in the hover: motor 1 is
    driven faster than the others to make up for it (by ≈ 1/√0.7), and an AUTO mission — three waypoints
    15 m apart, then LAND at the last — is flown to the end, each waypoint reached, landed and disarmed."""
    sim, _ = _hover()
    ap = sim.autopilot
    _set(sim, SIM_ENGINE_FAIL=1, SIM_ENGINE_MUL=0.7)
    sim.run_for(3.0)
    speeds = sim.vehicle.rotor_speed_radps
    assert speeds[0] > 1.1 * max(speeds[1:]), speeds
    origin = ap.estimator.origin
    items = [home_item(*origin)]
    for i, (n, e) in enumerate([(15.0, 0.0), (15.0, 15.0), (0.0, 15.0)], 1):
        lat, lon, _ = ned_to_geodetic(np.array([n, e, 0.0]), origin)
        items.append(waypoint(i, lat, lon, HOVER_M))
    items.append(waypoint(4, items[-1].lat_deg, items[-1].lon_deg, 0.0, Cmd.NAV_LAND))
    assert ap.missions.replace(MissionType.MISSION, items)[0] is MissionResult.ACCEPTED
    assert ap.mission_start(0, 0).ok
    task = ap.auto
    reached = []

    def done() -> bool:
        while task.reached:
            reached.append((task.reached.popleft(), sim.truth.pos_ned_m.copy()))
        return not ap.armed
    assert sim.wait_until(done, 60.0)
    assert [seq for seq, _ in reached][:3] == [1, 2, 3]
    offset = geodetic_to_ned(*origin, sim.config.home)
    for seq, pos in reached[:3]:
        target = geodetic_to_ned(items[seq].lat_deg, items[seq].lon_deg, origin[2], origin) + offset
        assert np.linalg.norm(pos[:2] - target[:2]) < ap.params["WPNAV_RADIUS"] + 1.5
    assert sim.truth.on_ground


# ------------------------------------------------------------------------------------------ over MAVLink
def test_mavproxy_param_set_sim_engine_fail_weakens_a_motor(tmp_path):
    """``param set SIM_ENGINE_MUL 0.7`` and ``param set SIM_ENGINE_FAIL 1`` typed into MAVProxy: the
    values are the vehicle's, and in the hover motor 1 now spins faster than the others to hold it."""
    with mavproxy_session(tmp_path, speedup=4.0) as (sitl, mp):
        sitl.wait_armable()
        for line in ("mode GUIDED", "arm throttle", "takeoff 5"):
            mp.send(line)
        assert sitl.wait(lambda: sitl.altitude_m > 4.7, 20)
        mp.send("param set SIM_ENGINE_MUL 0.7")
        mp.send("param set SIM_ENGINE_FAIL 1")
        assert sitl.wait(lambda: sitl.sim.params["SIM_ENGINE_FAIL"] == 1
                         and sitl.sim.params["SIM_ENGINE_MUL"] == pytest.approx(0.7), 5)
        deadline = time.monotonic() + 10.0       # MAVProxy shows its cache: 0.0 until the PARAM_VALUE echo lands
        while True:
            mp.send("param show SIM_ENGINE_FAIL")
            if float(mp.expect(r"SIM_ENGINE_FAIL\s+(\S+)")[1]) == 1.0:
                break
            assert time.monotonic() < deadline, "MAVProxy never showed SIM_ENGINE_FAIL 1"
            time.sleep(0.5)
        assert sitl.wait(lambda: (s := sitl.sim.vehicle.rotor_speed_radps)[0] > 1.1 * max(s[1:]), 5)
        assert sitl.wait(lambda: abs(sitl.altitude_m - 5.0) < 0.5, 5)


def _ack(gcs: Gcs, unit: int, ftype: int, instance: int = 0) -> int:
    ack = gcs.command(m.MAV_CMD_INJECT_FAILURE, unit, ftype, instance)
    assert ack is not None, "no COMMAND_ACK"
    return ack.result


def test_inject_failure_from_pymavlink_and_link_faults():
    """MAV_CMD_INJECT_FAILURE over UDP: DENIED until SYS_FAILURE_EN is set by PARAM_SET, then GPS OFF is
    ACCEPTED, shows as SIM_GPS_DISABLE 1 (PARAM_VALUE) and GPS health goes bad; motor 2 WRONG degrades it;
    a type not simulated is UNSUPPORTED. MAVLINK_SIGNAL DELAYED holds every datagram 0.5 s each way (the
    next command's round trip ≥ 1 s), and SIM_LINK_LOSS 100 silences the link until the GCS-loss failsafe
    (FS_GCS_TIMEOUT 2 s) flies RTL."""
    with SitlThread(["udpin:127.0.0.1:0"], speedup=4.0) as sitl, \
            Gcs(f"udpout:127.0.0.1:{sitl.endpoint.local_addresses[0][1]}") as gcs:
        gcs.heartbeat()
        gcs.wait_heartbeat()
        sitl.wait_armable()
        assert _ack(gcs, m.FAILURE_UNIT_SENSOR_GPS, m.FAILURE_TYPE_OFF) == m.MAV_RESULT_DENIED
        for name, value in (("SYS_FAILURE_EN", 1.0), ("FS_GCS_TIMEOUT", 2.0)):
            gcs.mav.param_set_send(1, 1, name.encode(), value, m.MAV_PARAM_TYPE_REAL32)
            assert gcs.recv("PARAM_VALUE", 3, lambda p, n=name: p.param_id == n) is not None

        assert _ack(gcs, m.FAILURE_UNIT_SENSOR_GPS, m.FAILURE_TYPE_OFF) == m.MAV_RESULT_ACCEPTED
        assert gcs.recv("PARAM_VALUE", 3, lambda p: p.param_id == "SIM_GPS_DISABLE" and p.param_value == 1)
        assert sitl.wait(lambda: sitl.ap.health.present("gps") and not sitl.ap.health.healthy("gps"), 5)
        assert _ack(gcs, m.FAILURE_UNIT_SENSOR_GPS, m.FAILURE_TYPE_OK) == m.MAV_RESULT_ACCEPTED
        assert _ack(gcs, m.FAILURE_UNIT_SYSTEM_MOTOR, m.FAILURE_TYPE_WRONG, 2) == m.MAV_RESULT_ACCEPTED
        assert sitl.sim.params["SIM_ENGINE_FAIL"] == 2 and sitl.sim.params["SIM_ENGINE_MUL"] == 0.7
        assert _ack(gcs, m.FAILURE_UNIT_SENSOR_GPS, m.FAILURE_TYPE_SLOW) == m.MAV_RESULT_UNSUPPORTED
        assert _ack(gcs, m.FAILURE_UNIT_SYSTEM_MOTOR, m.FAILURE_TYPE_OK, 2) == m.MAV_RESULT_ACCEPTED
        assert sitl.wait(lambda: sitl.ap.health.healthy("gps"), 5)

        assert _ack(gcs, m.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL, m.FAILURE_TYPE_DELAYED) == m.MAV_RESULT_ACCEPTED
        time.sleep(1.0)                                          # the ACK itself left before the delay began
        gcs.drain()
        sent_s = time.monotonic()
        ack = gcs.command(m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION, timeout_s=4.0, tries=1)
        assert ack is not None and time.monotonic() - sent_s >= 1.0
        sitl.sim.params.set("SIM_LINK_DELAY", 0.0)

        sitl.wait_armable()
        gcs.heartbeat()
        gcs.drain()
        assert gcs.set_mode("GUIDED").result == m.MAV_RESULT_ACCEPTED
        assert gcs.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == m.MAV_RESULT_ACCEPTED
        assert gcs.command(m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0).result == m.MAV_RESULT_ACCEPTED
        assert sitl.wait(lambda: sitl.altitude_m > 4.7, 20)
        gcs.heartbeat()
        sitl.sim.params.set("SIM_LINK_LOSS", 100.0)
        gcs.drain()
        lost_s = time.monotonic()
        while time.monotonic() - lost_s < 3.0 and sitl.ap.mode != CopterMode.RTL:
            gcs.heartbeat()                                      # sent, and lost on the way
            time.sleep(0.2)
        assert sitl.ap.mode == CopterMode.RTL and gcs.conn.recv_match(blocking=False) is None
        assert sitl.sim.faults.link.lost > 10
