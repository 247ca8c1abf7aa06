"""Issue 4 on the fixed wing: the same navigation filter, fed by the JSBSim plane's sensors (airspeed
included), against JSBSim's ground truth.

No plane autopilot exists yet, so the scripted test pilot of ``tests/plane_pilot.py`` flies the plane on
truth; the filter only watches. It aligns on the runway, the pilot takes off, climbs to 50 m, turns
through the compass and circles in a gusty wind (so that airspeed and GPS make the wind observable).
Frames: the estimate is NED from the estimator origin (the first GPS fix), the truth NED from home; the
plane boots at home, so both start at the boot position (the plane's CG rests 0.15 m above the ground).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from flightstack.actuator_command import ActuatorCommand
from flightstack.estimation.ins import InertialNav
from flightstack.frames import quat_to_euler
from flightstack.params import default_store
from sitl.airspeed import AirspeedConfig
from sitl.plane_jsbsim import PlaneJsbsim
from sitl.sensor_suite import SensorConfig, SensorSuite
from sitl.wind import Wind
from tests.plane_pilot import fly_pattern

WIND_FROM_DEG = 250.0
WIND_MPS = 5.0
GUST_MPS = 1.0
ON_RUNWAY_S = 5.0


@dataclass
class PlaneFlight:
    t_s: np.ndarray
    pos_err: np.ndarray            # estimate − truth, NED m
    vel_err: np.ndarray
    euler_err_deg: np.ndarray      # roll, pitch, yaw (wrapped)
    wind_est: np.ndarray           # estimated wind, NE m/s (NaN before airspeed fusion)
    wind_true: np.ndarray          # the wind the plane flew in at that step, NE m/s
    ins: InertialNav


def fly(seed: int = 3, airspeed: bool = True, gps_outage_s: tuple[float, float] | None = None) -> PlaneFlight:
    """Sit on the runway for ON_RUNWAY_S, then fly the 120 s pattern; record every 4th step."""
    rng = np.random.default_rng(seed)
    plane = PlaneJsbsim()
    plane.reset(rng)
    sensors = SensorSuite(SensorConfig(airspeed=AirspeedConfig(enabled=airspeed)), plane.home, rng.spawn(1)[0],
                          plane.physics_dt_us)
    dt_s = plane.physics_dt_us * 1e-6
    wind = Wind(WIND_MPS, WIND_FROM_DEG, GUST_MPS, rng.spawn(1)[0], dt_s)
    ins = InertialNav(default_store())
    wind_now = np.zeros(3)
    rows: list[list[float]] = []

    def observe(truth, k: int) -> None:
        ins.in_air = not truth.on_ground
        est = ins.update(sensors.sample(truth.t_us, truth, None))
        if k % 4 == 0 and est.valid and ins.origin is not None:
            d = np.subtract(quat_to_euler(est.quat), quat_to_euler(truth.quat))
            w = ins.status().wind_ne_mps
            rows.append([truth.t_us * 1e-6, *(est.pos_ned_m - truth.pos_ned_m), *(est.vel_ned_mps - truth.vel_ned_mps),
                         *np.degrees((d + math.pi) % (2 * math.pi) - math.pi),
                         *(w if w is not None else (math.nan, math.nan)), *wind_now[:2]])

    idle = ActuatorCommand(0, False, np.zeros(1), np.zeros(3))
    for k in range(round(ON_RUNWAY_S / dt_s)):
        observe(plane.truth(), k)
        plane.step(idle, wind_now)
    assert ins.converged, "the filter must be ready on the runway"
    if gps_outage_s is not None:
        t0_us = plane.truth().t_us
        sensors.gps.inject_outage(t0_us + round(gps_outage_s[0] * 1e6), round(gps_outage_s[1] * 1e6))
    for k, (truth, _) in enumerate(fly_pattern(plane, 120.0, wind_now)):
        observe(truth, k)
        wind_now[:] = wind.sample()                 # the wind for the step about to be taken
    r = np.array(rows)
    return PlaneFlight(r[:, 0], r[:, 1:4], r[:, 4:7], r[:, 7:10], r[:, 10:12], r[:, 12:14], ins)


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


@pytest.fixture(scope="module")
def flight() -> PlaneFlight:
    return fly()


def test_filter_flies_the_plane_pattern_on_gps_baro_compass_and_airspeed(flight):
    airborne = flight.t_s > flight.t_s[0] + 30.0          # after take-off, climb and the first turn
    horiz = np.hypot(flight.pos_err[airborne, 0], flight.pos_err[airborne, 1])
    vert = flight.pos_err[airborne, 2]
    vel = np.linalg.norm(flight.vel_err[airborne], axis=1)
    att = flight.euler_err_deg[airborne]
    st = flight.ins.status()
    print(f"\nplane, airborne: RMS horizontal {rms(horiz):.3f} m, vertical {rms(vert):.3f} m, velocity "
          f"{rms(vel):.3f} m/s, roll/pitch {rms(att[:, :2]):.3f} deg, yaw {rms(att[:, 2]):.3f} deg; airspeed "
          f"readings fused {st.since_fused_s['tas']:.2f} s ago, {st.rejected['tas']} rejected")
    assert rms(horiz) < 0.6 and rms(vert) < 0.5 and rms(vel) < 0.15
    assert rms(att[:, :2]) < 0.5 and rms(att[:, 2]) < 2.0
    assert st.since_fused_s["tas"] < 0.2 and st.rejected["tas"] < 10
    assert st.healthy and st.converged and flight.ins.yaw_resets == 0


def test_wind_is_estimated_from_airspeed_and_gps(flight):
    late = flight.t_s > flight.t_s[-1] - 30.0               # after the full circle
    est, true = flight.wind_est[late], flight.wind_true[late]
    mean_err = np.hypot(*(est.mean(axis=0) - true.mean(axis=0)))
    err = np.hypot(*(est - true).T)
    print(f"\nwind ({WIND_MPS} m/s from {WIND_FROM_DEG:g} deg, gusts {GUST_MPS} m/s) over the last 30 s: mean "
          f"estimate off by {mean_err:.2f} m/s, RMS error against the gusting wind {rms(err):.2f} m/s")
    assert np.isnan(flight.wind_est[0]).all()                # no wind states on the runway
    assert mean_err < 0.5 and rms(err) < 1.5


def test_gps_outage_in_flight_degrades_gracefully():
    """20 s without GPS in the circle: the filter dead-reckons on the IMU, the airspeed and the wind it
    has learnt; the same flight without a pitot is printed beside it (over 20 s the IMU alone is as good:
    the airspeed's value is the bound it keeps on the velocity in longer outages, through gusts the wind
    states cannot follow)."""
    outage = (75.0, 20.0)
    errs = {}
    for airspeed in (True, False):
        f = fly(airspeed=airspeed, gps_outage_s=outage)
        t0 = f.t_s[0] + ON_RUNWAY_S
        during = (f.t_s > t0 + outage[0]) & (f.t_s < t0 + sum(outage))
        errs[airspeed] = (np.linalg.norm(f.vel_err[during], axis=1).max(),
                          np.hypot(f.pos_err[during, 0], f.pos_err[during, 1]).max())
        assert f.ins.healthy                                   # 20 s < EK_HLTH_TOUT
    print(f"\n20 s GPS outage in the circle: max velocity error {errs[True][0]:.2f} m/s with airspeed, "
          f"{errs[False][0]:.2f} m/s without; max horizontal error {errs[True][1]:.1f} m with, "
          f"{errs[False][1]:.1f} m without")
    assert errs[True][0] < 1.5 and errs[True][1] < 15.0 and errs[False][0] < 1.5
