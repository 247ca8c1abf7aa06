"""Inertial navigation filter: GPS/baro/compass/airspeed-aided strapdown INS on an error-state EKF (filterpy).

One :meth:`InertialNav.update` per control cycle (400 Hz IMU). The pipeline, after ArduPilot EKF3 and
PX4 EKF2:

1. **Ground alignment** — while the vehicle is still, average the accelerometer (roll, pitch) and the
   compass (tilt-compensated yaw, corrected by EK_MAG_DEC) for EK_ALIGN_TIME; then start the filter.
2. **Output predictor** — every IMU sample, bias-corrected, advances the state that is returned
   (:mod:`.output_predictor`); it is pulled onto the delayed filter at each filter step.
3. **Fusion horizon** — IMU samples are summed into delta angles/velocities at EK_PRED_RATE (80 Hz, as EKF3's ~83 Hz) and
   queued with the output snapshot of that instant (:mod:`.delay_buffer`); the filter consumes them
   EK_GPS_DELAY behind the newest sample, so a GPS fix is fused against the state at its time of
   validity. Baro, compass and airspeed readings wait in the same way and are fused at their own time.
4. **Filter step** — covariance prediction (filterpy), then the readings due at the horizon: baro height,
   compass heading and (fixed wing, in flight) true airspeed as scalar updates, a GPS fix as one filterpy
   vector update (:mod:`.eskf`). Each reading is tested against its innovation variance (EK_*_GATE
   standard deviations) and rejected readings are counted; a stream rejected for EK_RETRY_S is reset
   onto (GPS position, velocity and height, baro offset). The compass is never reset onto. The first
   airspeed fusion starts the wind states.
5. **Emergency yaw** — a compass-free yaw estimator (:mod:`.yaw_gsf`, EKF-GSF) runs beside the filter on
   the same deltas and GPS velocity in flight; when it is confident and the filter's yaw disagrees, the
   yaw is reset onto it and the compass dropped for the flight (:meth:`InertialNav._check_yaw`).
6. **Health** — :meth:`InertialNav.status` reports test ratios, rejections, timeouts and the MAVLink
   estimator flags (:mod:`.health`).

Positions are NED metres relative to :attr:`InertialNav.origin`, the first good 3-D GPS fix, taken as where
the vehicle was at that fix (on the ground: the boot position; the fix's own correlated error is part of
the datum, a state of its own). Before it, the filter holds a zero position (PX4's "fake position"
fusion) so attitude and velocity stay bounded.

The autopilot writes :attr:`InertialNav.in_air` every cycle (armed and not landed): the yaw estimator and
airspeed fusion run only in flight.
"""

from __future__ import annotations

import math

import numpy as np

from flightstack.estimation.delay_buffer import DelayBuffer
from flightstack.estimation.eskf import (BA, BB, BG, G0, GB, N_STATES, POS, TH, VEL, WIND, ErrorStateEkf, dcm,
                                         rotvec_mul_quat, unit_rows_index)
from flightstack.estimation.health import SENSORS, FusionStats, InsStatus, estimator_flags
from flightstack.estimation.innovations import GPS_SLOT, RATIO_SLOT, SCALAR_SLOT, empty_innovations
from flightstack.estimation.nav_math import (heading_innovation, heading_jacobian, isa_height_m, tilt_from_accel,
                                             true_airspeed_mps, wrap_pi, yaw_from_mag)
from flightstack.estimation.output_predictor import OutputPredictor
from flightstack.estimation.yaw_gsf import YawGsf
from flightstack.frames import GRAVITY_MPS2, geodetic_to_ned, quat_from_euler, quat_to_euler
from flightstack.params import ParamStore
from flightstack.sensor_sample import GpsSample, SensorSample
from flightstack.vehicle_state import VehicleState

HORIZON_CAPACITY = 256        # filter steps: 0.5 s of delay at up to 400 Hz, plus margin
MEASUREMENT_CAPACITY = 64
GPS_FIX_3D = 3
AIDING_GAP_S = 1.0            # a GPS fusion after a longer gap restarts the "continuously aided" clock
FAKE_POS_EVERY = 5            # filter steps between zero-position fusions before the origin is known
MAX_MAG_PITCH_SIN = 0.9       # no compass fusion above ~64° of pitch (Euler yaw ill-defined)
MAG_FIELD_GAIN = 0.002        # per compass reading: the field for the heading Jacobian averages over ~10 s at 50 Hz
MIN_HORIZONTAL_FIELD_GAUSS = 0.05
HEALTH_EVERY = 5             # filter steps between health/convergence evaluations (16 Hz)
GSF_EVERY = 2                 # filter steps per yaw-estimator step (40 Hz: plenty for a yaw estimate)
YAW_RESET_AFTER_US = 500_000     # the yaw estimator must disagree this long before a yaw reset ...
YAW_RESET_VEL_RATIO = 1.0        # ... while the filter's own GPS velocity fails its gate (ratio ≥ this)
SYMMETRIZE_EVERY = 10         # filter steps between re-symmetrisations of P (scalar updates round asymmetrically)
H_BARO = ((POS + 2, -1.0), (BB, 1.0))   # baro height = −p_down + offset
ZERO_DELTA = (0.0,) * 7
GPS_GROUPS = (("gps_pos", (0, 1)), ("gps_hgt", (2,)), ("gps_vel", (3, 4, 5)))
GPS_S_INDEX = unit_rows_index(tuple(((POS + i, 1.0), (GB + i, 1.0), (G0 + i, -1.0)) for i in range(3))
                              + tuple(((VEL + i, 1.0),) for i in range(3)))


