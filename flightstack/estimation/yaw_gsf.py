"""Emergency yaw estimator without a compass: a Gaussian sum filter of 3-state yaw EKFs (EKF-GSF).

After P. Riseborough's EKF-GSF (PX4 EKF2 and ArduPilot EKF3 ``EKFGSF_yaw``), written from its published
structure. A complementary-filter AHRS follows the tilt from the gyro and accelerometer; a bank of N EKFs
on ``(v_north, v_east, yaw)``, started with yaws spread evenly over the circle, each rotates the delta
velocity into NED with its own yaw, is predicted with it and corrected with GPS north/east velocity. Once
the vehicle accelerates horizontally, only yaws that rotate the measured specific force onto the GPS
velocity change predict the velocity: each fusion multiplies every model's weight by the Gaussian
likelihood of its innovation, and the output is the weighted circular mean of the models' yaws with the
weighted spread (plus their own variances) as its variance.

One AHRS instead of N: the complementary filter's tilt correction, bias learning and centripetal
correction depend only on the body-frame down vector (the third row of the FRD→NED matrix), which a
rotation about the vertical leaves unchanged. So the published N AHRS — one per model, each with its yaw
overwritten by its EKF — are exactly one AHRS ``R`` left-multiplied by a yaw rotation: model ``i`` holds
the offset ``ψᵢ − ψ(R)`` as its yaw state, its attitude is ``Rz(offsetᵢ) R`` and its yaw (Z-Y-X Euler, as
the main filter uses) is ``ψ(R) + offsetᵢ``. The EKF's yaw prediction is the AHRS's yaw change and its
Jacobian needs only the NED delta velocity, so nothing per model is trigonometric between fusions.

Tilt reference (a departure from the references, which only reduce the accelerometer gain as |f| leaves
1 g): a multirotor's accelerometer reads only the thrust axis, so during sustained horizontal
acceleration (|f| ≈ 1.1 g in a 0.45 g turn) it pulls the AHRS towards a wrong "level", and the tilt error
becomes a yaw error of about ``g·tilt/|a|`` (13° on the synthetic 8 m/s circle). The correction is
therefore also faded out with the GPS horizontal acceleration — a yaw-free quantity, so one AHRS still
serves every model — and the AHRS runs on the (bias-corrected) gyro alone while the vehicle manoeuvres.

Robustness (beyond the weight floor of the references): every model clips its innovation at ``gate_sd``
standard deviations for the state update (as PX4/ArduPilot do) and for its likelihood, so one reading can
shift the weights by at most ``exp(gate_sd²/2)``; a reading that every model rejects is not fused at all
(a glitch no yaw explains); the first reading accepted after such a spell resets the models' velocities
onto it instead of being fused, and ``retry_s`` of rejected readings restart the bank on the GPS
velocity (ArduPilot restarts the estimate after a GPS glitch).

Written on Python floats (hand-written 3-state algebra: a numpy call on these tiny arrays costs more than
the arithmetic), for a 40 Hz loop beside the navigation filter. Frames as in :mod:`flightstack.frames`:
NED, body FRD, quaternions scalar-last rotating FRD→NED.
"""

from __future__ import annotations

import math

from flightstack.estimation.nav_math import tilt_from_accel, wrap_pi
from flightstack.frames import GRAVITY_MPS2

TWO_PI = 2.0 * math.pi
MIN_DT_S = 1e-4
ALIGN_G_TOL = 0.1             # self-alignment only while |specific force| is within 10 % of g
BIAS_SPIN_LIMIT_RADPS = math.radians(10.0)   # no AHRS gyro-bias learning above this rate
BIAS_LIMIT_RADPS = 0.05
MIN_STATE_VAR = 1e-6
ACCEL_LPF_SPEEDUP = 10.0      # the accel low-pass is 10x faster than the tilt correction
GPS_ACCEL_TAU_S = 0.5         # low-pass of the GPS horizontal acceleration
MAX_GPS_GAP_S = 1.0           # no acceleration from two fixes further apart

# model list layout: velocity N, E; yaw offset from the AHRS; cos, sin of the offset; P (upper triangle)
VN, VE, OFF, COS, SIN, P00, P01, P02, P11, P12, P22 = range(11)


