"""Landing without GPS and the crash check, in the real SITL (MuJoCo, sensors, EKF, autopilot).

GPS lost in a hover: the estimator failsafe's LAND is flown level (the horizontal estimate drifts without
GPS; holding it leaned the vehicle after the drift, it touched down sliding, tipped onto a rotor at ~35°
and, its estimated horizontal velocity never still, stayed armed for minutes: seeds 5 and 6 here). And
FS_CRASH_CHECK disarms a copter lying upside down with its motors fighting (ArduCopter's crash check)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.copter.crash_check import attitude_error_rad
from flightstack.copter.modes import CopterMode
from flightstack.frames import quat_from_euler, quat_to_euler
from scenario import fly_to_hover, make_sim
from sitl.throw import Hand, Throw


def _tilt_deg(quat) -> float:
    roll, pitch, _ = quat_to_euler(np.asarray(quat))
    return math.degrees(math.acos(math.cos(roll) * math.cos(pitch)))


@pytest.mark.parametrize("seed, settle_s", [(5, 2.7), (5, 3.9), (6, 2.0), (6, 3.9)])
def test_gps_loss_lands_level_and_disarms(seed, settle_s):
    sim = make_sim(seed=seed)
    fly_to_hover(sim, 5.0, settle_s=settle_s)
    ap = sim.autopilot
    events: list[str] = []
    ap.events.subscribe(lambda e: events.append(e.text))
    sim.params.set("SIM_GPS_DISABLE", 1)
    tilt = []
    assert sim.wait_until(lambda: tilt.append(_tilt_deg(sim.truth.quat)) or not ap.armed, 30.0), \
        f"still armed 30 s after the GPS loss, tilted {_tilt_deg(sim.truth.quat):.0f}°"
    assert ap.mode == CopterMode.LAND and "Failsafe: EKF failsafe: position estimate lost" in events
    assert "Disarming motors (land complete)" in events
    assert max(tilt) < 15.0 and _tilt_deg(sim.truth.quat) < 5.0          # measured: level at rest
    assert np.linalg.norm(sim.truth.vel_ned_mps) < 0.1
    sim.close()


@pytest.mark.parametrize("check", [1, 0])
def test_crash_check_disarms_a_copter_lying_upside_down(check):
    """A hand flips the hovering quad (1.5 m) onto its back and slams it down at 4 m/s. It lies there with
    its motors trying to right it; the land detector never sees a rest. With FS_CRASH_CHECK the motors are
    cut 2 s later; without it the vehicle stays armed."""
    sim = make_sim(seed=2)
    sim.params.set("FS_CRASH_CHECK", check)
    fly_to_hover(sim, 1.5, settle_s=2.0)
    ap = sim.autopilot
    events: list[str] = []
    ap.events.subscribe(lambda e: events.append(e.text))
    sim.step_hooks.append(Hand(sim, Throw(math.radians(150), 0.0, np.array([0.0, 0.0, 4.0]), np.zeros(3))))
    sim.run_for(8.0)
    assert _tilt_deg(sim.truth.quat) > 150.0 and sim.truth.pos_ned_m[2] > -0.1        # on its back
    if check:
        assert not ap.armed and "Disarming motors (crash)" in events
        assert any(e.startswith("Crash: Disarming: attitude") for e in events)
    else:
        assert ap.armed and not any(e.startswith("Crash") for e in events)
    sim.close()


def test_attitude_error_is_the_rotation_angle_between_attitudes():
    level, rolled = quat_from_euler(0.0, 0.0, 1.0), quat_from_euler(math.radians(40), 0.0, 1.0)
    assert attitude_error_rad(level, rolled) == pytest.approx(math.radians(40))
    assert attitude_error_rad(level, -level) == pytest.approx(0.0, abs=1e-7)        # q and −q: one attitude
