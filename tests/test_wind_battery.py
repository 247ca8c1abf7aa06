"""Wind (steady + Gauss-Markov gusts) and the LiPo battery, and the battery's drain in a hover against
momentum theory worked out from first principles."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.actuator_command import ActuatorCommand
from flightstack.frames import quat_identity
from sitl.battery import MAH_PER_AS, Battery
from sitl.quad_mujoco import QuadMujoco
from sitl.wind import VERTICAL_GUST_RATIO, Wind

# The Hummingbird's power figures as models/hummingbird/README.md states them, typed in here so that the
# hover check below does not lean on sitl.quad_mujoco's own constants or formula.
ROTOR_RADIUS_M = 8 * 0.0254 / 2                  # 8-inch propellers
FIGURE_OF_MERIT = 0.6                            # assumption
MOTOR_ESC_EFFICIENCY = 0.8                       # assumption
AVIONICS_W = 3.0                                 # assumption
AIR_DENSITY_KGPM3 = 1.225                        # ISA sea level


def samples(wind: Wind, n: int) -> np.ndarray:
    return np.array([wind.sample() for _ in range(n)])


@pytest.mark.parametrize("from_deg, expected", [(0, [-5, 0, 0]), (90, [0, -5, 0]), (180, [5, 0, 0]),
                                                (270, [0, 5, 0])])
def test_steady_wind_blows_from_the_given_direction(from_deg, expected):
    w = Wind(5.0, from_deg, 0.0, np.random.default_rng(0), 0.0025)
    np.testing.assert_allclose(samples(w, 10), np.tile(expected, (10, 1)), atol=1e-12)


def test_gust_statistics():
    dt_s, tau_s, gust = 0.05, 2.0, 1.5
    w = Wind(4.0, 45.0, gust, np.random.default_rng(1), dt_s, correlation_time_s=tau_s)
    x = samples(w, 200_000)                          # 10 000 s, 5 000 correlation times
    steady = 4.0 * np.array([-math.sqrt(0.5), -math.sqrt(0.5), 0.0])
    np.testing.assert_allclose(x.mean(axis=0), steady, atol=0.1 * gust)
    np.testing.assert_allclose(x.std(axis=0), gust * np.array([1, 1, VERTICAL_GUST_RATIO]), rtol=0.05)
    g = x - steady
    lag1 = (g[1:] * g[:-1]).mean(axis=0) / (g * g).mean(axis=0)
    np.testing.assert_allclose(lag1, math.exp(-dt_s / tau_s), atol=0.01)


def test_wind_is_deterministic_and_read_only():
    a = samples(Wind(3.0, 10.0, 1.0, np.random.default_rng(5), 0.0025), 10_000)
    b = samples(Wind(3.0, 10.0, 1.0, np.random.default_rng(5), 0.0025), 10_000)
    np.testing.assert_array_equal(a, b)
    w = Wind(3.0, 10.0, 1.0, np.random.default_rng(5), 0.0025)
    with pytest.raises(ValueError):
        w.sample()[0] = 0.0


def test_gusts_continue_across_blocks():
    w = Wind(0.0, 0.0, 1.0, np.random.default_rng(2), 0.0025)
    x = samples(w, 3 * 4096 + 10)
    jumps = np.abs(np.diff(x, axis=0))
    assert jumps.max() < 6 * math.sqrt(1 - math.exp(-2 * 0.0025 / 2.0))   # no reset at block edges


def test_full_battery_at_rest():
    b = Battery()
    assert b.voltage_v == pytest.approx(12.6) and b.remaining_frac == 1.0 and b.consumed_mah == 0.0
    b.step(0.0, 1.0)
    assert b.current_a == 0.0 and b.voltage_v == pytest.approx(12.6)


def test_voltage_sags_under_load():
    b = Battery(internal_resistance_ohm=0.06)
    b.step(100.0, 0.0025)
    ocv = b.open_circuit_voltage_v
    assert b.voltage_v < ocv
    assert b.voltage_v * b.current_a == pytest.approx(100.0)
    assert b.voltage_v == pytest.approx(ocv - b.current_a * 0.06)


def test_voltage_falls_with_consumption():
    b = Battery()
    volts, consumed = [], []
    for _ in range(8):                                # 8 × 100 s at 72 W: about 1.4 Ah of 2.1
        b.step(72.0, 100.0)
        volts.append(b.open_circuit_voltage_v)
        consumed.append(b.consumed_mah)
    assert np.all(np.diff(volts) <= 0) and volts[-1] < 11.4
    assert np.all(np.diff(consumed) > 0)
    assert b.remaining_frac == pytest.approx(1 - b.consumed_mah / 2100)


def test_coulomb_count():
    b = Battery(internal_resistance_ohm=0.0)
    for _ in range(400):
        b.step(126.0, 0.0025)                         # 10 A for 1 s
    assert b.consumed_mah == pytest.approx(10.0 / 3.6, rel=1e-3)


def test_empty_battery_floors_and_bad_input_is_safe():
    b = Battery(initial_frac=0.01)
    for _ in range(100):
        b.step(500.0, 10.0)
    assert b.remaining_frac == 0.0
    assert math.isfinite(b.voltage_v) and b.voltage_v > 0.0 and b.current_a > 0.0
    b.step(1e9, 0.0025)                               # beyond what the pack can deliver: OCV / 2
    assert b.voltage_v == pytest.approx(b.open_circuit_voltage_v / 2)
    for p in (-50.0, float("nan")):
        b.step(p, 0.0025)
        assert b.current_a == 0.0 and math.isfinite(b.voltage_v)


def test_hover_drain_matches_momentum_theory():
    """Hold the MuJoCo Hummingbird in a hover (open loop at its hover command; it must neither climb nor
    sink, so the rotors carry exactly the weight) and drain the pack through the SITL's chain (vehicle
    power → battery → supply voltage). Momentum theory for an actuator disc: a rotor of thrust T and disc
    area A accelerates the air through it to the induced velocity v = sqrt(T / (2 ρ A)) and takes the
    power T v = T^1.5 / sqrt(2 ρ A); the pack delivers that over figure of merit and motor efficiency,
    plus the avionics. The weight comes from the MJCF's masses as MuJoCo loaded them."""
    quad = QuadMujoco()
    quad.reset(np.random.default_rng(0))
    model = quad.model
    weight_n = float(np.sum(model.body_mass)) * float(-model.opt.gravity[2])
    disc_m2 = math.pi * ROTOR_RADIUS_M ** 2
    ideal_w = 4 * (weight_n / 4) ** 1.5 / math.sqrt(2 * AIR_DENSITY_KGPM3 * disc_m2)
    expected_w = ideal_w / (FIGURE_OF_MERIT * MOTOR_ESC_EFFICIENCY) + AVIONICS_W

    p = quad.params
    hover_radps = p.hover_command * p.max_rotor_speed_radps
    quad.set_state(np.array([0.0, 0.0, -10.0]), np.zeros(3), quat_identity(), np.zeros(3), np.full(4, hover_radps))
    battery = Battery(capacity_mah=p.battery_capacity_mah, cells=p.battery_cells,
                      internal_resistance_ohm=p.battery_internal_resistance_ohm)
    command = ActuatorCommand(t_us=0, armed=True, motor=np.full(4, p.hover_command))
    dt_s, seconds = quad.physics_dt_us * 1e-6, 20.0
    energy_j = 0.0
    for _ in range(round(seconds / dt_s)):
        quad.step(command, np.zeros(3))
        battery.step(quad.electrical_power_w(), dt_s)
        quad.set_supply_voltage(battery.voltage_v)
        energy_j += battery.voltage_v * battery.current_a * dt_s
    truth = quad.truth()
    assert abs(truth.vel_ned_mps[2]) < 0.05 and abs(truth.pos_ned_m[2] + 10.0) < 0.3, truth.pos_ned_m
    drawn_w = energy_j / seconds
    mean_current_a = battery.consumed_mah / MAH_PER_AS / seconds
    print(f"\nhover: weight {weight_n:.3f} N, momentum theory {expected_w:.2f} W, drawn {drawn_w:.2f} W "
          f"({mean_current_a:.2f} A at {battery.voltage_v:.2f} V)")
    assert drawn_w == pytest.approx(expected_w, rel=0.005)
    assert mean_current_a * battery.voltage_v == pytest.approx(expected_w, rel=0.01)   # the coulomb count
    assert 70.0 < expected_w < 74.0                                  # the vehicle README's "≈ 72 W"