class YawGsf:
    """Bank of ``n_models`` yaw EKFs on one tilt AHRS, combined as a Gaussian sum.

    Feed :meth:`predict` every filter step with bias-corrected IMU deltas (body FRD) and
    :meth:`fuse_velocity` with GPS velocity at the same instant (the same delayed horizon as the main
    filter). Velocity fusion starts at the first :meth:`fuse_velocity` after the tilt is aligned; call it
    only while flying (the references keep the bank stopped on the ground, where handling and GPS
    multipath would mislead it), and :meth:`reset_bank` on landing.
    """

    __slots__ = ("_n", "_gyro_noise", "_accel_noise", "_tilt_gain", "_bias_gain", "_min_vel_var",
                 "_gate2", "_valid_var", "_min_fusions", "_min_accel", "_retry_s", "_weight_floor",
                 "_q", "_bias", "_acc_f", "_aligned", "_models", "_w", "_active", "_n_fused",
                 "_rejected_s", "_off_comp", "_tilt_accel_lim", "_gps_v", "_gps_dt", "_acc_h", "_fade")

    def __init__(self, n_models: int = 5, gyro_noise_radps: float = 0.1, accel_noise_mps2: float = 2.0,
                 tilt_gain_hz: float = 0.2, gyro_bias_gain_hz: float = 0.04, min_vel_sd_mps: float = 0.1,
                 tilt_accel_limit_mps2: float = 1.0, gate_sd: float = 5.0,
                 valid_yaw_sd_rad: float = math.radians(15.0), min_fusions: int = 20,
                 min_accel_mps2: float = 0.5, retry_s: float = 5.0, weight_floor: float = 1e-5):
        """``gyro_noise_radps`` and ``accel_noise_mps2``: yaw-rate and horizontal-acceleration errors of
        the EKF prediction, applied per step as ``(noise · dt)²`` (as the references do);
        ``tilt_gain_hz`` and ``gyro_bias_gain_hz``: complementary-filter gains; ``tilt_accel_limit_mps2``:
        GPS horizontal acceleration at which the tilt correction has faded out; :attr:`valid` once the
        composite yaw σ is below ``valid_yaw_sd_rad`` after ``min_fusions`` fusions made while the GPS
        horizontal acceleration was at least ``min_accel_mps2`` (yaw is only observable then); after
        ``retry_s`` of readings that every model rejects, the bank restarts on the GPS velocity."""
        if n_models < 2:
            raise ValueError("the GSF needs at least two models")
        self._n = n_models
        self._gyro_noise = gyro_noise_radps
        self._accel_noise = accel_noise_mps2
        self._tilt_gain = tilt_gain_hz
        self._bias_gain = gyro_bias_gain_hz
        self._min_vel_var = min_vel_sd_mps ** 2
        self._tilt_accel_lim = tilt_accel_limit_mps2
        self._gate2 = gate_sd ** 2
        self._valid_var = valid_yaw_sd_rad ** 2
        self._min_fusions = min_fusions
        self._min_accel = min_accel_mps2
        self._retry_s = retry_s
        self._weight_floor = weight_floor
        self.reset()

    # ------------------------------------------------------------------ state control

    def reset(self) -> None:
        """Back to the constructed state: tilt unaligned, bank stopped."""
        self._q = [0.0, 0.0, 0.0, 1.0]
        self._bias = [0.0, 0.0, 0.0]
        self._acc_f = [0.0, 0.0, -GRAVITY_MPS2]
        self._aligned = False
        self.reset_bank()

    def reset_bank(self) -> None:
        """Stop velocity fusion and forget the yaw hypotheses; the AHRS keeps running (e.g. on landing:
        the next :meth:`fuse_velocity` restarts the bank)."""
        n = self._n
        self._models: list[list[float]] = [[0.0] * 11 for _ in range(n)]
        self._w = [1.0 / n] * n
        self._active = False
        self._n_fused = 0
        self._rejected_s = 0.0
        self._off_comp = 0.0
        self._gps_v: tuple[float, float] | None = None
        self._gps_dt = 0.0
        self._acc_h = [0.0, 0.0]        # low-passed GPS horizontal acceleration, NE
        self._fade = 1.0                # tilt-correction factor from it

    def align(self, roll_rad: float, pitch_rad: float) -> None:
        """Set the AHRS tilt (from the ground alignment or the main filter); its yaw is arbitrary."""
        cr, sr = math.cos(0.5 * roll_rad), math.sin(0.5 * roll_rad)
        cp, sp = math.cos(0.5 * pitch_rad), math.sin(0.5 * pitch_rad)
        self._q = [sr * cp, cr * sp, -sr * sp, cr * cp]
        g_cp = GRAVITY_MPS2 * math.cos(pitch_rad)     # the specific force at rest in that attitude
        self._acc_f = [GRAVITY_MPS2 * math.sin(pitch_rad), -g_cp * math.sin(roll_rad), -g_cp * math.cos(roll_rad)]
        self._aligned = True

    # ------------------------------------------------------------------ prediction

    def predict(self, dax: float, day: float, daz: float, dvx: float, dvy: float, dvz: float, dt_s: float,
                airspeed_mps: float = 0.0) -> None:
        """One step on bias-corrected delta angle (rad) and delta velocity (m/s), body FRD, over ``dt_s``.

        ``airspeed_mps`` > 0 (fixed wing) removes the centripetal acceleration of a coordinated turn
        (``ω × (V, 0, 0)``, body x along the airspeed) from the tilt reference. Before :meth:`align`, the
        tilt self-aligns on the first step whose specific force is within 10 % of g.
        """
        if dt_s < MIN_DT_S:
            return
        self._gps_dt += dt_s
        inv_dt = 1.0 / dt_s
        fx, fy, fz = dvx * inv_dt, dvy * inv_dt, dvz * inv_dt
        acc = self._acc_f
        if not self._aligned:
            if abs(math.sqrt(fx * fx + fy * fy + fz * fz) - GRAVITY_MPS2) < ALIGN_G_TOL * GRAVITY_MPS2:
                self.align(*tilt_from_accel(fx, fy, fz))
                self._acc_f = [fx, fy, fz]
            return
        # low-passed specific force: the tilt reference, less sensitive to vibration
        c = min(ACCEL_LPF_SPEEDUP * self._tilt_gain * dt_s, 1.0)
        ax = acc[0] + c * (fx - acc[0])
        ay = acc[1] + c * (fy - acc[1])
        az = acc[2] + c * (fz - acc[2])
        self._acc_f = [ax, ay, az]

        x, y, z, w = self._q
        xx, yy, zz = x * x, y * y, z * z
        xy, xz, yz, wx, wy, wz = x * y, x * z, y * z, w * x, w * y, w * z
        r00, r01, r02 = 1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy)
        r10, r11, r12 = 2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx)
        kx, ky, kz = 2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy)   # NED down in body

        # tilt correction: rotate the estimated down towards the measured one, less gain away from 1 g
        a_norm = math.sqrt(ax * ax + ay * ay + az * az)
        cx = cy = cz = 0.0
        bias = self._bias
        if a_norm > 0.5 * GRAVITY_MPS2:
            if airspeed_mps > 0.0:
                ay -= airspeed_mps * daz * inv_dt
                az += airspeed_mps * day * inv_dt
            attenuation = 1.0 if airspeed_mps > 0.0 and a_norm > GRAVITY_MPS2 else 2.0
            g_err = min(attenuation * abs(a_norm - GRAVITY_MPS2) / GRAVITY_MPS2, 1.0)
            gain = self._tilt_gain * (1.0 - g_err) ** 2 * self._fade / a_norm
            cx, cy, cz = (ky * az - kz * ay) * gain, (kz * ax - kx * az) * gain, (kx * ay - ky * ax) * gain
            if dax * dax + day * day + daz * daz < (BIAS_SPIN_LIMIT_RADPS * dt_s) ** 2:
                k = self._bias_gain * dt_s
                lim = BIAS_LIMIT_RADPS
                bias = [max(-lim, min(lim, bias[0] - cx * k)), max(-lim, min(lim, bias[1] - cy * k)),
                        max(-lim, min(lim, bias[2] - cz * k))]
                self._bias = bias
        tx = dax + (cx - bias[0]) * dt_s
        ty = day + (cy - bias[1]) * dt_s
        tz = daz + (cz - bias[2]) * dt_s

        # delta velocity in NED at the mid-interval attitude (first order), horizontal part
        ux = dvx + 0.5 * (ty * dvz - tz * dvy)
        uy = dvy + 0.5 * (tz * dvx - tx * dvz)
        uz = dvz + 0.5 * (tx * dvy - ty * dvx)
        dvn = r00 * ux + r01 * uy + r02 * uz
        dve = r10 * ux + r11 * uy + r12 * uz

        # attitude: q ⊗ [θ/2, 1] (small angle), normalised
        hx, hy, hz = 0.5 * tx, 0.5 * ty, 0.5 * tz
        qx = w * hx + x + y * hz - z * hy
        qy = w * hy - x * hz + y + z * hx
        qz = w * hz + x * hy - y * hx + z
        qw = w - x * hx - y * hy - z * hz
        s = 1.0 / math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        self._q = [qx * s, qy * s, qz * s, qw * s]

        if not self._active:
            return
        qv = (self._accel_noise * dt_s) ** 2
        qa = (self._gyro_noise * dt_s) ** 2
        for m in self._models:
            c, s = m[COS], m[SIN]
            dn = c * dvn - s * dve
            de = s * dvn + c * dve
            p02, p12, p22 = m[P02], m[P12], m[P22]
            m[VN] += dn
            m[VE] += de
            # P ← F P Fᵀ + Q with F = I + [[0, 0, −de], [0, 0, dn], [0, 0, 0]]
            m[P00] += (de * p22 - 2.0 * p02) * de + qv
            m[P01] += dn * p02 - de * p12 - de * dn * p22
            m[P02] = p02 - de * p22
            m[P11] += (2.0 * p12 + dn * p22) * dn + qv
            m[P12] = p12 + dn * p22
            m[P22] = p22 + qa

    # ------------------------------------------------------------------ velocity fusion

    def fuse_velocity(self, vn_mps: float, ve_mps: float, vel_sd_mps: float) -> None:
        """Fuse a GPS north/east velocity (1σ ``vel_sd_mps``, floored at ``min_vel_sd_mps``) into every
        model and update the weights. The first call after alignment starts the bank on it."""
        if not self._aligned:
            return
        since_s = self._gps_dt
        self._track_accel(vn_mps, ve_mps)
        r = max(vel_sd_mps * vel_sd_mps, self._min_vel_var)
        if not self._active:
            self._start_bank(vn_mps, ve_mps, r)
            return
        gate2 = self._gate2
        models = self._models
        tests = []
        for m in models:
            s00, s01, s11 = m[P00] + r, m[P01], m[P11] + r
            det = s00 * s11 - s01 * s01
            yn, ye = vn_mps - m[VN], ve_mps - m[VE]
            tests.append((det, ((s11 * yn - s01 * ye) * yn + (s00 * ye - s01 * yn) * ye) / det))
        if min(t for _, t in tests) > gate2:
            self._rejected_s += since_s
            if self._rejected_s >= self._retry_s:
                self._start_bank(vn_mps, ve_mps, r)
            return
        if self._rejected_s > 0.0:
            # after a rejected spell the velocities dead-reckoned: reset them onto the reading rather
            # than let their accumulated error (or a bank restarted on a glitch) be explained as yaw
            self._rejected_s = 0.0
            for m in models:
                m[VN], m[VE], m[P00], m[P01], m[P02], m[P11], m[P12] = vn_mps, ve_mps, r, 0.0, 0.0, r, 0.0
            return
        w = self._w
        cos, sin, exp, sqrt = math.cos, math.sin, math.exp, math.sqrt
        for i, m in enumerate(models):
            vn, ve, off, _, _, p00, p01, p02, p11, p12, p22 = m
            det, t = tests[i]
            inv = 1.0 / det
            i00, i01, i11 = (p11 + r) * inv, -p01 * inv, (p00 + r) * inv
            # K = P Hᵀ S⁻¹ (H picks the two velocities)
            k00, k01 = p00 * i00 + p01 * i01, p00 * i01 + p01 * i11
            k10, k11 = p01 * i00 + p11 * i01, p01 * i01 + p11 * i11
            k20, k21 = p02 * i00 + p12 * i01, p02 * i01 + p12 * i11
            if t > gate2:
                scale = sqrt(gate2 / t)
                yn, ye = (vn_mps - vn) * scale, (ve_mps - ve) * scale
                w[i] *= exp(-0.5 * gate2) * sqrt(inv)        # N(y; 0, S), 2π dropped
            else:
                yn, ye = vn_mps - vn, ve_mps - ve
                w[i] *= exp(-0.5 * t) * sqrt(inv)
            off = (off + k20 * yn + k21 * ye + math.pi) % TWO_PI - math.pi
            # P ← P − K H P
            m[:] = (vn + k00 * yn + k01 * ye, ve + k10 * yn + k11 * ye, off, cos(off), sin(off),
                    max(p00 - (k00 * p00 + k01 * p01), MIN_STATE_VAR), p01 - (k00 * p01 + k01 * p11),
                    p02 - (k00 * p02 + k01 * p12), max(p11 - (k10 * p01 + k11 * p11), MIN_STATE_VAR),
                    p12 - (k10 * p02 + k11 * p12), max(p22 - (k20 * p02 + k21 * p12), MIN_STATE_VAR))
        total = sum(w)
        floor = self._weight_floor
        w[:] = [max(wi / total, floor) for wi in w]
        total = sum(w)
        w[:] = [wi / total for wi in w]
        if math.hypot(*self._acc_h) >= self._min_accel:
            self._n_fused += 1
        self._composite()

    def _track_accel(self, vn_mps: float, ve_mps: float) -> None:
        """GPS horizontal acceleration (differenced, low-passed) and the tilt-correction fade from it."""
        prev, t = self._gps_v, self._gps_dt
        self._gps_v = (vn_mps, ve_mps)
        self._gps_dt = 0.0
        if prev is None or not 0.0 < t < MAX_GPS_GAP_S:
            return
        c = min(t / GPS_ACCEL_TAU_S, 1.0)
        a = self._acc_h
        a[0] += c * ((vn_mps - prev[0]) / t - a[0])
        a[1] += c * ((ve_mps - prev[1]) / t - a[1])
        self._fade = (1.0 - min(math.hypot(a[0], a[1]) / self._tilt_accel_lim, 1.0)) ** 2

    def _start_bank(self, vn_mps: float, ve_mps: float, r: float) -> None:
        """Models on the measured velocity, yaws spread evenly over the circle, equal weights."""
        n = self._n
        step = TWO_PI / n
        psi = self._ahrs_yaw()
        for i, m in enumerate(self._models):
            off = wrap_pi(-math.pi + (i + 0.5) * step - psi)
            m[:] = (vn_mps, ve_mps, off, math.cos(off), math.sin(off), r, 0.0, 0.0, r, 0.0, (0.5 * step) ** 2)
        self._w = [1.0 / n] * n
        self._active = True
        self._n_fused = 0
        self._rejected_s = 0.0
        self._composite()

    def _composite(self) -> None:
        """Weighted circular mean of the yaw offsets (changes only at fusions)."""
        sc = ss = 0.0
        for wi, m in zip(self._w, self._models):
            sc += wi * m[COS]
            ss += wi * m[SIN]
        self._off_comp = math.atan2(ss, sc)

    def _ahrs_yaw(self) -> float:
        x, y, z, w = self._q
        return math.atan2(2.0 * (x * y + w * z), 1.0 - 2.0 * (y * y + z * z))

    # ------------------------------------------------------------------ outputs

    @property
    def active(self) -> bool:
        """Velocity fusion has started (the yaw outputs mean something)."""
        return self._active

    @property
    def yaw_rad(self) -> float:
        """Composite yaw (Z-Y-X Euler, rad, in [−π, π)); the AHRS's arbitrary yaw before the bank starts."""
        return wrap_pi(self._ahrs_yaw() + self._off_comp)

    @property
    def yaw_var_rad2(self) -> float:
        """Composite yaw variance: Σ wᵢ (Pᵢ,yaw + (ψᵢ − ψ)²); that of a uniform yaw (π²/3) before the bank
        starts."""
        if not self._active:
            return math.pi ** 2 / 3.0
        oc = self._off_comp - math.pi
        var = 0.0
        for wi, m in zip(self._w, self._models):
            d = (m[OFF] - oc) % TWO_PI - math.pi
            var += wi * (m[P22] + d * d)
        return var

    @property
    def valid(self) -> bool:
        """Composite yaw usable for a reset: enough fusions while accelerating, σ below ``valid_yaw_sd_rad``."""
        return self._active and self._n_fused >= self._min_fusions and self.yaw_var_rad2 < self._valid_var

    @property
    def weights(self) -> tuple[float, ...]:
        return tuple(self._w)

    @property
    def model_yaws_rad(self) -> tuple[float, ...]:
        """Each model's yaw (for logs, like PX4's yaw_estimator_status)."""
        psi = self._ahrs_yaw()
        return tuple(wrap_pi(psi + m[OFF]) for m in self._models)

    @property
    def tilt_quat(self) -> tuple[float, float, float, float]:
        """The AHRS attitude FRD→NED, scalar last, with its (arbitrary) own yaw."""
        return tuple(self._q)
