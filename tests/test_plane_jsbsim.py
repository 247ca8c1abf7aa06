"""The JSBSim plane: figures, rest on the runway, takeoff and pattern flight on a scripted truth pilot,
strapdown consistency of the truth, wind, control signs, power and determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.actuator_command import ActuatorCommand
from flightstack.estimation.output_predictor import OutputPredictor
from flightstack.frames import (GRAVITY_MPS2, quat_conjugate, quat_multiply, quat_rotate, quat_to_euler,
                                quat_to_rotvec, wrap_pi)
from plane_pilot import ScriptedPilot, fly_pattern
from sitl.plane_jsbsim import DEFAULT_HOME, PlaneJsbsim

DT_S = 0.0025
STEPS_PER_S = 400


def _record(plane: PlaneJsbsim, seconds: float, wind=None, pilot=None) -> dict[str, np.ndarray]:
    rows = {k: [] for k in ("t", "pos", "vel", "quat", "rate", "sf", "air", "ground", "power", "throttle")}
    for truth, cmd in fly_pattern(plane, seconds, wind, pilot):
        for key, value in (("t", truth.t_us * 1e-6), ("pos", truth.pos_ned_m), ("vel", truth.vel_ned_mps),
                           ("quat", truth.quat), ("rate", truth.rate_frd_radps),
                           ("sf", truth.specific_force_frd_mps2), ("air", truth.airspeed_frd_mps),
                           ("ground", truth.on_ground), ("throttle", cmd.motor[0])):
            rows[key].append(value)
        rows["power"].append(plane.electrical_power_w() if rows["t"][-1] > 0 else math.nan)
    return {k: np.array(v) for k, v in rows.items()}


@pytest.fixture(scope="module")
def pattern() -> dict[str, np.ndarray]:
    """The whole 120 s scripted pattern from a standing start (≈ 2.5 s of wall time), read-only: the tests
    share it, so none may change it for the next."""
    run = _record(PlaneJsbsim(), 120.0)
    for values in run.values():
        values.setflags(write=False)
    return run


def _at(run: dict, t_s: float) -> int:
    return int(np.searchsorted(run["t"], t_s))


def _euler_deg(run: dict, i: int) -> np.ndarray:
    return np.degrees(quat_to_euler(run["quat"][i]))


def test_figures():
    plane = PlaneJsbsim()
    p = plane.params
    assert (plane.name, plane.motor_count, plane.servo_count, plane.physics_dt_us) == ("plane", 1, 3, 2500)
    assert p.mass_kg == pytest.approx(2.5, rel=1e-6)
    assert p.wingspan_m == pytest.approx(2.0, rel=1e-6) and p.wing_area_m2 == pytest.approx(0.40, rel=1e-6)
    assert p.max_shaft_power_w == 300.0 and p.battery_cells == 4
    assert plane.home == DEFAULT_HOME


def test_rest_on_runway_is_still_level_and_reads_minus_g():
    plane = PlaneJsbsim(runway_heading_deg=30.0)
    idle = ActuatorCommand(t_us=0, armed=False, motor=np.array([1.0]), servo=np.zeros(3))
    for _ in range(2 * STEPS_PER_S):                 # disarmed: full throttle asked, nothing happens
        plane.step(idle, np.zeros(3))
    t = plane.truth()
    assert t.on_ground and t.t_us == 2 * STEPS_PER_S * 2500
    roll, pitch, yaw = np.degrees(quat_to_euler(t.quat))
    assert abs(roll) < 0.05 and abs(pitch) < 0.05 and yaw == pytest.approx(30.0, abs=0.01)
    np.testing.assert_allclose(t.vel_ned_mps, 0.0, atol=2e-4)
    np.testing.assert_allclose(t.rate_frd_radps, 0.0, atol=1e-5)
    np.testing.assert_allclose(t.pos_ned_m[:2], 0.0, atol=1e-3)
    assert -0.16 < t.pos_ned_m[2] < -0.14              # CG 0.16 m above the wheels, springs loaded ~1 cm
    np.testing.assert_allclose(t.specific_force_frd_mps2, [0.0, 0.0, -GRAVITY_MPS2], atol=3e-3)
    assert plane.electrical_power_w() == pytest.approx(plane.params.avionics_power_w)
    assert plane.prop_speed_radps == 0.0


def test_takeoff_and_climb(pattern):
    airborne = np.flatnonzero(~pattern["ground"])
    lift_off = airborne[0]
    assert pattern["t"][lift_off] < 5.0
    assert 10.0 < np.linalg.norm(pattern["air"][lift_off]) < 18.0
    assert np.all(~pattern["ground"][lift_off + STEPS_PER_S:])          # never touches down again
    height = pattern["pos"][0, 2] - pattern["pos"][:, 2]
    assert height[_at(pattern, 10.0)] > 15.0 and height[_at(pattern, 20.0)] > 45.0


def test_holds_altitude_airspeed_and_turns(pattern):
    height = pattern["pos"][0, 2] - pattern["pos"][:, 2]
    hold = slice(_at(pattern, 25.0), _at(pattern, 95.0))
    assert np.all(np.abs(height[hold] - 50.0) < 3.0)
    airspeed = np.linalg.norm(pattern["air"], axis=1)
    for t_s, heading_deg in ((38.0, 90.0), (53.0, 180.0), (68.0, -90.0), (112.0, -90.0)):
        i = _at(pattern, t_s)
        assert abs(math.degrees(wrap_pi(math.radians(_euler_deg(pattern, i)[2] - heading_deg)))) < 3.0
    assert np.all(np.abs(airspeed[_at(pattern, 33.0):_at(pattern, 40.0)] - 18.0) < 1.0)
    assert np.all(np.abs(airspeed[_at(pattern, 101.0):_at(pattern, 105.0)] - 15.0) < 1.5)
    assert np.all(np.abs(airspeed[_at(pattern, 109.0):_at(pattern, 113.0)] - 22.0) < 1.5)
    # The circle: steady 25° bank and about the coordinated-turn rate g tan(φ) / V (the pilot's sideslip
    # loop leaves ~1° of slip, whose side force makes the turn ~5 % wider).
    for i in range(_at(pattern, 80.0), _at(pattern, 94.0), STEPS_PER_S):
        roll_deg = _euler_deg(pattern, i)[0]
        assert roll_deg == pytest.approx(25.0, abs=1.0)
        vel = pattern["vel"][i]
        yaw_rate = np.linalg.norm(quat_rotate(pattern["quat"][i], pattern["rate"][i])[2])
        assert yaw_rate == pytest.approx(GRAVITY_MPS2 * math.tan(math.radians(roll_deg))
                                         / np.linalg.norm(vel), rel=0.08)


def _strapdown_errors(run: dict, i0: int, i1: int) -> tuple[float, float, float]:
    """Max velocity (m/s), attitude (deg) and position (m) error of the flightstack INS mechanization fed
    with truth rate and specific force from sample ``i0`` to ``i1`` (truth sample k drives step k → k+1)."""
    op = OutputPredictor(tuple(run["quat"][i0]), tuple(run["vel"][i0]), tuple(run["pos"][i0]))
    dv = da = dp = 0.0
    for k in range(i0, i1):
        wx, wy, wz = (run["rate"][k] * DT_S).tolist()
        fx, fy, fz = (run["sf"][k] * DT_S).tolist()
        op.propagate(wx, wy, wz, fx, fy, fz, DT_S)
        dv = max(dv, float(np.max(np.abs(np.array(op.v) - run["vel"][k + 1]))))
        dp = max(dp, float(np.max(np.abs(np.array(op.p) - run["pos"][k + 1]))))
        angle = quat_to_rotvec(quat_multiply(np.array(op.q), quat_conjugate(run["quat"][k + 1])))
        da = max(da, math.degrees(float(np.linalg.norm(angle))))
    return dv, da, dp


@pytest.mark.parametrize("t0_s", [0.0, 59.0])
def test_truth_rates_and_specific_force_integrate_to_truth(pattern, t0_s):
    """60 s of flat-earth strapdown on the truth's own rate and specific force (from standing on the
    runway through the takeoff and two turns, then the circle and the speed changes) stays on the truth.
    Measured: ≤ 0.02 m/s, ≤ 1e-4 deg, ≤ 0.15 m."""
    i0 = _at(pattern, t0_s)
    dv, da, dp = _strapdown_errors(pattern, i0, i0 + 60 * STEPS_PER_S)
    assert dv < 0.05 and da < 0.01 and dp < 0.5


def test_wind_shows_in_airspeed():
    wind = np.array([-5.0, 3.0, 0.5])
    run = _record(PlaneJsbsim(), 30.0, wind=wind)
    later = slice(_at(run, 1.0), None)
    air_ned = np.array([quat_rotate(q, a) for q, a in zip(run["quat"][later], run["air"][later])])
    np.testing.assert_allclose(run["vel"][later] - air_ned, np.broadcast_to(wind, air_ned.shape), atol=1e-6)
    north = slice(_at(run, 21.0), _at(run, 24.9))          # flying north into the 5 m/s headwind
    airspeed = np.linalg.norm(run["air"][north], axis=1)
    groundspeed = np.linalg.norm(run["vel"][north], axis=1)
    assert np.all(airspeed > 15.0) and np.all(groundspeed < airspeed - 3.0)


def test_servo_signs_are_positive_body_moments():
    plane = PlaneJsbsim()
    pilot = ScriptedPilot(dt_s=DT_S)
    for _ in fly_pattern(plane, 22.0, pilot=pilot):
        pass
    for axis in range(3):
        for _ in fly_pattern(plane, 3.0, pilot=pilot):       # settle in level flight
            pass
        before = plane.truth().rate_frd_radps[axis]
        cmd = pilot.command(plane.truth())
        cmd.servo[axis] = 1.0 if axis != 1 else cmd.servo[1] + 0.3
        for _ in range(40):                                  # 0.1 s
            plane.step(cmd, np.zeros(3))
        assert plane.truth().rate_frd_radps[axis] - before > 0.1, f"servo {axis}"


def test_power_follows_throttle_and_supply(pattern):
    power, throttle = pattern["power"][1:], pattern["throttle"][1:]
    full = throttle == 1.0
    assert np.all(power > 0.0)
    np.testing.assert_allclose(power[full][STEPS_PER_S:2 * STEPS_PER_S], 300.0 / 0.8 + 3.0)   # power-limited
    cruise = power[_at(pattern, 33.0):_at(pattern, 40.0)]
    assert np.all((cruise > 30.0) & (cruise < 150.0))
    plane = PlaneJsbsim()
    plane.set_supply_voltage(0.5 * plane.params.motor_nominal_voltage_v)
    cmd = ActuatorCommand(t_us=0, armed=True, motor=np.array([1.0]), servo=np.zeros(3))
    for _ in range(STEPS_PER_S):
        plane.step(cmd, np.zeros(3))
    assert plane.shaft_power_w == pytest.approx(300.0 / 8.0)


def test_deterministic_across_instances_and_resets():
    a, b = PlaneJsbsim(), PlaneJsbsim()
    for _ in fly_pattern(b, 3.0):                 # dirty b, then reset it
        pass
    b.reset(np.random.default_rng(1))
    ra, rb = _record(a, 8.0), _record(b, 8.0)
    for key in ra:
        np.testing.assert_array_equal(ra[key], rb[key], err_msg=key)
