"""The MuJoCo Hummingbird: parameters, frames, motors, torque signs, ground contact, wind, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.actuator_command import ActuatorCommand
from flightstack.frames import GRAVITY_MPS2, quat_from_euler, quat_identity, quat_to_euler
from sitl.quad_mujoco import QuadMujoco
from sitl.wind import Wind

NO_WIND = np.zeros(3)


@pytest.fixture
def quad() -> QuadMujoco:
    """A fresh vehicle for every test (a few ms): no test sees the wind, supply voltage or rotor speeds
    another left behind."""
    return QuadMujoco()


def command(u, armed: bool = True) -> ActuatorCommand:
    return ActuatorCommand(t_us=0, armed=armed, motor=np.broadcast_to(np.asarray(u, float), (4,)).copy())


def hover_speed(q: QuadMujoco) -> float:
    return q.params.hover_command * q.params.max_rotor_speed_radps


def airborne(q: QuadMujoco, rotor_speed_radps: float | None = None, quat=None) -> None:
    q.reset(np.random.default_rng(0))
    q.set_state(np.array([0.0, 0.0, -10.0]), np.zeros(3), quat_identity() if quat is None else quat,
                np.zeros(3), None if rotor_speed_radps is None else np.full(4, rotor_speed_radps))


def run(q: QuadMujoco, cmd: ActuatorCommand, steps: int, wind=NO_WIND) -> None:
    for _ in range(steps):
        q.step(cmd, wind)


def test_params_from_mjcf(quad):
    p = quad.params
    assert quad.physics_dt_us == 2500 and p.physics_dt_s == 0.0025
    assert p.mass_kg == pytest.approx(0.68 + 4 * 0.009)
    assert p.body_inertia_kgm2 == pytest.approx((0.007, 0.007, 0.012))
    assert p.arm_length_m == pytest.approx(0.17)
    np.testing.assert_allclose(p.rotor_pos_frd_m, [[0.17, 0, 0], [0, 0.17, 0], [-0.17, 0, 0], [0, -0.17, 0]])
    assert p.rotor_spin_ccw == (True, False, True, False)
    assert p.moment_coeff_m == pytest.approx(0.016)
    assert p.thrust_coeff == 8.54858e-06 and p.max_rotor_speed_radps == 838.0
    assert (p.motor_tau_up_s, p.motor_tau_down_s) == (0.0125, 0.025)
    assert p.hover_command == pytest.approx(0.5407, abs=1e-3)
    assert (p.battery_cells, p.battery_capacity_mah) == (3, 2100.0)


def test_set_state_round_trips_through_truth(quad):
    q = quat_from_euler(0.1, -0.2, 2.0)
    quad.set_state(np.array([1.0, -2.0, -3.0]), np.array([0.5, 0.6, -0.7]), q, np.array([0.1, -0.2, 0.3]))
    t = quad.truth()
    np.testing.assert_allclose(t.pos_ned_m, [1.0, -2.0, -3.0])
    np.testing.assert_allclose(t.vel_ned_mps, [0.5, 0.6, -0.7])
    np.testing.assert_allclose(t.quat * np.sign(t.quat[3]), q * np.sign(q[3]), atol=1e-12)
    np.testing.assert_allclose(t.rate_frd_radps, [0.1, -0.2, 0.3])
    np.testing.assert_allclose(t.airspeed_frd_mps, np.array([0.5, 0.6, -0.7]) @ _dcm(q), atol=1e-12)
    assert not t.on_ground


def _dcm(q: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation
    return Rotation.from_quat(q).as_matrix()


def test_velocity_is_world_frame_and_rates_body_frame(quad):
    heading_east = quat_from_euler(0.0, 0.0, math.radians(90))
    quad.set_state(np.array([0.0, 0.0, -10.0]), np.array([1.0, 0.0, 0.0]), heading_east,
                   np.array([0.0, 0.0, 0.5]), np.zeros(4))
    run(quad, command(0.0, armed=False), 80)          # 0.2 s coasting, nose turning right
    t = quad.truth()
    assert t.pos_ned_m[0] == pytest.approx(0.2, abs=2e-3) and abs(t.pos_ned_m[1]) < 1e-6
    assert quat_to_euler(t.quat)[2] == pytest.approx(math.radians(90) + 0.1, abs=1e-3)
    quad.set_state(np.array([0.0, 0.0, -10.0]), np.zeros(3), heading_east, np.array([0.5, 0.0, 0.0]),
                   np.zeros(4))
    run(quad, command(0.0, armed=False), 80)          # rolling right wing down, heading east
    roll, pitch, yaw = quat_to_euler(quad.truth().quat)
    assert roll == pytest.approx(0.1, abs=1e-3) and abs(pitch) < 1e-3


def test_hover_command_holds_altitude(quad):
    airborne(quad)                                    # rotors start stopped and spin up
    run(quad, command(quad.params.hover_command), 120)
    t = quad.truth()
    assert abs(t.accel_ned_mps2[2]) < 0.05
    np.testing.assert_allclose(t.specific_force_frd_mps2, [0, 0, -GRAVITY_MPS2], atol=0.05)
    np.testing.assert_allclose(quad.rotor_speed_radps, hover_speed(quad), rtol=1e-4)


def test_free_fall_reads_zero_specific_force(quad):
    airborne(quad)
    run(quad, command(0.0, armed=False), 20)
    t = quad.truth()
    np.testing.assert_allclose(t.accel_ned_mps2, [0, 0, GRAVITY_MPS2], atol=0.01)
    np.testing.assert_allclose(t.specific_force_frd_mps2, 0.0, atol=0.01)


def test_rests_on_the_ground(quad):
    quad.reset(np.random.default_rng(0))
    off = command(0.0, armed=False)
    for _ in range(2000):                             # 5 s
        quad.step(off, NO_WIND)
        t = quad.truth()
        assert abs(t.pos_ned_m[2]) < 0.002 and t.on_ground
        np.testing.assert_allclose(t.specific_force_frd_mps2, [0, 0, -GRAVITY_MPS2], atol=0.05)
    assert np.abs(t.vel_ned_mps).max() < 1e-4 and np.abs(t.pos_ned_m[:2]).max() < 1e-4
    assert t.t_us == 2000 * 2500


def test_motor_lag_up_and_down(quad):
    p = quad.params
    airborne(quad)
    run(quad, command(0.6), 5)                        # tau_up = 5 steps
    assert quad.rotor_speed_radps == pytest.approx(0.6 * 838 * (1 - math.exp(-1)))
    run(quad, command(0.6), 200)
    run(quad, command(0.0), 5)                        # 5 steps = tau_down / 2
    down = 1 - quad.rotor_speed_radps[0] / (0.6 * 838)
    assert down == pytest.approx(1 - math.exp(-0.5)) and down < 1 - math.exp(-1)
    assert p.motor_tau_down_s > p.motor_tau_up_s


def test_disarmed_motors_stop_and_commands_clip(quad):
    airborne(quad, hover_speed(quad))
    run(quad, command(0.9, armed=False), 400)
    assert np.all(quad.rotor_speed_radps < 1e-3)
    airborne(quad)
    run(quad, command([2.0, -1.0, np.nan, 1.0]), 400)
    np.testing.assert_allclose(quad.rotor_speed_radps, [838, 0, 0, 838], atol=1e-6)


def test_low_supply_voltage_limits_top_speed(quad):
    airborne(quad)
    quad.set_supply_voltage(quad.params.motor_nominal_voltage_v * 0.9)
    run(quad, command(1.0), 400)
    np.testing.assert_allclose(quad.rotor_speed_radps, 0.9 * 838, rtol=1e-6)
    quad.set_supply_voltage(12.6)
    run(quad, command(1.0), 400)
    np.testing.assert_allclose(quad.rotor_speed_radps, 838, rtol=1e-6)


@pytest.mark.parametrize("delta, axis", [
    ([0.02, 0, 0.02, 0], 2),     # CCW rotors 0, 2 faster → yaw right
    ([0, 0, 0, 0.02], 0),        # left faster than right → roll right
    ([0.02, 0, 0, 0], 1),        # front faster than back → pitch up
])
def test_torque_signs(quad, delta, axis):
    airborne(quad, hover_speed(quad))
    run(quad, command(quad.params.hover_command + np.array(delta)), 40)
    rate = quad.truth().rate_frd_radps
    assert rate[axis] > 0.01
    for tilt_axis in {0, 1} - {axis}:                 # no cross-coupling into the other tilt axes
        assert abs(rate[tilt_axis]) < 0.01 * rate[axis]


def test_tilted_thrust_accelerates_the_way_the_nose_points(quad):
    # Nose down 10° heading east: thrust tips east. FRD pitch is positive nose up.
    airborne(quad, hover_speed(quad), quat_from_euler(0.0, -math.radians(10), math.radians(90)))
    quad.step(command(quad.params.hover_command), NO_WIND)
    a = quad.truth().accel_ned_mps2
    assert a[1] > 1.5 and abs(a[0]) < 1e-6


def test_takeoff_and_land_repeatedly(quad):
    quad.reset(np.random.default_rng(0))
    u_hover = quad.params.hover_command
    thrust = lambda ratio: command(u_hover * math.sqrt(ratio))   # noqa: E731 — thrust ∝ u²
    for _ in range(2):
        run(quad, command(0.0, armed=False), 200)
        assert quad.truth().on_ground
        run(quad, thrust(1.2), 400)                   # climb
        assert not quad.truth().on_ground
        run(quad, thrust(0.8), 400)                   # brake
        top = -quad.truth().pos_ned_m[2]
        assert top > 1.5
        for _ in range(2400):                         # sink until touchdown
            quad.step(thrust(0.95), NO_WIND)
            if quad.truth().on_ground:
                break
        assert quad.truth().vel_ned_mps[2] > 0.5
        for k in range(600):                          # idle near hover thrust, then stop: no rebound
            quad.step(thrust(0.95) if k < 200 else command(0.0, armed=False), NO_WIND)
            assert quad.truth().on_ground
        t = quad.truth()
        assert abs(t.pos_ned_m[2]) < 0.002 and np.abs(t.vel_ned_mps).max() < 0.005
        assert np.abs(t.rate_frd_radps).max() < 1e-3 and abs(t.quat[3]) > 0.9999
        assert np.all(np.isfinite(t.pos_ned_m))


def test_hard_touchdown_does_not_rebound(quad):
    near_hover = quad.params.hover_command * math.sqrt(0.99)
    quad.reset(np.random.default_rng(0))
    quad.set_state(np.array([0.0, 0.0, -0.005]), np.array([0.0, 0.0, 3.0]), quat_identity(), np.zeros(3),
                   np.full(4, near_hover * quad.params.max_rotor_speed_radps))
    sink_m = []
    for _ in range(400):
        quad.step(command(near_hover), NO_WIND)
        t = quad.truth()
        sink_m.append(t.pos_ned_m[2])
        assert t.on_ground or len(sink_m) < 3        # touches down within 2 steps, then stays down
    assert 0.005 < max(sink_m) < 0.025                # feet sink, the hub never reaches the floor


def test_wind_pushes_hovering_vehicle_downwind(quad):
    hover = command(quad.params.hover_command)
    wind_from_north = np.array([-5.0, 0.0, 0.0])     # blowing towards the south
    airborne(quad, hover_speed(quad))
    quad.step(hover, wind_from_north)
    t = quad.truth()
    assert t.accel_ned_mps2[0] < -0.5 and abs(t.accel_ned_mps2[1]) < 1e-6
    np.testing.assert_allclose(t.airspeed_frd_mps, [5.0, 0.0, 0.0], atol=0.02)
    for _ in range(800):                              # attitude held level, 2 s
        quad.step(hover, wind_from_north)
        t = quad.truth()
        quad.set_state(t.pos_ned_m, t.vel_ned_mps, quat_identity(), np.zeros(3))
    assert -5.0 < t.vel_ned_mps[0] < -1.5 and t.pos_ned_m[0] < -1.5   # tends to the wind speed


def test_power_at_hover(quad):
    airborne(quad, hover_speed(quad))
    p = quad.params
    t_hover = p.hover_thrust_per_rotor_n
    induced_w = 4 * math.sqrt(t_hover ** 3 / (2 * p.air_density_kgpm3 * math.pi * p.rotor_radius_m ** 2))
    expected = induced_w / (p.rotor_figure_of_merit * p.motor_efficiency) + p.avionics_power_w
    assert quad.electrical_power_w() == pytest.approx(expected)
    assert 50 < expected < 100


def test_same_seed_same_trajectory():
    def fly(seed: int) -> np.ndarray:
        q = QuadMujoco()
        q.reset(np.random.default_rng(seed))
        wind = Wind(4.0, 30.0, 1.5, np.random.default_rng(seed), q.params.physics_dt_s)
        rng = np.random.default_rng(seed + 1)
        out = []
        for k in range(600):
            u = q.params.hover_command * 1.1 + 0.02 * rng.standard_normal(4)
            q.step(ActuatorCommand(k * 2500, True, u), wind.sample())
            t = q.truth()
            out.append(np.concatenate([t.pos_ned_m, t.quat, t.specific_force_frd_mps2]))
        return np.array(out)
    a, b = fly(7), fly(7)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, fly(8))
