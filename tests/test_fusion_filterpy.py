"""The hand-written scalar Kalman update (:meth:`ErrorStateEkf.fuse_scalar`: baro, compass, airspeed and
synthetic sideslip) against filterpy's ``KalmanFilter.update``, on the same numbers.

The filter's GPS path fuses through ``KalmanFilter.update`` (Joseph form, ``x`` zero before, then injected);
the scalar readings bypass it for speed (K = P hᵀ / S, P −= K S Kᵀ). One JSBSim plane flight (runway,
take-off, climb, gusty wind) runs the real :class:`InertialNav`, with call-through spies on
``InertialNav._fuse_scalar`` (sparse row h, innovation, noise R, P and nominal state before and after) and
``ErrorStateEkf.inject`` (the error state the hand path injects). Each recorded fusion is replayed through
``KalmanFilter.update`` with x = 0, the same P, H, R and innovation. Short sensor faults (baro step, compass
heading error, pitot offset, a side gust) make each stream fail its innovation gate for a while.

Tolerance, for every element: |Δ| ≤ 1e-12 absolute and ≤ 1e-12 of the prior standard deviations
(σ_i for the error state, σ_i σ_j for the covariance, σ from the diagonal of P before the update).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from flightstack.actuator_command import ActuatorCommand
from flightstack.estimation.eskf import N_STATES, ErrorStateEkf
from flightstack.estimation.ins import InertialNav
from flightstack.params import default_store
from sitl.airspeed import AirspeedConfig
from sitl.plane_jsbsim import PlaneJsbsim
from sitl.sensor_suite import SensorConfig, SensorSuite
from sitl.wind import Wind
from plane_pilot import fly_pattern

TOL = 1e-12
SENSORS = ("baro", "mag", "tas", "beta")
GATE_PARAM = {"baro": "EK_HGT_GATE", "mag": "EK_MAG_GATE", "tas": "EK_TAS_GATE", "beta": "EK_TAS_GATE"}
NOMINAL = ("q", "v", "p", "bg", "ba", "bb", "gb", "g0", "wind")
ON_RUNWAY_S = 5.0
PATTERN_S = 24.0
# faults, in seconds of the pattern (heading still the runway's, north): each shorter than EK_RETRY_S
BARO_STEP = (12.0, 13.0, 250.0)             # +250 Pa: the baro reads ~21 m low
MAG_FAULT = (14.0, 15.0, 30.0)              # compass heading off by 30 deg
PITOT_FAULT = (16.0, 17.0, 150.0)           # +150 Pa differential pressure: airspeed reads high
SIDE_GUST = (18.0, 20.0, 15.0)              # 15 m/s gust from the west, across the nose: sideslip


@dataclass
class Fusion:
    """One call of ``InertialNav._fuse_scalar`` as the filter made it."""
    sensor: str | None                      # None: the ungated zero-position fusion before a GPS origin
    h: tuple[tuple[int, float], ...]
    innov: float
    r_var: float
    P0: np.ndarray
    P1: np.ndarray
    nominal0: list
    nominal1: list
    injected: list[tuple[list[float], float]]     # (dx, scale) passed to inject during the call
    rejected: bool
    test_ratio: float


def _nominal(ekf: ErrorStateEkf) -> list:
    return [getattr(ekf, name) for name in NOMINAL]      # inject() rebinds these, never mutates them


def _flat(nominal: list) -> np.ndarray:
    return np.hstack([np.atleast_1d(x) for x in nominal])


def _within(diff: np.ndarray, sd: np.ndarray) -> float:
    """Largest |diff| over its tolerance TOL · min(1, σ) (absolute and relative to the prior σ; a state of
    zero variance must agree exactly): ≤ 1 passes."""
    with np.errstate(divide="ignore"):
        return float(np.max(np.divide(np.abs(diff), TOL * np.minimum(1.0, sd), out=np.zeros(diff.shape),
                                      where=diff != 0.0)))


@pytest.fixture(scope="module")
def fusions() -> list[Fusion]:
    """Every scalar fusion of a 5-s runway wait and a 24-s flight of the plane, with the faults above."""
    records: list[Fusion] = []
    injected: list[tuple[list[float], float]] = []
    fuse_scalar, inject = InertialNav._fuse_scalar, ErrorStateEkf.inject

    def spy_inject(ekf, dx, scale=1.0):
        injected.append((list(dx), scale))
        inject(ekf, dx, scale)

    def spy_fuse_scalar(nav, sensor, h, innov, var, t_h):
        ekf = nav._ekf
        P0, nominal0 = ekf.kf.P.copy(), _nominal(ekf)
        rejected0 = nav.stats[sensor].rejected if sensor else 0
        injected.clear()
        fuse_scalar(nav, sensor, h, innov, var, t_h)
        records.append(Fusion(sensor, h, innov, var, P0, ekf.kf.P.copy(), nominal0, _nominal(ekf),
                              list(injected), bool(sensor) and nav.stats[sensor].rejected > rejected0,
                              nav.stats[sensor].test_ratio if sensor else 0.0))

    rng = np.random.default_rng(3)
    plane = PlaneJsbsim()
    plane.reset(rng)
    sensors = SensorSuite(SensorConfig(airspeed=AirspeedConfig(enabled=True)), plane.home, rng.spawn(1)[0],
                          plane.physics_dt_us)
    dt_s = plane.physics_dt_us * 1e-6
    wind = Wind(5.0, 250.0, 1.0, rng.spawn(1)[0], dt_s)
    wind_now = np.zeros(3)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(InertialNav, "_fuse_scalar", spy_fuse_scalar)
        mp.setattr(ErrorStateEkf, "inject", spy_inject)
        nav = InertialNav(default_store())
        idle = ActuatorCommand(0, False, np.zeros(1), np.zeros(3))
        for _ in range(round(ON_RUNWAY_S / dt_s)):
            truth = plane.truth()
            nav.in_air = not truth.on_ground
            nav.update(sensors.sample(truth.t_us, truth, None))
            plane.step(idle, wind_now)
        assert nav.converged
        for k, (truth, _) in enumerate(fly_pattern(plane, PATTERN_S, wind_now)):
            t_s = k * dt_s
            nav.in_air = not truth.on_ground
            sensors.mag.inject_heading_bias_deg(MAG_FAULT[2] if MAG_FAULT[0] <= t_s < MAG_FAULT[1] else 0.0)
            sensors.airspeed.config.offset_pa = PITOT_FAULT[2] if PITOT_FAULT[0] <= t_s < PITOT_FAULT[1] else 0.0
            sample = sensors.sample(truth.t_us, truth, None)
            if sample.baro is not None and BARO_STEP[0] <= t_s < BARO_STEP[1]:
                sample.baro.pressure_pa += BARO_STEP[2]
            nav.update(sample)
            wind_now[:] = wind.sample()
            if SIDE_GUST[0] <= t_s < SIDE_GUST[1]:
                wind_now[1] += SIDE_GUST[2]
    assert nav.wind_active and nav.healthy
    return records


def _filterpy_update(f: Fusion) -> KalmanFilter:
    """filterpy's update on the recorded numbers, as ``ErrorStateEkf.fuse`` calls it for GPS."""
    H = np.zeros((1, N_STATES))
    for j, c in f.h:
        H[0, j] = c
    kf = KalmanFilter(dim_x=N_STATES, dim_z=1)
    kf.x = np.zeros(N_STATES)
    kf.P = f.P0.copy()
    kf.update(np.array([f.innov]), R=np.diag([f.r_var]), H=H)
    return kf


