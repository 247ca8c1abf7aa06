"""Issue 4 on the fixed wing: the same navigation filter, fed by the JSBSim plane's sensors (airspeed
included), against JSBSim's ground truth.

No plane autopilot exists yet, so the scripted test pilot of ``tests/plane_pilot.py`` flies the plane on
truth; the filter only watches. It aligns on the runway, the pilot takes off, climbs to 50 m, turns
through the compass and circles in a gusty wind (so that airspeed and GPS make the wind observable).
Every flight is flown twice on the same seed, with the pitot and without: the truth and every other
sensor's noise are the same, so the difference is what airspeed fusion gives.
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
from plane_pilot import fly_pattern

WIND_FROM_DEG = 250.0
WIND_MPS = 5.0
GUST_MPS = 1.0
ON_RUNWAY_S = 5.0
PITOT_HZ = AirspeedConfig().rate_hz


@dataclass
class PlaneFlight:
    t_s: np.ndarray
    pos_err: np.ndarray            # estimate − truth, NED m
    vel_err: np.ndarray
    euler_err_deg: np.ndarray      # roll, pitch, yaw (wrapped)
    wind_est: np.ndarray           # estimated wind, NE m/s (NaN before airspeed fusion)
    wind_true: np.ndarray          # the wind the plane flew in at that step, NE m/s
    tas_innov: np.ndarray          # every airspeed reading tested: (t s, innovation / its predicted σ)
    ins: InertialNav

    def __post_init__(self) -> None:
        for a in (self.t_s, self.pos_err, self.vel_err, self.euler_err_deg, self.wind_est, self.wind_true,
                  self.tas_innov):
            a.setflags(write=False)        # shared by module-scoped fixtures: no test may change them


def fly(seed: int = 3, airspeed: bool = True, gps_outage_s: tuple[float, float] | None = None) -> PlaneFlight:
    """Sit on the runway for ON_RUNWAY_S, then fly the 120 s pattern; record every 4th step."""
    rng = np.random.default_rng(seed)
    plane = PlaneJsbsim()
    plane.reset(rng)
    sensors = SensorSuite(SensorConfig(airspeed=AirspeedConfig(enabled=airspeed)), plane.home, rng.spawn(1)[0],
                          plane.physics_dt_us)
    dt_s = plane.physics_dt_us * 1e-6
    wind = Wind(WIND_MPS, WIND_FROM_DEG, GUST_MPS, rng.spawn(1)[0], dt_s)
    params = default_store()
    ins = InertialNav(params)
    tas_stats, tas_gate = ins.stats["tas"], params["EK_TAS_GATE"]
    wind_now = np.zeros(3)
    rows: list[list[float]] = []
    tas_innov: list[tuple[float, float]] = []

    def observe(truth, k: int) -> None:
        ins.in_air = not truth.on_ground
        tested = tas_stats.accepted + tas_stats.rejected
        est = ins.update(sensors.sample(truth.t_us, truth, None))
        if tas_stats.accepted + tas_stats.rejected != tested:
            tas_innov.append((truth.t_us * 1e-6, tas_stats.test_ratio * tas_gate))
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
    return PlaneFlight(r[:, 0], r[:, 1:4], r[:, 4:7], r[:, 7:10], r[:, 10:12], r[:, 12:14],
                       np.array(tas_innov).reshape(-1, 2), ins)


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


@pytest.fixture(scope="module")
def flights() -> dict[bool, PlaneFlight]:
    """The pattern flown with the pitot (True) and without (False), on the same seed."""
    return {airspeed: fly(airspeed=airspeed) for airspeed in (True, False)}


def test_filter_flies_the_plane_pattern_with_and_without_airspeed(flights):
    """GPS, baro and compass carry the solution either way; airspeed fusion must not degrade it."""
    figures = {}
    for airspeed, flight in flights.items():
        airborne = flight.t_s > flight.t_s[0] + 30.0          # after take-off, climb and the first turn
        att = flight.euler_err_deg[airborne]
        figures[airspeed] = f = {
            "horizontal_m": rms(np.hypot(flight.pos_err[airborne, 0], flight.pos_err[airborne, 1])),
            "vertical_m": rms(flight.pos_err[airborne, 2]),
            "velocity_mps": rms(np.linalg.norm(flight.vel_err[airborne], axis=1)),
            "roll_pitch_deg": rms(att[:, :2]), "yaw_deg": rms(att[:, 2])}
        print(f"\nplane {'with' if airspeed else 'without'} airspeed, airborne RMS: "
              + ", ".join(f"{k} {v:.3f}" for k, v in f.items()))
        assert f["horizontal_m"] < 0.7 and f["vertical_m"] < 0.3 and f["velocity_mps"] < 0.05, f
        assert f["roll_pitch_deg"] < 0.12 and f["yaw_deg"] < 0.25, f
        st = flight.ins.status()
        assert st.healthy and st.converged and flight.ins.yaw_resets == 0
    for key, with_airspeed in figures[True].items():
        assert with_airspeed < 1.5 * figures[False][key] + 0.01, key


def test_airspeed_innovations_are_consistent(flights):
    """Every pitot reading in flight is fused (20 Hz above EK_ARSP_MIN) and its innovations have the spread
    the filter predicts: normalised innovation squared near 1 (a little above: gusts the wind states
    cannot follow), none rejected. Without the pitot nothing is fused."""
    flight = flights[True]
    st = flight.ins.status()
    assert len(flight.tas_innov), "no airspeed reading tested"
    nu = flight.tas_innov[:, 1]
    airborne_s = flight.t_s[-1] - flight.tas_innov[0, 0]
    print(f"\nairspeed: {len(nu)} readings tested over {airborne_s:.1f} s, NIS mean {np.mean(nu ** 2):.2f}, "
          f"max |innovation| {np.abs(nu).max():.2f} σ, {st.rejected['tas']} rejected")
    assert len(nu) > 0.98 * PITOT_HZ * airborne_s
    assert 0.7 < np.mean(nu ** 2) < 2.5
    assert st.since_fused_s["tas"] < 0.2 and st.rejected["tas"] == 0
    without = flights[False].ins.stats["tas"]
    assert len(flights[False].tas_innov) == 0 and without.accepted == without.rejected == 0


def test_wind_is_estimated_from_airspeed_and_gps(flights):
    """Only airspeed makes the wind observable: with the pitot the estimate matches the mean wind
    after the circle; without it the filter has no wind states at all."""
    flight = flights[True]
    late = flight.t_s > flight.t_s[-1] - 30.0               # after the full circle
    est, true = flight.wind_est[late], flight.wind_true[late]
    mean_err = np.hypot(*(est.mean(axis=0) - true.mean(axis=0)))
    err = np.hypot(*(est - true).T)
    print(f"\nwind ({WIND_MPS} m/s from {WIND_FROM_DEG:g} deg, gusts {GUST_MPS} m/s) over the last 30 s: mean "
          f"estimate off by {mean_err:.2f} m/s, RMS error against the gusting wind {rms(err):.2f} m/s")
    assert np.isnan(flight.wind_est[0]).all()                # no wind states on the runway
    assert mean_err < 0.2 and rms(err) < 1.3
    assert np.isnan(flights[False].wind_est).all() and flights[False].ins.status().wind_ne_mps is None


def test_gps_outage_in_flight_degrades_gracefully():
    """20 s without GPS in the circle, with the pitot and without, bounded both ways. Over 20 s the IMU
    alone dead-reckons better (seed 3: worst velocity error 0.43 m/s with airspeed, 0.27 m/s without;
    40 and 75 s outages show the same): airspeed fusion pulls the velocity by the gusts that the wind
    states cannot follow. What the pitot keeps through the outage is its own fusion, every reading, and
    the wind estimate learnt before it."""
    outage = (75.0, 20.0)
    errs = {}
    for airspeed in (True, False):
        f = fly(airspeed=airspeed, gps_outage_s=outage)
        t0 = f.t_s[0] + ON_RUNWAY_S
        during = (f.t_s > t0 + outage[0]) & (f.t_s < t0 + sum(outage))
        errs[airspeed] = (np.linalg.norm(f.vel_err[during], axis=1).max(),
                          np.hypot(f.pos_err[during, 0], f.pos_err[during, 1]).max())
        assert f.ins.healthy                                   # 20 s < EK_HLTH_TOUT
        if airspeed:
            fused = (f.tas_innov[:, 0] > t0 + outage[0]) & (f.tas_innov[:, 0] < t0 + sum(outage))
            assert fused.sum() > 0.98 * PITOT_HZ * outage[1] and f.ins.stats["tas"].rejected == 0
            wind_err = np.hypot(*(f.wind_est[during].mean(axis=0) - f.wind_true[during].mean(axis=0)))
            print(f"\nwind estimate through the outage: mean off by {wind_err:.2f} m/s")
            assert wind_err < 0.5
    print(f"\n20 s GPS outage in the circle: max velocity error {errs[True][0]:.2f} m/s with airspeed, "
          f"{errs[False][0]:.2f} m/s without; max horizontal error {errs[True][1]:.1f} m with, "
          f"{errs[False][1]:.1f} m without")
    assert errs[True][0] < 0.7 and errs[True][1] < 6.0
    assert errs[False][0] < 0.5 and errs[False][1] < 5.0
