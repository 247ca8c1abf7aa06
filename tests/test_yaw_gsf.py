"""Emergency yaw estimator (flightstack.estimation.yaw_gsf) on the synthetic trajectory of :mod:`ins_synth`.

The GSF is fed what the navigation filter would give it: 100 Hz delta angles/velocities (four 400 Hz IMU
samples summed), corrected with the IMU biases (the main filter's learnt ``bg``/``ba``, here the
generator's own), and each GPS velocity at its time of validity (the main filter's delayed horizon).
The truth yaw is never shown to it. Figures are printed (``pytest -s``) for the report.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from flightstack.estimation.nav_math import tilt_from_accel
from flightstack.estimation.yaw_gsf import YawGsf
from ins_synth import SynthConfig, SynthRun

PER_STEP = 4                  # IMU samples per filter step (400 Hz → 100 Hz)
CIRCLE_S = 14.0               # SynthConfig.circle_start_s: horizontal acceleration starts here


def fly(config: SynthConfig, gsf: YawGsf | None = None,
        outliers: dict[float, tuple[float, float]] | None = None) -> tuple[np.ndarray, YawGsf]:
    """Run the GSF through the scenario; rows ``(t_s, yaw error deg, yaw σ deg, valid)`` per filter step.

    ``outliers``: GPS time of validity (s, on the 10 Hz grid) → north/east velocity added to that fix.
    """
    run = SynthRun(config)
    gsf = gsf or YawGsf()
    dt = config.imu_dt_us * 1e-6
    dtheta = ((run.gyro - np.array(config.gyro_bias_radps)) * dt).tolist()
    dvel = ((run.accel - np.array(config.accel_bias_mps2)) * dt).tolist()
    gps = {}
    for k in range(run.n):
        g = run.sample(k).gps
        if g is not None:
            gps[g.t_us // config.imu_dt_us] = g
    bad = {round(t_s / dt): dv for t_s, dv in (outliers or {}).items()}
    k_align = round(1.0 / dt)
    gsf.align(*tilt_from_accel(*np.mean(run.accel[1:k_align] - config.accel_bias_mps2, axis=0).tolist()))
    rows = []
    acc = [0.0] * 6
    for k in range(1, run.n):
        a, v = dtheta[k], dvel[k]
        acc = [acc[0] + a[0], acc[1] + a[1], acc[2] + a[2], acc[3] + v[0], acc[4] + v[1], acc[5] + v[2]]
        if k % PER_STEP:
            continue
        gsf.predict(*acc, PER_STEP * dt)
        acc = [0.0] * 6
        fix = gps.get(k)
        if fix is not None:
            vn, ve = fix.vel_ned_mps[0], fix.vel_ned_mps[1]
            dn, de = bad.get(k, (0.0, 0.0))
            gsf.fuse_velocity(vn + dn, ve + de, config.gps_vel_sd_mps)
        err = (gsf.yaw_rad - run.euler[k, 2] + math.pi) % (2 * math.pi) - math.pi
        rows.append((k * dt, math.degrees(err), math.degrees(math.sqrt(gsf.yaw_var_rad2)), gsf.valid))
    return np.array(rows), gsf


def window(rows: np.ndarray, t0_s: float, t1_s: float = math.inf) -> np.ndarray:
    return rows[(rows[:, 0] >= t0_s) & (rows[:, 0] < t1_s)]


def first_valid_s(rows: np.ndarray) -> float | None:
    v = rows[:, 3] > 0
    return float(rows[np.argmax(v), 0]) if v.any() else None


def report(name: str, rows: np.ndarray, at_s=(14.5, 15.0, 16.0, 18.0, 20.0, 24.0, 30.0, 40.0)) -> None:
    cells = []
    for t in at_s:
        r = rows[np.searchsorted(rows[:, 0], t)]
        cells.append(f"{t:g}s {r[1]:+.1f}°/σ{r[2]:.0f}")
    print(f"\n{name}: first valid {first_valid_s(rows)} s; yaw error/σ: " + ", ".join(cells))


# ---------------------------------------------------------------------------------------------- scenarios


@pytest.fixture(scope="module", params=[0.6, 2.5, -2.0], ids=lambda y: f"yaw0={y}")
def circle(request):
    rows, gsf = fly(SynthConfig(yaw0_rad=request.param, duration_s=45.0))
    report(f"circle yaw0={request.param}", rows)
    return rows, gsf


def test_converges_to_truth_once_accelerating_and_stays(circle):
    rows, _ = circle
    before = window(rows, 2.0, CIRCLE_S)
    assert not before[:, 3].any(), "valid before any horizontal acceleration"
    t_valid = first_valid_s(rows)
    assert t_valid is not None and t_valid < CIRCLE_S + 10.0
    settled = window(rows, CIRCLE_S + 10.0)
    assert np.abs(settled[:, 1]).max() < 5.0
    assert settled[:, 3].all(), "lost validity while manoeuvring"
    assert settled[:, 2].max() < 5.0
    # whenever it claims validity, the yaw is right to within a few of its own σ
    valid = rows[rows[:, 3] > 0]
    assert np.abs(valid[:, 1]).max() < 8.0


def test_gentle_circle_converges_too():
    """4 m/s on the same circle: 1.1 m/s² of centripetal acceleration, where an accelerometer tilt
    reference would still be pulled towards the thrust axis."""
    rows, _ = fly(SynthConfig(yaw0_rad=-2.0, duration_s=40.0, speed_mps=4.0))
    report("circle at 4 m/s yaw0=-2.0", rows)
    settled = window(rows, CIRCLE_S + 10.0)
    assert settled[:, 3].all() and np.abs(settled[:, 1]).max() < 5.0
    assert np.abs(rows[rows[:, 3] > 0, 1]).max() < 8.0


def test_weights_concentrate_and_stay_normalised(circle):
    _, gsf = circle
    w = gsf.weights
    assert len(w) == 5 and math.isclose(sum(w), 1.0, rel_tol=1e-12)
    assert min(w) >= 0.0
    yaws = gsf.model_yaws_rad
    assert len(yaws) == 5
    # the models carrying the weight agree with the composite
    heavy = [y for y, wi in zip(yaws, w) if wi > 0.05]
    assert all(abs((y - gsf.yaw_rad + math.pi) % (2 * math.pi) - math.pi) < math.radians(5) for y in heavy)


@pytest.mark.parametrize("yaw0", [0.6, -2.0])
def test_hover_never_valid_and_claims_no_small_variance(yaw0):
    rows, gsf = fly(SynthConfig(yaw0_rad=yaw0, duration_s=40.0, circle_start_s=1e6))
    report(f"hover yaw0={yaw0}", rows, at_s=(5.0, 10.0, 20.0, 39.0))
    flying = window(rows, 2.0)
    assert not flying[:, 3].any()
    assert flying[:, 2].min() > 60.0            # degrees: the weights stay spread over the circle
    assert max(gsf.weights) < 0.5


def test_deterministic():
    config = SynthConfig(yaw0_rad=2.5, duration_s=22.0)
    a, ga = fly(config)
    b, gb = fly(config)
    assert np.array_equal(a, b)
    assert ga.weights == gb.weights and ga.model_yaws_rad == gb.model_yaws_rad


@pytest.mark.parametrize("outliers", [
    {30.0: (10.0, -6.0)},                                    # one wild fix
    {30.0: (1.5, 0.5)},                                      # one plausible-looking bad fix
    {30.0 + 0.1 * i: (3.0, 0.0) for i in range(10)},         # a 1 s glitch
], ids=["wild", "moderate", "glitch-1s"])
def test_gps_velocity_outlier_does_not_flip_yaw(outliers):
    rows, _ = fly(SynthConfig(yaw0_rad=0.6, duration_s=40.0), outliers=outliers)
    after = window(rows, 29.0)
    assert np.abs(after[:, 1]).max() < 5.0
    assert after[:, 3].all()


def test_long_glitch_restarts_the_bank_then_recovers():
    """GPS velocity off by 5 m/s for 6 s: rejected, then (after 5 s) the bank restarts on it; the yaw is
    invalid while the hypotheses re-form, never wrong while valid, and right again once they have."""
    glitch = {24.0 + 0.1 * i: (0.0, 5.0) for i in range(60)}
    rows, _ = fly(SynthConfig(yaw0_rad=0.6, duration_s=45.0), outliers=glitch)
    report("6 s glitch at 24 s", rows, at_s=(24.0, 28.0, 29.5, 30.0, 31.0, 35.0, 44.0))
    assert np.abs(window(rows, 20.0, 29.0)[:, 1]).max() < 5.0      # held through the rejection
    assert not window(rows, 29.1, 30.0)[:, 3].any()                # restarted: not valid
    valid = rows[rows[:, 3] > 0]
    assert np.abs(valid[:, 1]).max() < 5.0
    late = window(rows, 40.0)
    assert late[:, 3].all() and np.abs(late[:, 1]).max() < 5.0


# ---------------------------------------------------------------------------------------------- units


def test_fusion_needs_alignment_and_starts_the_bank():
    gsf = YawGsf()
    gsf.fuse_velocity(1.0, 0.0, 0.1)
    assert not gsf.active
    assert gsf.yaw_var_rad2 == pytest.approx(math.pi ** 2 / 3)
    dv_rest = (0.0, 0.0, -9.80665 * 0.01)
    gsf.predict(0.0, 0.0, 0.0, *dv_rest, 0.01)                     # self-aligns on a 1 g reading
    gsf.fuse_velocity(0.0, 0.0, 0.1)
    assert gsf.active and not gsf.valid
    yaws = sorted(gsf.model_yaws_rad)
    gaps = np.diff(yaws + [yaws[0] + 2 * math.pi])
    assert np.allclose(gaps, 2 * math.pi / 5)
    gsf.reset()
    assert not gsf.active and gsf.weights == (0.2,) * 5


def test_align_sets_the_tilt():
    gsf = YawGsf()
    gsf.align(0.2, -0.1)
    x, y, z, w = gsf.tilt_quat
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(2 * (w * y - z * x))
    assert roll == pytest.approx(0.2) and pitch == pytest.approx(-0.1)
    # at rest in that attitude the AHRS stays put
    fx, fy, fz = 9.80665 * math.sin(-0.1), -9.80665 * math.cos(-0.1) * math.sin(0.2), \
        -9.80665 * math.cos(-0.1) * math.cos(0.2)
    for _ in range(500):
        gsf.predict(0.0, 0.0, 0.0, fx * 0.01, fy * 0.01, fz * 0.01, 0.01)
    assert np.allclose(gsf.tilt_quat, (x, y, z, w), atol=1e-9)