def test_scalar_fusions_match_filterpy_update(fusions):
    """Every accepted baro, compass, airspeed and sideslip fusion: the error state the hand path injects,
    the nominal state it leaves and its posterior P equal filterpy's."""
    worst: dict[str | None, float] = {}
    reference = ErrorStateEkf()
    for f in fusions:
        if f.rejected:
            continue
        kf = _filterpy_update(f)
        sd = np.sqrt(np.diag(f.P0))
        (dx, scale), = f.injected
        dx_hand = np.array([d * scale for d in dx])
        for name, value in zip(NOMINAL, f.nominal0):
            setattr(reference, name, value)
        reference.inject(kf.x.tolist())
        ratios = (_within(dx_hand - kf.x, sd), _within(f.P1 - kf.P, np.outer(sd, sd)),
                  _within(_flat(f.nominal1) - _flat(_nominal(reference)), np.ones(1)))
        assert max(ratios) <= 1.0, f"{f.sensor}: hand-written update off filterpy's by {ratios} x tolerance"
        worst[f.sensor] = max(worst.get(f.sensor, 0.0), *ratios)
    print("\nlargest difference from filterpy, in units of the 1e-12 tolerance: "
          + ", ".join(f"{s}: {w:.1e}" for s, w in worst.items()))
    counts = {s: sum(f.sensor == s and not f.rejected for f in fusions) for s in SENSORS}
    assert min(counts.values()) >= 100, counts


def test_gated_readings_leave_the_filter_unchanged(fusions):
    """A reading that fails its innovation gate changes nothing (P and the nominal state bit for bit, no
    injection); the gate's decision is the one filterpy's innovation variance S gives."""
    params = default_store()
    for f in fusions:
        if f.sensor is None:
            continue
        kf = _filterpy_update(f)
        ratio = abs(f.innov) / (params[GATE_PARAM[f.sensor]] * float(np.sqrt(kf.S[0, 0])))
        assert ratio == pytest.approx(f.test_ratio, rel=TOL, abs=0.0), f"{f.sensor}: gate test ratio"
        assert f.rejected == (ratio > 1.0), f"{f.sensor}: gate ratio {ratio} but rejected={f.rejected}"
        if f.rejected:
            unchanged = (not f.injected and np.array_equal(f.P1, f.P0)
                         and _flat(f.nominal1).tolist() == _flat(f.nominal0).tolist())
            assert unchanged, f"{f.sensor}: a rejected reading (test ratio {f.test_ratio:.2f}) changed the filter"
    rejected = {s: sum(f.sensor == s and f.rejected for f in fusions) for s in SENSORS}
    print(f"\nreadings rejected by the gates: {rejected}")
    assert min(rejected.values()) > 0, rejected