def _gps_jacobian() -> np.ndarray:
    """Rows: GPS north, east, down position (position + correlated error − its value at the origin fix),
    then NED velocity."""
    H = np.zeros((6, N_STATES))
    for i in range(3):
        H[i, POS + i] = H[i, GB + i] = 1.0
        H[i, G0 + i] = -1.0
        H[3 + i, VEL + i] = 1.0
    return H


class InertialNav:
    """The autopilot's navigation filter (implements :class:`flightstack.estimation.estimator.Estimator`).

    Attributes read by the autopilot every cycle: ``origin``, ``aligned``, ``converged``, ``healthy``,
    ``position_valid`` (alias ``pos_horiz_valid``), ``gps_lost``.
    """

    def __init__(self, params: ParamStore):
        self.params = params
        self._load_params()
        params.on_change(self._on_param_change)
        self.reset()

    # ------------------------------------------------------------------ configuration

    def _on_param_change(self, name: str, _value: float) -> None:
        if name.startswith("EK_"):
            self._load_params()
            self._ekf_noise()

    def _load_params(self) -> None:
        p = self.params
        self._period_us = round(1e6 / p["EK_PRED_RATE"])
        self._delay_us = round(p["EK_GPS_DELAY"] * 1e6)
        self._out_tau_s = p["EK_OUT_TAU"]
        self._dec_rad = math.radians(p["EK_MAG_DEC"])
        self._gps_p_var = p["EK_GPS_P_NSE"] ** 2
        self._gps_h_var = p["EK_GPS_H_NSE"] ** 2
        self._gps_v_var = p["EK_GPS_V_NSE"] ** 2
        self._gps_vd_var = p["EK_GPS_VD_NSE"] ** 2
        self._gpsb_var_h = p["EK_GPSB_SD"] ** 2
        self._gpsb_var_v = p["EK_GPSB_VSD"] ** 2
        self._baro_var = p["EK_BARO_NSE"] ** 2
        self._mag_sd = p["EK_MAG_NSE"]
        self._fake_var = p["EK_FAKE_P_NSE"] ** 2
        self._gates = {"baro": p["EK_HGT_GATE"], "mag": p["EK_MAG_GATE"], "tas": p["EK_TAS_GATE"],
                       "beta": p["EK_TAS_GATE"]}
        self._tas_var = p["EK_TAS_NSE"] ** 2
        self._wind_var0 = p["EK_WIND_INIT"] ** 2
        self._tas_min = p["EK_ARSP_MIN"]
        self._beta_sd = p["EK_BETA_NSE"]
        self._gps_gates = (p["EK_POS_GATE"],) * 2 + (p["EK_HGT_GATE"],) + (p["EK_VEL_GATE"],) * 3
        self._gps_H = _gps_jacobian()
        self._retry_us = round(p["EK_RETRY_S"] * 1e6)
        self._min_sats = p["EK_GPS_MIN_SAT"]
        self._max_eph = p["EK_GPS_MAX_EPH"]
        self._pos_tout_s = p["EK_POS_TOUT"]
        self._hlth_tout_s = p["EK_HLTH_TOUT"]
        self._align_us = round(p["EK_ALIGN_TIME"] * 1e6)
        self._align_gyr = p["EK_ALIGN_GYR"]
        self._align_acc = p["EK_ALIGN_ACC"]
        self._conv = (p["EK_CONV_POS"], p["EK_CONV_VEL"], math.radians(p["EK_CONV_TILT"]),
                      math.radians(p["EK_CONV_YAW"]), p["EK_CONV_TIME"])
        self._div_tilt_rad = math.radians(p["EK_DIV_TILT"])
        self._gsf_yaw_rad = math.radians(p["EK_GSF_YAW_ERR"])
        self._gsf_resets_max = p["EK_GSF_RST_MAX"]

    def _ekf_noise(self) -> None:
        p = self.params
        self._ekf.set_noise(p["EK_GYR_NSE"], p["EK_ACC_NSE"], p["EK_GBIAS_NSE"], p["EK_ABIAS_NSE"],
                            p["EK_BBIAS_NSE"], p["EK_GPSB_SD"], p["EK_GPSB_VSD"], p["EK_GPSB_TAU"],
                            p["EK_WIND_NSE"] if self.wind_active else 0.0)

    def reset(self) -> None:
        """Back to the boot state: unaligned, no origin, empty buffers, counters cleared."""
        self.origin: tuple[float, float, float] | None = None
        self.aligned = False
        self.converged = False
        self.healthy = True
        self.gps_lost = False
        self.position_valid = False
        self.wind_active = False       # wind states in use: airspeed has been fused
        self._ekf = ErrorStateEkf()
        self._ekf_noise()
        self._out: OutputPredictor | None = None
        self._horizon: DelayBuffer[tuple] = DelayBuffer(HORIZON_CAPACITY)
        self._baro_q: DelayBuffer[float] = DelayBuffer(MEASUREMENT_CAPACITY)
        self._mag_q: DelayBuffer[list[float]] = DelayBuffer(MEASUREMENT_CAPACITY)
        self._gps_q: DelayBuffer[GpsSample] = DelayBuffer(MEASUREMENT_CAPACITY)
        self._tas_q: DelayBuffer[float] = DelayBuffer(MEASUREMENT_CAPACITY)
        self._static_pa: float | None = None
        self._tas_mps = 0.0            # the newest true airspeed fused (for the yaw estimator's turn model)
        self._field_hd = (0.0, 0.0)    # averaged earth field, horizontal and down (gauss), from the alignment on
        self.stats = {name: FusionStats() for name in SENSORS}
        self.position_reset_ned_m = (0.0, 0.0, 0.0)   # sum of every reset's position step (PX4's reset deltas)
        self.innovations = empty_innovations()   # each stream's last innovation and test ratio (:mod:`.innovations`)
        self._last_t_us: int | None = None
        self._acc = ZERO_DELTA         # accumulated delta angle, delta velocity, dt
        self._t_h_us = 0               # fusion horizon: time of the filter state
        self._steps = 0
        self._diverged = False
        self._aiding_since_us: int | None = None
        self.in_air = False            # set by the autopilot each cycle (armed and not landed)
        self._gsf = YawGsf()
        self._gsf_acc = ZERO_DELTA
        self._gsf_flying = False
        self._gsf_disagree_since_us: int | None = None
        self._gsf_vel_ratio_peak = 0.0             # largest GPS velocity test ratio while they disagree
        self.yaw_resets = 0
        self.mag_inhibited = False     # after an emergency yaw reset: the compass is not fused this flight
        self._gps_reset_pending = False  # after an emergency yaw reset: the next GPS fix is reset onto
        self._ba_at_takeoff: list[float] | None = None
        self._last_f = (0.0, 0.0, -GRAVITY_MPS2)   # specific force of the last filter step, body FRD
        self._align_reset()

    @property
    def pos_horiz_valid(self) -> bool:
        return self.position_valid

    # ------------------------------------------------------------------ per-cycle entry point

    def update(self, sample: SensorSample) -> VehicleState:
        """Fuse one control cycle's sensors; return the state estimate at ``sample.t_us``.

        A new :class:`VehicleState` every call (``valid`` False until aligned): position, velocity and
        attitude from the output predictor, ``rate_frd_radps`` the bias-corrected gyro,
        ``accel_ned_mps2`` the rotated bias-corrected specific force plus gravity.
        """
        t_us = sample.t_us
        imu = sample.imu
        gx, gy, gz = imu.gyro_radps.tolist()
        fx, fy, fz = imu.accel_mps2.tolist()
        last = self._last_t_us
        self._last_t_us = t_us
        out = self._out
        if out is None:
            self._align(t_us, gx, gy, gz, fx, fy, fz, sample)
            return VehicleState(t_us, rate_frd_radps=np.array((gx, gy, gz)), valid=False)

        bg = self._ekf.bg
        wx, wy, wz = gx - bg[0], gy - bg[1], gz - bg[2]
        if last is not None and t_us > last:
            dt = (t_us - last) * 1e-6
            ba = self._ekf.ba
            out.propagate(wx * dt, wy * dt, wz * dt, (fx - ba[0]) * dt, (fy - ba[1]) * dt, (fz - ba[2]) * dt, dt)
            self._accumulate(t_us, gx * dt, gy * dt, gz * dt, fx * dt, fy * dt, fz * dt, dt, out)
        if sample.baro is not None:
            self._static_pa = sample.baro.pressure_pa
            self._baro_q.push(t_us, isa_height_m(sample.baro.pressure_pa))
        if sample.airspeed is not None and self._static_pa is not None:
            a = sample.airspeed
            self._tas_q.push(t_us, true_airspeed_mps(a.differential_pressure_pa, self._static_pa, a.temperature_c))
        if sample.mag is not None:
            self._mag_q.push(t_us, sample.mag.field_gauss.tolist())
        if sample.gps is not None:
            self._gps_q.push(sample.gps.t_us, sample.gps)

        horizon = self._horizon
        due_us = t_us - self._delay_us
        while horizon.head_us <= due_us:
            t_h, (delta, snap) = horizon.pop_oldest()
            self._step(t_h, delta, snap)

        # one array, five views: a numpy call costs more than the copying
        buf = np.array((*out.p, *out.v, *out.q, wx, wy, wz, *out.accel_ned))
        airspeed = math.nan
        if self.wind_active:                  # true airspeed from the velocity and the wind estimate
            (vn, ve, vd), w = out.v, self._ekf.wind            # floats: numpy scalars cost 4x
            airspeed = math.sqrt((vn - w[0]) ** 2 + (ve - w[1]) ** 2 + vd ** 2)
        return VehicleState(t_us, buf[0:3], buf[3:6], buf[6:10], buf[10:13], buf[13:16], True, airspeed)

    def _accumulate(self, t_us: int, dax: float, day: float, daz: float, dvx: float, dvy: float, dvz: float,
                    dt: float, out: OutputPredictor) -> None:
        """Sum raw IMU increments into one delta in the body frame at the start of the interval
        (first-order coning and sculling compensation); queue it when the filter period is full."""
        tx, ty, tz, vx, vy, vz, sum_dt = self._acc
        mx, my, mz = tx + 0.5 * dax, ty + 0.5 * day, tz + 0.5 * daz      # rotation at mid-sample
        acc = (tx + dax + 0.5 * (ty * daz - tz * day), ty + day + 0.5 * (tz * dax - tx * daz),
               tz + daz + 0.5 * (tx * day - ty * dax), vx + (dvx + my * dvz - mz * dvy),
               vy + (dvy + mz * dvx - mx * dvz), vz + (dvz + mx * dvy - my * dvx), sum_dt + dt)
        if acc[6] * 1e6 >= self._period_us - 0.5e6 * dt:
            self._horizon.push(t_us, (acc, out.snapshot()))
            self._acc = ZERO_DELTA
        else:
            self._acc = acc

    # ------------------------------------------------------------------ alignment

    def _align_reset(self) -> None:
        self._al_acc = [0.0, 0.0, 0.0]
        self._al_mag = [0.0, 0.0, 0.0]
        self._al_n = self._al_n_mag = self._al_n_baro = 0
        self._al_baro = 0.0
        self._al_start_us: int | None = None

    def _align(self, t_us: int, gx: float, gy: float, gz: float, fx: float, fy: float, fz: float,
               sample: SensorSample) -> None:
        """Average accelerometer, compass and baro while still; any motion restarts the average. Needs
        at least one compass reading (no compass: no yaw, the filter does not start)."""
        still = (math.sqrt(gx * gx + gy * gy + gz * gz) < self._align_gyr
                 and abs(math.sqrt(fx * fx + fy * fy + fz * fz) - GRAVITY_MPS2) < self._align_acc)
        if not still:
            self._align_reset()
            return
        if self._al_start_us is None:
            self._al_start_us = t_us
        acc = self._al_acc
        acc[0] += fx
        acc[1] += fy
        acc[2] += fz
        self._al_n += 1
        if sample.mag is not None:
            m = sample.mag.field_gauss.tolist()
            for i in range(3):
                self._al_mag[i] += m[i]
            self._al_n_mag += 1
        if sample.baro is not None:
            self._al_baro += isa_height_m(sample.baro.pressure_pa)
            self._al_n_baro += 1
        if t_us - self._al_start_us >= self._align_us and self._al_n_mag > 0:
            self._start(t_us)

    def _start(self, t_us: int) -> None:
        """Initialise the filter and the output predictor from the alignment averages."""
        n = self._al_n
        roll, pitch = tilt_from_accel(self._al_acc[0] / n, self._al_acc[1] / n, self._al_acc[2] / n)
        m = [c / self._al_n_mag for c in self._al_mag]
        yaw = yaw_from_mag(m[0], m[1], m[2], roll, pitch, self._dec_rad)
        quat = tuple(quat_from_euler(roll, pitch, yaw).tolist())
        self._field_hd = heading_innovation(dcm(*quat), m[0], m[1], m[2], self._dec_rad)[1:]
        baro_m = self._al_baro / self._al_n_baro if self._al_n_baro else 0.0
        p = self.params
        tilt_sd = math.hypot(p["EK_ABIAS_INIT"] / GRAVITY_MPS2, math.radians(0.2))
        self._tilt_var0, self._abias_var0 = tilt_sd ** 2, p["EK_ABIAS_INIT"] ** 2
        sd = np.zeros(N_STATES)
        sd[TH:TH + 3] = (tilt_sd, tilt_sd, math.radians(p["EK_YAW_INIT"]))
        sd[VEL:VEL + 3] = 0.3
        sd[POS:POS + 3] = p["EK_FAKE_P_NSE"]
        sd[BG:BG + 3] = p["EK_GBIAS_INIT"]
        sd[BA:BA + 3] = p["EK_ABIAS_INIT"]
        sd[BB] = p["EK_BARO_NSE"]
        sd[GB:GB + 3] = sd[G0:G0 + 3] = (p["EK_GPSB_SD"], p["EK_GPSB_SD"], p["EK_GPSB_VSD"])
        self._ekf.initialize(quat, baro_m, sd)
        self._gsf.align(roll, pitch)
        self._out = OutputPredictor(quat, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
        self._t_h_us = t_us
        self._acc = ZERO_DELTA
        for q in (self._horizon, self._baro_q, self._mag_q, self._gps_q, self._tas_q):
            q.clear()
        self.aligned = True

    # ------------------------------------------------------------------ one filter step

    def _step(self, t_h: int, delta: tuple, snap: tuple) -> None:
        """Predict to ``t_h``, fuse what is due there, pull the output predictor, refresh the health."""
        ekf = self._ekf
        ekf.predict(*delta)
        dt = delta[6]
        self._last_f = (delta[3] / dt, delta[4] / dt, delta[5] / dt)
        bg, ba = ekf.bg, ekf.ba
        a = self._gsf_acc                  # the yaw estimator runs at half the filter rate
        a = (a[0] + delta[0] - bg[0] * dt, a[1] + delta[1] - bg[1] * dt, a[2] + delta[2] - bg[2] * dt,
             a[3] + delta[3] - ba[0] * dt, a[4] + delta[4] - ba[1] * dt, a[5] + delta[5] - ba[2] * dt, a[6] + dt)
        if self._steps % GSF_EVERY:
            self._gsf_acc = a
        else:
            self._gsf.predict(*a, self._tas_mps)
            self._gsf_acc = ZERO_DELTA
        self._t_h_us = t_h
        self._steps += 1
        if self._steps % SYMMETRIZE_EVERY == 0:
            ekf.symmetrize()
        due = t_h + self._period_us // 2
        baro = self._baro_q.pop_due(due)
        if baro is not None:
            self._fuse_scalar("baro", H_BARO, baro[1] - (ekf.bb - ekf.p[2]), self._baro_var, t_h)
        mag = self._mag_q.pop_due(due)
        if mag is not None and not self.mag_inhibited:
            self._fuse_mag(mag[1], t_h)
        tas = self._tas_q.pop_due(due)
        if tas is not None and tas[1] >= self._tas_min and self.in_air:
            self._fuse_airspeed(tas[1], t_h)
        gps = self._gps_q.pop_due(due)
        if self._gsf_flying != self.in_air:
            self._gsf_flying = self.in_air
            self._ba_at_takeoff = list(ekf.ba) if self.in_air else None
            if not self.in_air:
                self._gsf.reset_bank()        # on the ground: handling and multipath would mislead it
                self.yaw_resets = 0
                self.mag_inhibited = False
        if gps is not None and self._gps_usable(gps[1]):
            if self.in_air:
                vn, ve, _ = gps[1].vel_ned_mps.tolist()
                self._gsf.fuse_velocity(vn, ve, math.sqrt(self._gps_v_var))
            if self.origin is None:
                self._set_origin(gps[1], t_h)
            else:
                self._fuse_gps(gps[1], t_h)
        if self.origin is None and self._steps % FAKE_POS_EVERY == 0:
            self._fuse_scalar(None, ((POS, 1.0),), -ekf.p[0], self._fake_var, t_h)
            self._fuse_scalar(None, ((POS + 1, 1.0),), -ekf.p[1], self._fake_var, t_h)
        self._out.correct(snap, ekf.q, ekf.v, ekf.p, min(1.0, delta[6] / self._out_tau_s))
        if self._steps % HEALTH_EVERY == 0:
            self._update_health(t_h)
            self._check_yaw(t_h)

    def _fuse_scalar(self, sensor: str | None, h: tuple[tuple[int, float], ...], innov: float, var: float,
                     t_h: int) -> None:
        """Gate one scalar reading (``sensor`` None: not gated) and fuse it if it passes."""
        ekf = self._ekf
        pht, pht_list, sd = ekf.scalar_innovation_sd(h, var)
        if sensor is not None:
            stats = self.stats[sensor]
            ratio = abs(innov) / (self._gates[sensor] * sd)
            self.innovations[SCALAR_SLOT[sensor]] = innov
            self.innovations[RATIO_SLOT[sensor]] = ratio
            if not stats.record(t_h, ratio):
                if sensor == "baro" and stats.rejected_for_us(t_h) > self._retry_us:
                    self._reset_onto(sensor, [(innov, var)], t_h)
                return
        ekf.fuse_scalar(pht, pht_list, sd, innov)

    def _fuse_mag(self, m: list[float], t_h: int) -> None:
        """Compass heading of the field rotated into NED, never reset onto (a disturbed compass stays rejected)."""
        r = dcm(*self._ekf.q)
        if abs(r[2][0]) > MAX_MAG_PITCH_SIN:
            return
        innov, b_h, b_d = heading_innovation(r, m[0], m[1], m[2], self._dec_rad)
        # the Jacobian and the noise from the averaged field (MAG_FIELD_GAIN), not from this reading
        h_avg, d_avg = self._field_hd
        self._field_hd = (h_avg + MAG_FIELD_GAIN * (b_h - h_avg), d_avg + MAG_FIELD_GAIN * (b_d - d_avg))
        h_avg = max(h_avg, MIN_HORIZONTAL_FIELD_GAUSS)
        hx, hy, hz = heading_jacobian(d_avg, h_avg, self._dec_rad)
        self._fuse_scalar("mag", ((TH, hx), (TH + 1, hy), (TH + 2, hz)), innov, (self._mag_sd / h_avg) ** 2, t_h)

    def _fuse_airspeed(self, tas_mps: float, t_h: int) -> None:
        """True airspeed ``|v − w|`` (zero vertical wind), then a synthetic sideslip of zero (EKF3's
        ``fuseSideslip``): the body-y component of the air-relative velocity, ``b_yᵀ (v − w)``, reads 0
        with noise TAS · EK_BETA_NSE; its attitude Jacobian is ``b_y × (v − w)``. Together they make the
        wind observable without waiting for turns. The first fusion starts the wind states: wind = ground
        velocity − airspeed along the nose, with EK_WIND_INIT uncertainty."""
        ekf = self._ekf
        self._tas_mps = tas_mps
        if not self.wind_active:
            r = dcm(*ekf.q)
            ekf.wind = [ekf.v[0] - tas_mps * r[0][0], ekf.v[1] - tas_mps * r[1][0]]
            ekf.reset_state(WIND, (), self._wind_var0)
            ekf.reset_state(WIND + 1, (), self._wind_var0)
            self.wind_active = True
            self._ekf_noise()
        vn, ve, vd = ekf.v[0] - ekf.wind[0], ekf.v[1] - ekf.wind[1], ekf.v[2]
        pred = math.sqrt(vn * vn + ve * ve + vd * vd)
        if pred < 1.0:
            return                        # direction of the relative wind undefined
        hn, he, hd = vn / pred, ve / pred, vd / pred
        self._fuse_scalar("tas", ((VEL, hn), (VEL + 1, he), (VEL + 2, hd), (WIND, -hn), (WIND + 1, -he)),
                          tas_mps - pred, self._tas_var, t_h)
        r = dcm(*ekf.q)
        yn, ye, yd = r[0][1], r[1][1], r[2][1]                      # body y axis in NED
        vn, ve, vd = ekf.v[0] - ekf.wind[0], ekf.v[1] - ekf.wind[1], ekf.v[2]
        h = ((TH, ye * vd - yd * ve), (TH + 1, yd * vn - yn * vd), (TH + 2, yn * ve - ye * vn),
             (VEL, yn), (VEL + 1, ye), (VEL + 2, yd), (WIND, -yn), (WIND + 1, -ye))
        self._fuse_scalar("beta", h, -(yn * vn + ye * ve + yd * vd), (tas_mps * self._beta_sd) ** 2, t_h)

    def _gps_usable(self, g: GpsSample) -> bool:
        return g.fix_type >= GPS_FIX_3D and g.num_sats >= self._min_sats and g.eph_m <= self._max_eph

    def _fuse_gps(self, g: GpsSample, t_h: int) -> None:
        """GPS position (with its correlated error state) and velocity, gated per group (horizontal
        position, height, velocity) and fused in one filterpy update."""
        ekf = self._ekf
        zn, ze, zd = geodetic_to_ned(g.lat_deg, g.lon_deg, g.alt_m, self.origin).tolist()
        lag_s = (g.t_us - t_h) * 1e-6
        if lag_s < -1.5e-6 * self._period_us:
            lag_s = 0.0       # older than the horizon (EK_GPS_DELAY < receiver latency): fused as if current
        p, v, a = ekf.p, ekf.v, ekf.accel_ned
        gb = [ekf.gb[i] - ekf.g0[i] for i in range(3)]
        vn, ve, vd = g.vel_ned_mps.tolist()
        var_h = max(self._gps_p_var, g.eph_m ** 2 - self._gpsb_var_h)
        var_v = max(self._gps_h_var, g.epv_m ** 2 - self._gpsb_var_v)
        innov = [zn - (p[0] + gb[0] + v[0] * lag_s), ze - (p[1] + gb[1] + v[1] * lag_s),
                 zd - (p[2] + gb[2] + v[2] * lag_s), vn - (v[0] + a[0] * lag_s),
                 ve - (v[1] + a[1] * lag_s), vd - (v[2] + a[2] * lag_s)]
        var = [var_h, var_h, var_v, self._gps_v_var, self._gps_v_var, self._gps_vd_var]
        self.innovations[GPS_SLOT] = innov
        if self._gps_reset_pending:
            self._gps_reset_pending = False
            self._reset_onto("gps_vel", [(innov[i], var[i]) for i in (3, 4, 5)], t_h)
            self._reset_onto("gps_pos", [(innov[i], var[i]) for i in (0, 1)], t_h)
            return
        s = ekf.unit_row_variances(GPS_S_INDEX, var)
        gates = self._gps_gates
        ratio = [abs(innov[i]) / (gates[i] * math.sqrt(s[i])) for i in range(6)]
        keep = [True] * 6
        for sensor, rows in GPS_GROUPS:
            stats = self.stats[sensor]
            gap = stats.since_fused_s(t_h) > AIDING_GAP_S
            group_ratio = self.innovations[RATIO_SLOT[sensor]] = max(ratio[i] for i in rows)
            if stats.record(t_h, group_ratio):
                if gap and sensor == "gps_pos":
                    self._aiding_since_us = t_h
                continue
            for i in rows:
                keep[i] = False
            if stats.rejected_for_us(t_h) > self._retry_us:
                self._reset_onto(sensor, [(innov[i], var[i]) for i in rows], t_h)
        H = self._gps_H
        if not all(keep):
            sel = [i for i in range(6) if keep[i]]
            if not sel:
                return
            H, innov, var = H[sel], [innov[i] for i in sel], [var[i] for i in sel]
        ekf.fuse(H, np.array(innov), np.array(var))

    # ------------------------------------------------------------------ resets

    def _reset_onto(self, sensor: str, innov_var: list[tuple[float, float]], t_h: int) -> None:
        """Snap the state onto a stream that has been rejected for EK_RETRY_S (EKF3's GPS reset)."""
        ekf = self._ekf
        d = [0.0] * 9
        if sensor == "gps_pos":
            for i, (y, var) in enumerate(innov_var):
                d[6 + i] = y
                ekf.reset_state(POS + i, ((GB + i, -1.0), (G0 + i, 1.0)), var)
            ekf.p = [ekf.p[0] + d[6], ekf.p[1] + d[7], ekf.p[2]]
        elif sensor == "gps_vel":
            for i, (y, var) in enumerate(innov_var):
                d[3 + i] = y
                ekf.reset_state(VEL + i, (), var)
            ekf.v = [ekf.v[i] + d[3 + i] for i in range(3)]
        elif sensor == "gps_hgt":
            y, var = innov_var[0]
            d[8] = y
            ekf.p = [ekf.p[0], ekf.p[1], ekf.p[2] + y]
            ekf.bb += y           # the baro keeps its innovation: it is relative, GPS sets the datum
            ekf.reset_state(POS + 2, ((GB + 2, -1.0), (G0 + 2, 1.0)), var)
        else:  # baro: the offset absorbs the disagreement
            y, var = innov_var[0]
            ekf.bb += y
            ekf.reset_state(BB, ((POS + 2, 1.0),), var)
        self.stats[sensor].last_fused_us = t_h
        self.stats[sensor].rejecting_since_us = None
        self._apply_reset(d)

    def _apply_reset(self, d: list[float]) -> None:
        """Pass a reset (attitude, velocity, position deltas) to the output state at full gain, and add its
        position step to :attr:`position_reset_ned_m` (targets captured from the estimate move with it)."""
        self._out.apply(d)
        r = self.position_reset_ned_m
        self.position_reset_ned_m = (r[0] + d[6], r[1] + d[7], r[2] + d[8])

    def _set_origin(self, g: GpsSample, t_h: int) -> None:
        """The first good fix defines the NED origin: the position is reset to it (at its time of
        validity), and its correlated error becomes part of the datum. The origin is thus where the
        vehicle was at that fix, known to the fix's white noise; the GPS's correlated error starts
        independent of the position, so later GPS wander goes into it rather than into the position, and
        the height stays on the baro datum (ArduPilot's baro-relative height) instead of migrating to the
        first fix's altitude error (σ EK_GPSB_VSD) over the error's time constant."""
        ekf = self._ekf
        self.origin = (g.lat_deg, g.lon_deg, g.alt_m)
        lag_s = max(-0.5e-6 * self._period_us, min(0.5e-6 * self._period_us, (g.t_us - t_h) * 1e-6))
        old = ekf.p
        ekf.p = [-ekf.v[0] * lag_s, -ekf.v[1] * lag_s, -ekf.v[2] * lag_s]
        d = [0.0] * 6 + [ekf.p[i] - old[i] for i in range(3)]
        ekf.bb += d[8]
        ekf.gb = [0.0, 0.0, 0.0]
        ekf.g0 = [0.0, 0.0, 0.0]
        white = (max(self._gps_p_var, g.eph_m ** 2 - self._gpsb_var_h),) * 2 + (
            max(self._gps_h_var, g.epv_m ** 2 - self._gpsb_var_v),)
        for i in range(3):
            ekf.reset_state(GB + i, (), self._gpsb_var_v if i == 2 else self._gpsb_var_h)
            ekf.reset_state(G0 + i, ((GB + i, 1.0),), 0.0)      # the datum's error: the error now, then constant
            ekf.reset_state(POS + i, (), white[i])
        # the baro offset was relative to the boot height; against the new datum it errs as the height
        ekf.reset_state(BB, ((POS + 2, 1.0),), self._baro_var)
        self._apply_reset(d)
        for name in ("gps_pos", "gps_hgt", "gps_vel"):
            self.stats[name].last_fused_us = t_h
        self._aiding_since_us = t_h

    def _check_yaw(self, t_h: int) -> None:
        """Emergency yaw reset (EKF3/EKF2 style): when the compass-free yaw estimator (:mod:`.yaw_gsf`) is
        valid in flight and has disagreed with the filter's yaw by more than EK_GSF_YAW_ERR and 3 σ for
        half a second, the filter's yaw is reset onto it (at most EK_GSF_RST_MAX times a flight), and the
        compass, which the filter had been agreeing with, is not fused again until the vehicle has landed
        (as EKF3 and EKF2 do): yaw is then held by GPS velocity through manoeuvres.

        Only if the filter's own GPS velocity innovations fail their gate (YAW_RESET_VEL_RATIO) in that
        half second (EKF2's emergency reset also waits for failing innovations): a wrong yaw shows in
        them as soon as the vehicle accelerates, while in a straight, steady climb — a fixed wing's
        take-off — the yaw estimator has nothing to tell headings apart and may settle anywhere."""
        gsf = self._gsf
        if not (self.in_air and gsf.valid and self.yaw_resets < self._gsf_resets_max):
            self._gsf_disagree_since_us = None
            return
        ekf = self._ekf
        diff = wrap_pi(gsf.yaw_rad - quat_to_euler(ekf.q)[2])
        var = gsf.yaw_var_rad2 + ekf.kf.P[TH + 2, TH + 2]
        if abs(diff) <= max(self._gsf_yaw_rad, 3.0 * math.sqrt(var)):
            self._gsf_disagree_since_us = None
            return
        if self._gsf_disagree_since_us is None:
            self._gsf_disagree_since_us = t_h
            self._gsf_vel_ratio_peak = 0.0
        self._gsf_vel_ratio_peak = max(self._gsf_vel_ratio_peak, self.stats["gps_vel"].test_ratio)
        if (t_h - self._gsf_disagree_since_us >= YAW_RESET_AFTER_US
                and self._gsf_vel_ratio_peak >= YAW_RESET_VEL_RATIO):
            self._reset_yaw(diff, gsf.yaw_var_rad2)
            self._gsf_disagree_since_us = None

    def _reset_yaw(self, dyaw_rad: float, var_rad2: float) -> None:
        """Turn the filter (and the output) about the vertical by ``dyaw_rad``; the yaw error becomes the
        new source's, independent of the rest of the state.

        While the yaw was wrong, GPS velocity saw accelerations in the wrong direction and the filter
        explained them with tilt and the horizontal accelerometer bias, in a combination that hovering
        at a steady heading cannot observe. The bias is therefore put back to its value at take-off (a
        bias barely moves within a flight) and the tilt turned so that the predicted acceleration is
        unchanged: the tilt error goes with it. Both then restart from their alignment uncertainty."""
        ekf = self._ekf
        ekf.q = rotvec_mul_quat(0.0, 0.0, dyaw_rad, ekf.q)
        ba0 = self._ba_at_takeoff
        if ba0 is not None:
            ba = ekf.ba
            fx, fy, fz = self._last_f
            r = dcm(*ekf.q)
            u = (fx - ba0[0], fy - ba0[1], fz - ba[2])                # bias-corrected specific force after
            d_b = (ba0[0] - ba[0], ba0[1] - ba[1], 0.0)               # the change of the bias (body)
            w = [r[i][0] * u[0] + r[i][1] * u[1] + r[i][2] * u[2] for i in range(3)]
            d = [r[i][0] * d_b[0] + r[i][1] * d_b[1] + r[i][2] * d_b[2] for i in range(3)]
            ww = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
            if ww > 1.0:                                              # (not in free fall)
                # the smallest rotation δθ with δθ × w = d (d's part along w cannot be rotated away)
                ekf.q = rotvec_mul_quat((w[1] * d[2] - w[2] * d[1]) / ww, (w[2] * d[0] - w[0] * d[2]) / ww,
                                        (w[0] * d[1] - w[1] * d[0]) / ww, ekf.q)
                ekf.ba = [ba0[0], ba0[1], ba[2]]
        ekf.reset_state(TH + 2, (), var_rad2)
        for i, var in ((TH, self._tilt_var0), (TH + 1, self._tilt_var0), (BA, self._abias_var0),
                       (BA + 1, self._abias_var0)):
            ekf.reset_state(i, (), max(var, ekf.kf.P[i, i]))
        self._out.apply((0.0, 0.0, dyaw_rad) + (0.0,) * 6)
        self.yaw_resets += 1
        self.mag_inhibited = True
        self._gps_reset_pending = True    # velocity and position were built on the wrong yaw

    # ------------------------------------------------------------------ health

    def _update_health(self, t_h: int) -> None:
        ekf = self._ekf
        d = ekf.kf.P.diagonal().tolist()
        tilt_var = max(d[TH], d[TH + 1])
        if not self._diverged and (not ekf.finite(d) or tilt_var > self._div_tilt_rad ** 2):
            self._diverged = True
        since_pos = self.stats["gps_pos"].since_fused_s(t_h)
        has_origin = self.origin is not None
        self.gps_lost = has_origin and since_pos > self._pos_tout_s
        self.healthy = not self._diverged and not (has_origin and since_pos > self._hlth_tout_s)
        self.position_valid = has_origin and self.healthy and not self.gps_lost
        c_pos, c_vel, c_tilt, c_yaw, c_time = self._conv
        self.converged = (self.position_valid and self._aiding_since_us is not None
                          and (t_h - self._aiding_since_us) * 1e-6 >= c_time
                          and max(d[POS], d[POS + 1]) < c_pos ** 2
                          and max(d[VEL], d[VEL + 1], d[VEL + 2]) < c_vel ** 2
                          and tilt_var < c_tilt ** 2 and d[TH + 2] < c_yaw ** 2)

    def status(self) -> InsStatus:
        """Health snapshot for EKF_STATUS_REPORT / SYS_STATUS (cheap enough for a few Hz)."""
        t_h = self._t_h_us
        st = self.stats
        ekf = self._ekf
        d = ekf.kf.P.diagonal().tolist() if self.aligned else [0.0] * N_STATES
        sd = [math.sqrt(max(x, 0.0)) for x in d]
        recent = {name: s.since_fused_s(t_h) <= self._pos_tout_s for name, s in st.items()}
        attitude_ok = self.aligned and not self._diverged
        flags = estimator_flags(
            attitude=attitude_ok,
            vel_horiz=attitude_ok and (recent["gps_vel"] or self.origin is None),
            vel_vert=attitude_ok and (recent["gps_vel"] or recent["baro"]),
            pos_horiz=self.position_valid,
            pos_vert=attitude_ok and (recent["baro"] or recent["gps_hgt"]),
            const_pos=self.aligned and self.origin is None,
            pred_pos_horiz=self.position_valid and self.converged,
            gps_glitch=st["gps_pos"].rejecting_since_us is not None)
        return InsStatus(
            t_us=t_h, aligned=self.aligned, converged=self.converged, healthy=self.healthy,
            gps_lost=self.gps_lost, pos_horiz_valid=self.position_valid, flags=flags,
            velocity_variance=st["gps_vel"].test_ratio, pos_horiz_variance=st["gps_pos"].test_ratio,
            pos_vert_variance=max(st["baro"].test_ratio, st["gps_hgt"].test_ratio),
            compass_variance=st["mag"].test_ratio, terrain_alt_variance=0.0,
            airspeed_variance=st["tas"].test_ratio,
            test_ratio={n: s.test_ratio for n, s in st.items()},
            rejected={n: s.rejected for n, s in st.items()},
            since_fused_s={n: s.since_fused_s(t_h) for n, s in st.items()},
            vel_sd_mps=tuple(sd[VEL:VEL + 3]), pos_sd_m=tuple(sd[POS:POS + 3]),
            tilt_sd_rad=max(sd[TH], sd[TH + 1]), yaw_sd_rad=sd[TH + 2],
            gyro_bias_radps=tuple(ekf.bg), accel_bias_mps2=tuple(ekf.ba), baro_offset_m=ekf.bb,
            wind_ne_mps=tuple(ekf.wind) if self.wind_active else None)

    def horizon_state(self) -> tuple[int, list[float], list[float], list[float], np.ndarray]:
        """The delayed filter itself: ``(t_us, quat, vel_ned, pos_ned, P)`` at the fusion horizon
        (for consistency checks and logs; ``P`` a copy of the 24×24 error covariance)."""
        ekf = self._ekf
        return self._t_h_us, list(ekf.q), list(ekf.v), list(ekf.p), ekf.kf.P.copy()
