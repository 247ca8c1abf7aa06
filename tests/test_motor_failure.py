"""One motor off in flight (issue 12), in the real SITL (MuJoCo, sensors, EKF, autopilot): the autopilot finds
the dead motor from its own commands and gyros, says so, and descends on the remaining arm's two rotors
with yaw left spinning (flightstack.copter.control.motor_failure, .reduced_attitude). Without that, the
quad flips (103° of tilt) and hits the ground at 10.8 m/s down, 5.5 m/s across, 2.4 s after a failure at 15 m.

The figures asserted were measured on these flights (seed 5, 15 m hover) and carry margins (said in each
test). Detection is on with FD_ACT_EN 1 (off by default: an external push, such as the evaluation suite's
physical throws, held for 10 ms reads like a dead rotor).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.actuator_command import ActuatorCommand
from flightstack.copter.modes import CopterMode
from flightstack.events import Severity
from flightstack.frames import quat_rotate
from scenario import fly_to_hover, make_sim
from sitl.quad_mujoco import QuadMujoco

HOVER_M = 15.0


def _tilt_deg(quat: np.ndarray) -> float:
    """Angle of the thrust axis (body −z) from vertical."""
    up = quat_rotate(quat, np.array([0.0, 0.0, -1.0]))
    return math.degrees(math.acos(min(1.0, max(-1.0, -up[2]))))


@pytest.mark.parametrize("motor", [1, 2])
def test_one_motor_off_is_found_said_and_flown_down_spinning(motor):
    """SIM_ENGINE_FAIL on motor 1 (front: the left/right pair flies, spinning nose-left) or motor 2 (right:
    the front/back pair, spinning nose-right) in a 15 m hover. Found 10 ms after the fault (asserted 50 ms),
    announced CRITICAL, LAND; the thrust axis leans at most 28° (asserted 45°) in the first second and the
    descent is at LAND's speeds; ground contact at 0.7 m/s down (asserted 1.5 m/s, against 10.8 m/s without
    control) and 0.03 m/s across (asserted 0.5), upright (1° of tilt; asserted 10°). The spin settles where
    the rotors' drag holds it: 37 rad/s (asserted 30-45 rad/s), nose-left for CW pairs. Landed and disarmed
    (3 s after contact; asserted 6 s), within 1.6 m of where it failed (asserted 3 m)."""
    sim = make_sim(seed=5)
    sim.params.set("FD_ACT_EN", 1)                  # off by default, as PX4's FD_ACT_EN
    ap = sim.autopilot
    fly_to_hover(sim, HOVER_M, settle_s=2.0)
    events = []
    ap.events.subscribe(events.append)
    here = sim.truth.pos_ned_m.copy()
    t0_us = sim.t_us
    sim.params.set("SIM_ENGINE_FAIL", 1 << (motor - 1))
    assert sim.wait_until(lambda: ap.mode == CopterMode.LAND, 0.05)
    said = [e for e in events if e.text == f"Motor {motor} failed: descending, yaw spinning"]
    assert said and said[0].severity == Severity.CRITICAL and said[0].t_us - t0_us < 50_000
    tilts, yaw_rates, vel = [], [], None

    def touched() -> bool:
        nonlocal vel
        truth = sim.truth
        if truth.on_ground:
            return True
        tilts.append(_tilt_deg(truth.quat))
        yaw_rates.append(truth.rate_frd_radps[2])
        vel = truth.vel_ned_mps.copy()
        return False
    assert sim.wait_until(touched, 25.0), f"still {-sim.truth.pos_ned_m[2]:.1f} m up"
    print(f"\nmotor {motor}: max tilt {max(tilts):.1f}°, contact {vel[2]:.2f} m/s down, "
          f"{np.hypot(*vel[:2]):.2f} m/s across, tilt {tilts[-1]:.1f}°, yaw rate {yaw_rates[-1]:.1f} rad/s")
    assert max(tilts) < 45.0 and vel[2] < 1.5 and np.hypot(*vel[:2]) < 0.5 and tilts[-1] < 10.0
    spin = np.array(yaw_rates[-400:])                    # the last second before contact
    assert np.all(30.0 < np.abs(spin)) and np.all(np.abs(spin) < 45.0)
    assert np.sign(spin[-1]) == (-1 if motor in (1, 3) else 1)
    assert sim.wait_until(lambda: not ap.armed, 6.0) and sim.truth.on_ground
    assert np.linalg.norm(sim.truth.pos_ned_m[:2] - here[:2]) < 3.0
    assert _tilt_deg(sim.truth.quat) < 10.0


def test_a_weak_motor_and_hard_flying_are_not_called_a_failure():
    """70 % thrust on motor 1, then 20 m legs at 10 m/s and a landing: the largest deficit either check sees
    is 0.30 of a rotor's thrust against the 0.6 it takes — no announcement, no LAND until asked."""
    sim = make_sim(seed=5)
    sim.params.set("FD_ACT_EN", 1)                  # off by default, as PX4's FD_ACT_EN
    ap = sim.autopilot
    fly_to_hover(sim, 10.0, settle_s=2.0)
    events = []
    ap.events.subscribe(events.append)
    sim.params.set("SIM_ENGINE_FAIL", 1)
    sim.params.set("SIM_ENGINE_MUL", 0.7)
    start = ap.state.pos_ned_m.copy()
    for leg in ([20.0, 0.0, 0.0], [20.0, 20.0, -5.0], [0.0, 0.0, 0.0]):
        assert ap.goto(start + np.array(leg), speed_mps=10.0).ok
        sim.run_for(6.0)
        assert ap.mode == CopterMode.GUIDED
    assert ap.set_mode("LAND").ok
    assert sim.wait_until(lambda: not ap.armed, 25.0)
    assert ap.motor_failure.failed is None and not [e for e in events if "failed" in e.text]


def test_the_model_damps_yaw_with_the_rotor_drag_at_the_hubs():
    """The MJCF's rotor drag, taken at each rotor hub (moving at r l in yaw): a body spinning at 20 rad/s with
    the rotors at hover speed (reaction torques cancelling) slows at Σω c_d l² r / I_zz."""
    quad = QuadMujoco()
    p = quad.params
    omega = math.sqrt(p.hover_thrust_per_rotor_n / p.thrust_coeff)
    quad.set_state(np.array([0.0, 0.0, -10.0]), np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]),
                   np.array([0.0, 0.0, 20.0]), np.full(4, omega))
    expected = -4 * omega * p.rotor_drag_coeff * p.arm_length_m ** 2 * 20.0 / p.inertia_kgm2[2]
    r0 = quad.truth().rate_frd_radps[2]
    quad.step(ActuatorCommand(0, True, np.full(4, omega / p.max_rotor_speed_radps)), np.zeros(3))
    measured = (quad.truth().rate_frd_radps[2] - r0) / p.physics_dt_s
    assert measured == pytest.approx(expected, rel=0.01), (measured, expected)
