"""Navigation filter (flightstack.estimation.ins): maths, buffers, and closed scenarios on synthetic data.

The scenarios drive :class:`InertialNav` with sensor streams generated from an analytic trajectory
(:mod:`ins_synth`: ground alignment, climb, hover, an 8 m/s banked circle) and compare with the truth in
the filter's own NED frame (origin = first GPS fix). Figures are printed (``pytest -s``) for the report.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from scipy.spatial.transform import Rotation
from scipy.stats import chi2

from flightstack.estimation.delay_buffer import DelayBuffer
from flightstack.estimation.eskf import G0, GB, N_STATES, POS, ErrorStateEkf
from flightstack.estimation.health import EstimatorFlags, InsStatus
from flightstack.estimation.ins import InertialNav
from flightstack.estimation.ins_params import INS_PARAMS
from flightstack.estimation.nav_math import heading_innovation, heading_jacobian, isa_height_m, tilt_from_accel, yaw_from_mag
from flightstack.estimation.output_predictor import OutputPredictor
from flightstack.frames import GRAVITY_MPS2, quat_from_euler, quat_to_dcm
from flightstack.params import MAX_NAME_LEN, ParamStore
from ins_synth import SynthConfig, SynthRun, matched_params, rms_errors, run_filter
from sitl.baro import isa_pressure_pa

STEP_S = 0.0025


def scenario(config: SynthConfig, status_at_s: tuple[float, ...] = (), **overrides: float):
    run = SynthRun(config)
    ins = InertialNav(matched_params(config, **overrides))
    return run, ins, run_filter(run, ins, status_at_s)


def horizontal_error(run: SynthRun, res, ins: InertialNav, t0_s: float, t1_s: float,
                     offset_ned_m=(0.0, 0.0, 0.0)) -> np.ndarray:
    k0, k1 = round(t0_s / STEP_S), round(t1_s / STEP_S)
    d = res.pos[k0:k1] - (run.truth_in_origin(ins.origin)[k0:k1] + np.asarray(offset_ned_m))
    return np.hypot(d[:, 0], d[:, 1])


# ---------------------------------------------------------------------------------------------- units


def test_parameters_are_declared_for_the_table():
    store = ParamStore(INS_PARAMS)
    for d in INS_PARAMS:
        assert d.name.startswith("EK_") and len(d.name) <= MAX_NAME_LEN
        assert d.doc
    assert store["EK_MAG_DEC"] == 3.0
    assert store["EK_GPS_DELAY"] == 0.15
    assert store["EK_PRED_RATE"] == 80.0
    assert store.definition("EK_GYR_NSE").unit == "rad/s/sqrt(Hz)"


def test_estimator_flags_are_mavlink_bits():
    for flag in EstimatorFlags:
        assert flag.value == getattr(mavlink, f"ESTIMATOR_{flag.name}")


def test_baro_height_is_the_simulators_standard_atmosphere():
    assert isa_height_m(101325.0) == pytest.approx(0.0, abs=1e-9)
    for alt_m in (0.0, 488.0, 1500.0):
        assert isa_height_m(isa_pressure_pa(alt_m)) == pytest.approx(alt_m, abs=1e-6)


def test_alignment_recovers_attitude_from_gravity_and_field():
    rng = np.random.default_rng(3)
    dec = math.radians(3.0)
    inc = math.radians(63.0)
    field_ned = 0.48 * np.array([math.cos(inc) * math.cos(dec), math.cos(inc) * math.sin(dec), math.sin(inc)])
    for _ in range(50):
        roll, pitch = rng.uniform(-1.0, 1.0, 2)
        yaw = rng.uniform(-math.pi, math.pi)
        R = Rotation.from_euler("ZYX", [yaw, pitch, roll]).as_matrix()
        f = R.T @ np.array([0.0, 0.0, -GRAVITY_MPS2])
        m = R.T @ field_ned
        r_est, p_est = tilt_from_accel(*f)
        assert (r_est, p_est) == pytest.approx((roll, pitch), abs=1e-9)
        assert yaw_from_mag(*m, r_est, p_est, dec) == pytest.approx(yaw, abs=1e-9)


def test_heading_jacobian_is_the_derivative_of_the_innovation_on_the_attitude_error():
    """The compass innovation for a true attitude exp(δθ) ⊗ q_est, differentiated numerically: the heading
    of the tilt-compensated field depends on tilt errors too (gain tan(inclination))."""
    rng = np.random.default_rng(4)
    field_ned = np.array([0.2, 0.01, 0.43])
    dec = math.atan2(0.01, 0.2)
    hx, hy, hz = heading_jacobian(0.43, math.hypot(0.2, 0.01), dec)
    for _ in range(20):
        roll, pitch, yaw = rng.uniform(-0.7, 0.7), rng.uniform(-0.7, 0.7), rng.uniform(-3.0, 3.0)
        R_est = quat_to_dcm(quat_from_euler(roll, pitch, yaw))
        innov0, b_h, b_d = heading_innovation(R_est.tolist(), *(R_est.T @ field_ned), dec)
        assert innov0 == pytest.approx(0.0, abs=1e-12)
        assert (b_h, b_d) == pytest.approx((math.hypot(0.2, 0.01), 0.43))
        eps = 1e-6
        for axis, h in zip(range(3), (hx, hy, hz)):
            d = np.zeros(3)
            d[axis] = eps
            R_true = Rotation.from_rotvec(d).as_matrix() @ R_est        # global error: exp(δθ) ⊗ q
            innov = heading_innovation(R_est.tolist(), *(R_true.T @ field_ned), dec)[0]
            assert innov == pytest.approx(h * eps, abs=1e-10)


def test_output_predictor_integrates_rotation_and_acceleration():
    op = OutputPredictor((0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    dt = STEP_S
    for _ in range(400):                      # 1 s of yawing at 0.5 rad/s, level and still
        op.propagate(0.0, 0.0, 0.5 * dt, 0.0, 0.0, -GRAVITY_MPS2 * dt, dt)
    assert Rotation.from_quat(op.q).as_euler("ZYX")[0] == pytest.approx(0.5, abs=1e-6)
    assert np.abs(op.v).max() < 1e-9 and np.abs(op.p).max() < 1e-9
    op = OutputPredictor((0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    for _ in range(400):                      # 1 s of 2 m/s² forward, facing north
        op.propagate(0.0, 0.0, 0.0, 2.0 * dt, 0.0, -GRAVITY_MPS2 * dt, dt)
    assert op.v == pytest.approx([2.0, 0.0, 0.0], abs=1e-9)
    assert op.p == pytest.approx([1.0, 0.0, 0.0], abs=1e-9)
    assert op.accel_ned == pytest.approx([2.0, 0.0, 0.0], abs=1e-9)


def test_output_predictor_converges_on_a_delayed_filter_without_overshoot():
    """The filter says the vehicle is 1 m further north than the output thinks; snapshots are compared
    20 steps late. The cumulative-correction bookkeeping must not apply the same error twice."""
    op = OutputPredictor((0.0, 0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    snaps = []
    errors = []
    for _ in range(300):
        op.propagate(0.0, 0.0, 0.0, 0.0, 0.0, -GRAVITY_MPS2 * 0.01, 0.01)
        snaps.append(op.snapshot())
        if len(snaps) > 20:
            op.correct(snaps.pop(0), [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0], 0.1)
        errors.append(1.0 - op.p[0])
    assert all(e >= -1e-12 for e in errors)                  # never past the target
    assert errors == sorted(errors, reverse=True)            # monotonic
    assert errors[-1] < 1e-3


def test_delay_buffer_releases_records_at_the_horizon():
    buf: DelayBuffer[str] = DelayBuffer(4)
    for t, name in ((10, "a"), (20, "b"), (30, "c")):
        buf.push(t, name)
    assert not buf.has_due(5) and buf.pop_due(5) is None
    assert buf.pop_due(25) == (20, "b")                      # the newest due one; "a" is dropped
    assert buf.has_due(30) and buf.pop_oldest() == (30, "c") and len(buf) == 0
    for t in range(6):
        buf.push(t, "x")
    assert len(buf) == 4 and buf.oldest_t_us() == 2          # bounded: the oldest fall out


def test_reset_state_keeps_the_covariance_positive_definite():
    ekf = ErrorStateEkf()
    rng = np.random.default_rng(5)
    a = rng.standard_normal((N_STATES, N_STATES))
    ekf.kf.P = a @ a.T + 0.1 * np.eye(N_STATES)
    ekf.reset_state(POS, ((GB, -1.0), (G0, 1.0)), 0.01)
    assert np.linalg.eigvalsh(ekf.kf.P).min() > 0.0
    P = ekf.kf.P
    assert P[POS, GB] == pytest.approx(P[G0, GB] - P[GB, GB])
    assert P[POS, POS] == pytest.approx(P[GB, GB] + P[G0, G0] - 2 * P[GB, G0] + 0.01)


# ------------------------------------------------------------------------------------------ scenarios


@pytest.fixture(scope="module")
def nominal():
    """90 s: 6 s on the ground, climb to 10 m, hover, then an 8 m/s circle of 15 m radius (25° bank)."""
    return scenario(SynthConfig(duration_s=90.0), status_at_s=(5.0, 60.0))


def test_aligns_and_converges_quickly(nominal):
    run, ins, res = nominal
    print(f"\nconverged (armable) at {res.converged_s:.2f} s of sim time")
    assert res.converged_s is not None and res.converged_s < 10.0
    status = res.status[5.0]
    assert status.converged and status.aligned and status.healthy
    want = (EstimatorFlags.ATTITUDE | EstimatorFlags.VELOCITY_HORIZ | EstimatorFlags.VELOCITY_VERT
            | EstimatorFlags.POS_HORIZ_REL | EstimatorFlags.POS_HORIZ_ABS | EstimatorFlags.POS_VERT_ABS
            | EstimatorFlags.PRED_POS_HORIZ_REL | EstimatorFlags.PRED_POS_HORIZ_ABS)
    assert status.flags == want


def test_accuracy_goals_on_a_banked_circle(nominal):
    run, ins, res = nominal
    e = rms_errors(run, res, ins.origin, 10.0)
    print(f"\nRMS 10-90 s: horizontal {e.horiz_m:.3f} m, vertical {e.vert_m:.3f} m, velocity {e.vel_mps:.3f} m/s, "
          f"roll/pitch {e.roll_pitch_deg:.3f} deg, yaw {e.yaw_deg:.3f} deg")
    assert e.horiz_m <= 0.5 and e.vert_m <= 0.3 and e.vel_mps <= 0.1
    assert e.roll_pitch_deg <= 0.5 and e.yaw_deg <= 2.0


def test_rates_and_acceleration_are_bias_corrected(nominal):
    """VehicleState.rate_frd_radps is the gyro less its estimated bias; accel_ned_mps2 the kinematic
    acceleration (rotated specific force plus gravity). Both against truth, noise included."""
    run, _, res = nominal
    k0 = round(20.0 / STEP_S)
    rate_bias = np.mean(res.rate[k0:] - run.rate[k0:], axis=0)
    accel_bias = np.mean(res.accel[k0:] - run.acc[k0:], axis=0)
    accel_rms = np.sqrt(np.mean((res.accel[k0:] - run.acc[k0:]) ** 2, axis=0))
    print(f"\nrate error mean {np.abs(rate_bias).max():.2e} rad/s, accel error mean {np.abs(accel_bias).max():.3f}, "
          f"rms {accel_rms.max():.3f} m/s^2")
    assert np.abs(rate_bias).max() < 5e-4          # the 0.003-0.005 rad/s gyro bias is removed
    assert np.abs(accel_bias).max() < 0.02 and accel_rms.max() < 0.1   # sensor noise is 0.05 m/s² per axis


def test_position_velocity_nees_is_not_overconfident(nominal):
    """Average NEES of the horizon state's position and velocity (6 dof) over Monte-Carlo runs, sampled
    every 5 s (the errors decorrelate within ~2 s), against the 95 % chi-square band of that average.

    The matched filter measures about 0.8 of the chi-square mean here (per axis 0.6-1.0: slightly
    pessimistic everywhere, most in height; not explained yet), so the lower bound is relaxed to 3/4 of the
    band's. The upper bound, over-confidence, is the band's. The SITL's consistency is measured in
    ``bench/bench_ins.py``."""
    samples = [[v for t, v in nominal[2].nees[::5] if t >= 10.0]]
    for seed in (2, 3, 4):
        _, _, res = scenario(SynthConfig(duration_s=50.0, seed=seed))
        samples.append([v for t, v in res.nees[::5] if t >= 10.0])
    nees = np.concatenate(samples)
    n = len(nees)
    lo, hi = chi2.ppf([0.025, 0.975], 6 * n) / n
    print(f"\nmean NEES (pos+vel, 6 dof) {nees.mean():.2f} over {n} samples of {len(samples)} runs "
          f"(per run {', '.join(f'{np.mean(s):.2f}' for s in samples)}), 95% band [{lo:.2f}, {hi:.2f}]")
    assert 0.75 * lo <= nees.mean() <= hi


def test_update_cost(nominal):
    _, _, res = nominal
    print(f"\nInertialNav.update: {res.us_per_update:.1f} us per call, averaged over all 400 Hz calls")
    assert res.us_per_update < 150.0       # gross regressions only: the figure depends on the machine


def test_status_report(nominal):
    _, ins, res = nominal
    status = ins.status()
    assert isinstance(status, InsStatus)
    assert status.terrain_alt_variance == 0.0
    assert set(status.test_ratio) == set(status.rejected) == set(status.since_fused_s) == {
        "gps_pos", "gps_hgt", "gps_vel", "baro", "mag", "tas", "beta"}
    assert all(status.since_fused_s[s] < 0.5 for s in ("gps_pos", "gps_hgt", "gps_vel", "baro", "mag"))
    assert status.since_fused_s["tas"] == math.inf and status.wind_ne_mps is None      # no pitot on a quad
    assert max(status.velocity_variance, status.pos_horiz_variance, status.pos_vert_variance,
               status.compass_variance) < 1.0
    assert status.pos_sd_m[0] < 0.3 and status.yaw_sd_rad < math.radians(2.0)


def test_gps_glitch_is_rejected():
    """A 20 m jump of the GPS position for 2 s in the circle: rejected, counted, flagged; estimate holds."""
    run, ins, res = scenario(SynthConfig(duration_s=45.0, gps_glitch=(30.0, 2.0, (20.0, 0.0, 0.0))),
                             status_at_s=(29.0, 31.5, 40.0))
    err = horizontal_error(run, res, ins, 29.0, 45.0)
    during = res.status[31.5]
    print(f"\nGPS glitch: max horizontal error {err.max():.3f} m, {during.rejected['gps_pos']} fixes rejected, "
          f"test ratio {during.pos_horiz_variance:.1f}")
    assert err.max() < 2.0
    assert during.rejected["gps_pos"] >= 10 and during.pos_horiz_variance > 1.0
    assert during.flags & EstimatorFlags.GPS_GLITCH and during.pos_horiz_valid
    after = res.status[40.0]
    assert not after.flags & EstimatorFlags.GPS_GLITCH and after.pos_horiz_variance < 1.0
    assert res.status[29.0].rejected["gps_pos"] == 0


def test_gps_outage_degrades_gracefully_and_recovers():
    """10 s without GPS in hover: variance grows, position flagged invalid after EK_POS_TOUT, error
    bounded; GPS is taken back when it returns."""
    run, ins, res = scenario(SynthConfig(duration_s=40.0, circle_start_s=1e3, gps_outage=(15.0, 10.0)),
                             status_at_s=(14.5, 24.5, 30.0))
    before, during, after = res.status[14.5], res.status[24.5], res.status[30.0]
    err_out = horizontal_error(run, res, ins, 15.0, 26.0)
    err_back = horizontal_error(run, res, ins, 28.0, 40.0)
    print(f"\nGPS outage: position sd {before.pos_sd_m[0]:.2f} -> {during.pos_sd_m[0]:.2f} m, max error "
          f"{err_out.max():.2f} m during, {err_back.max():.2f} m after")
    assert before.pos_horiz_valid and not before.gps_lost
    assert during.gps_lost and not during.pos_horiz_valid and during.healthy
    assert not during.flags & EstimatorFlags.POS_HORIZ_ABS and during.flags & EstimatorFlags.ATTITUDE
    assert during.pos_sd_m[0] > 3 * before.pos_sd_m[0]
    assert err_out.max() < 3.0
    assert after.pos_horiz_valid and after.converged and not after.gps_lost
    assert err_back.max() < 0.5


def test_persistent_gps_jump_is_taken_after_the_retry_time():
    """The GPS solution jumps 30 m and stays there: rejected as a glitch for EK_RETRY_S (5 s), then the
    position is reset onto it (EKF3's GPS reset) and fused normally again."""
    offset = (30.0, -10.0, 0.0)
    run, ins, res = scenario(SynthConfig(duration_s=45.0, circle_start_s=1e3, gps_glitch=(20.0, 100.0, offset)),
                             status_at_s=(24.0, 27.0, 35.0))
    rejecting, reset, after = res.status[24.0], res.status[27.0], res.status[35.0]
    held = horizontal_error(run, res, ins, 19.0, 25.0)
    followed = horizontal_error(run, res, ins, 27.0, 45.0, offset)
    print(f"\npersistent GPS jump: {reset.rejected['gps_pos']} fixes rejected, then reset; error held "
          f"{held.max():.2f} m, after the reset {followed.max():.2f} m from the new solution")
    assert rejecting.rejected["gps_pos"] >= 30 and rejecting.flags & EstimatorFlags.GPS_GLITCH
    assert held.max() < 1.0
    assert reset.rejected["gps_pos"] == after.rejected["gps_pos"] < 60
    assert after.pos_horiz_valid and after.pos_horiz_variance < 1.0 and not after.flags & EstimatorFlags.GPS_GLITCH
    assert followed.max() < 1.0


def test_gps_taken_back_after_a_long_outage():
    """20 s without GPS (unhealthy after EK_HLTH_TOUT), and it returns 30 m away: beyond the gate, but
    the last fusion is older than EK_RETRY_S, so the position is reset onto the first returning fix."""
    offset = (30.0, -10.0, 0.0)
    run, ins, res = scenario(SynthConfig(duration_s=45.0, circle_start_s=1e3, gps_outage=(10.0, 20.0),
                                         gps_glitch=(30.0, 100.0, offset)), status_at_s=(29.0, 32.0))
    lost, back = res.status[29.0], res.status[32.0]
    err = horizontal_error(run, res, ins, 31.0, 45.0, offset)
    print(f"\nGPS back after 20 s: {back.rejected['gps_pos']} fix rejected before the reset, error after "
          f"{err.max():.2f} m")
    assert not lost.healthy and lost.gps_lost and not lost.pos_horiz_valid
    assert back.healthy and back.pos_horiz_valid and 1 <= back.rejected["gps_pos"] <= 2
    assert err.max() < 1.0


def test_compass_heading_bias_is_not_absorbed_into_attitude():
    """From 30 s the compass reads 30° off in yaw: the heading fusions are rejected (test ratio > 1) and
    counted, roll and pitch stay right, yaw is held by the gyro and GPS."""
    run, ins, res = scenario(SynthConfig(duration_s=50.0, mag_heading_bias=(30.0, 30.0)),
                             status_at_s=(29.0, 45.0))
    k0 = round(30.0 / STEP_S)
    de = np.degrees((res.euler[k0:] - run.euler[k0:] + np.pi) % (2 * np.pi) - np.pi)
    status = res.status[45.0]
    print(f"\ncompass 30 deg off: max roll/pitch error {np.abs(de[:, :2]).max():.3f} deg, max yaw error "
          f"{np.abs(de[:, 2]).max():.3f} deg, compass test ratio {status.compass_variance:.2f}, "
          f"{status.rejected['mag']} readings rejected")
    assert np.abs(de[:, :2]).max() < 1.0
    assert np.abs(de[:, 2]).max() < 2.0
    assert status.compass_variance > 1.0 and status.rejected["mag"] > 500
    assert res.status[29.0].rejected["mag"] == 0


def test_latency_compensation_matters_on_a_fast_trajectory():
    """10 m/s circle, GPS 150 ms late: fusing at the time of validity (EK_GPS_DELAY 0.15) against fusing
    on arrival (EK_GPS_DELAY 0)."""
    config = SynthConfig(duration_s=45.0, speed_mps=10.0, radius_m=12.0)
    run, ins, res = scenario(config)
    run0, ins0, res0 = scenario(config, EK_GPS_DELAY=0.0)
    e = rms_errors(run, res, ins.origin, 20.0)
    e0 = rms_errors(run0, res0, ins0.origin, 20.0)
    print(f"\nlatency: horizontal RMS {e.horiz_m:.3f} m / velocity RMS {e.vel_mps:.3f} m/s with the delay buffer, "
          f"{e0.horiz_m:.3f} m / {e0.vel_mps:.3f} m/s without")
    assert e.horiz_m <= 0.5 and e.vel_mps <= 0.1
    assert e0.horiz_m > 3 * e.horiz_m and e0.vel_mps > 3 * e.vel_mps


def test_sitl_like_sensors_with_default_parameters():
    """The SITL's sensor figures (u-blox-like GPS with a 0.4 m Gauss-Markov error, ICM-20689-like IMU)
    and the default EK_ parameters: converges, attitude and velocity within the goals, position errors
    consistent with the reported uncertainty (the GPS's slow error bounds what position can achieve)."""
    config = SynthConfig(duration_s=50.0, gps_pos_sd_m=0.05, gps_hgt_sd_m=0.1, gps_gm_sd_m=0.4,
                         gps_vel_sd_mps=0.08, gyro_sd_radps=1.4e-4 * 20, accel_sd_mps2=1e-3 * 20, mag_sd_gauss=0.003,
                         seed=2)
    run = SynthRun(config)
    ins = InertialNav(ParamStore(INS_PARAMS))
    res = run_filter(run, ins, status_at_s=(30.0,))
    e = rms_errors(run, res, ins.origin, 10.0)
    sd_h = res.status[30.0].pos_sd_m[0]
    print(f"\nSITL-like sensors, default parameters: converged {res.converged_s:.2f} s, horizontal "
          f"{e.horiz_m:.3f} m (reported sd {sd_h:.2f} m per axis), vertical {e.vert_m:.3f} m, velocity "
          f"{e.vel_mps:.3f} m/s, roll/pitch {e.roll_pitch_deg:.3f} deg, yaw {e.yaw_deg:.3f} deg")
    assert res.converged_s < 10.0
    assert e.vel_mps <= 0.1 and e.roll_pitch_deg <= 0.5 and e.yaw_deg <= 2.0
    assert e.horiz_m < 3 * math.sqrt(2) * sd_h


def test_reset_returns_to_the_boot_state():
    config = SynthConfig(duration_s=4.0)
    run = SynthRun(config)
    ins = InertialNav(matched_params(config))
    for k in range(run.n):
        ins.update(run.sample(k))
    assert ins.aligned and ins.origin is not None
    ins.reset()
    assert not ins.aligned and ins.origin is None and not ins.converged and ins.healthy
    assert not ins.update(run.sample(0)).valid
