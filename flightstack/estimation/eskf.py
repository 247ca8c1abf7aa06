"""Error-state EKF core of the navigation filter: nominal strapdown state plus a filterpy error filter.

Nominal state (Python floats): attitude quaternion FRD→NED (scalar last), NED velocity and position,
gyro and accelerometer biases (body FRD), barometer offset, GPS correlated position error (NED), that
error at the origin fix (NED, constant: the datum's own error), horizontal wind (NE).
The 24-element error state ``δx = (δθ, δv, δp, δb_g, δb_a, δb_baro, δb_gps, δb_gps0, δw)`` (``δθ`` a NED
rotation vector, ``q_true = exp(δθ) ⊗ q``) lives in a :class:`filterpy.kalman.KalmanFilter`: its ``predict`` runs
``P = F P Fᵀ + Q`` every step and its ``update`` the gain and Joseph-form covariance of the GPS vector
updates (the scalar baro, compass and airspeed updates use the optimal-gain form ``P −= K S Kᵀ`` on the
sparse row, for speed; ``tests/test_fusion_filterpy.py`` holds them to filterpy's ``update`` within 1e-12);
after each update the error estimate is injected into the nominal state and zeroed (Solà, "Quaternion
kinematics for the error-state Kalman filter", 2017, §7).

Measurement models (innovation = measured − predicted):

* GPS position  ``z = p + b_gps − b_gps0`` (relative to the origin fix),   GPS velocity ``z = v``
* baro height   ``z = −p_down + b_baro``
* compass       heading of the field rotated into NED, see :func:`nav_math.heading_innovation`
* airspeed      ``z = |v − w|`` (true airspeed; no vertical wind), and a synthetic sideslip of zero, see
  :meth:`flightstack.estimation.ins.InertialNav._fuse_airspeed`

The GPS error is first-order Gauss-Markov (time constant EK_GPSB_TAU), like the u-blox receiver's
slowly wandering position error. Positions are relative to the first fix, whose own error ``b_gps0`` is
part of the datum: the GPS position error relative to the datum, ``b_gps − b_gps0``, starts at zero and
grows to twice the receiver error's variance, which a single Gauss-Markov state cannot represent. The
baro offset and the wind are random walks (the wind's noise is zero until airspeed fusion starts: on a
multirotor the wind states stay inert).
"""

from __future__ import annotations

import math
import struct
from math import cos, sin, sqrt

import numpy as np
from filterpy.kalman import KalmanFilter
from scipy.linalg.blas import dger

from flightstack.frames import GRAVITY_MPS2

N_STATES = 24
TH, VEL, POS, BG, BA, BB, GB, G0, WIND = 0, 3, 6, 9, 12, 15, 16, 19, 22


def _block_index(row: int, col: int) -> list[int]:
    return [(row + i) * N_STATES + col + j for i in range(3) for j in range(3)]


# flat indices of F's attitude-dependent blocks, in the order predict() writes them
_DYN_INDEX = np.array(_block_index(TH, BG) + _block_index(VEL, TH) + _block_index(VEL, BA)
                      + _block_index(POS, TH) + _block_index(POS, BA))
_PACK_DYN = struct.Struct(f"{len(_DYN_INDEX)}d").pack


class ErrorStateEkf:
    """Strapdown propagation on accumulated IMU deltas; covariance prediction and vector updates
    through filterpy, scalar updates on the sparse measurement row (:meth:`fuse_scalar`)."""

    __slots__ = ("q", "v", "p", "bg", "ba", "bb", "gb", "g0", "wind", "accel_ned", "kf", "_F", "_Q", "_q_diag_rate",
                 "_gb_decay_rate", "_cached_dt", "_eye3", "_decay", "_F_flat", "_h")

    def __init__(self) -> None:
        self.kf = KalmanFilter(dim_x=N_STATES, dim_z=1)
        self.kf.x = np.zeros(N_STATES)
        self._F = np.eye(N_STATES)
        self._F_flat = self._F.reshape(-1)          # a view: indexed writes land in F
        self._h = np.zeros(N_STATES)                # dense scalar measurement row (scratch)
        self._Q = np.zeros((N_STATES, N_STATES))
        self._q_diag_rate = np.zeros(N_STATES)
        self._gb_decay_rate = 0.0
        self._cached_dt = -1.0
        self._decay = 1.0
        self._eye3 = np.eye(3)
        self.kf.F, self.kf.Q = self._F, self._Q     # updated in place; predict() then takes no arguments
        self.initialize((0.0, 0.0, 0.0, 1.0), 0.0, np.zeros(N_STATES))

    def initialize(self, quat: tuple[float, float, float, float], baro_offset_m: float,
                   sd: np.ndarray) -> None:
        """Nominal state at rest at the NED origin; ``sd`` the 1σ of each error-state element."""
        self.q = list(quat)
        self.v = [0.0, 0.0, 0.0]
        self.p = [0.0, 0.0, 0.0]
        self.bg = [0.0, 0.0, 0.0]
        self.ba = [0.0, 0.0, 0.0]
        self.bb = baro_offset_m
        self.gb = [0.0, 0.0, 0.0]
        self.g0 = [0.0, 0.0, 0.0]
        self.wind = [0.0, 0.0]
        self.accel_ned = [0.0, 0.0, 0.0]      # mean kinematic acceleration over the last step
        self.kf.x = np.zeros(N_STATES)
        self.kf.P = np.diag(np.asarray(sd, dtype=float) ** 2)

    def set_noise(self, gyro_nsd: float, accel_nsd: float, gyro_bias_nsd: float, accel_bias_nsd: float,
                  baro_bias_nsd: float, gps_err_sd_h: float, gps_err_sd_v: float, gps_err_tau_s: float,
                  wind_nsd: float = 0.0) -> None:
        """Process-noise densities (continuous, per √Hz), the GPS error's Gauss-Markov figures and the
        wind's random-walk density (0: wind states inert)."""
        rate = self._q_diag_rate
        rate[TH:TH + 3] = gyro_nsd ** 2
        rate[VEL:VEL + 3] = accel_nsd ** 2
        rate[BG:BG + 3] = gyro_bias_nsd ** 2
        rate[BA:BA + 3] = accel_bias_nsd ** 2
        rate[BB] = baro_bias_nsd ** 2
        # Gauss-Markov: db = -b/τ dt + w, stationary variance σ² → driving density 2σ²/τ
        rate[GB:GB + 2] = 2.0 * gps_err_sd_h ** 2 / gps_err_tau_s
        rate[GB + 2] = 2.0 * gps_err_sd_v ** 2 / gps_err_tau_s
        rate[WIND:WIND + 2] = wind_nsd ** 2
        self._gb_decay_rate = 1.0 / gps_err_tau_s
        self._cached_dt = -1.0

    def _set_constant_jacobians(self, dt_s: float) -> None:
        F = self._F
        F[POS:POS + 3, VEL:VEL + 3] = self._eye3 * dt_s
        self._decay = decay = math.exp(-dt_s * self._gb_decay_rate)
        for i in range(GB, GB + 3):
            F[i, i] = decay
        self._Q[np.diag_indices(N_STATES)] = self._q_diag_rate * dt_s
        self._cached_dt = dt_s

    def predict(self, dax: float, day: float, daz: float, dvx: float, dvy: float, dvz: float,
                dt_s: float) -> None:
        """Propagate by one accumulated IMU delta (raw delta angle rad, delta velocity m/s, body FRD,
        coning/sculling-compensated into the frame at the start of the interval)."""
        if dt_s != self._cached_dt:
            self._set_constant_jacobians(dt_s)
        bgx, bgy, bgz = self.bg
        bax, bay, baz = self.ba
        dax -= bgx * dt_s
        day -= bgy * dt_s
        daz -= bgz * dt_s
        dvx -= bax * dt_s
        dvy -= bay * dt_s
        dvz -= baz * dt_s
        x, y, z, w = self.q
        # R(q) as in dcm(), each product formed once (x2 = 2x: same bits as 2·(x·y), scaling by 2 is exact)
        x2, y2, z2, w2 = x + x, y + y, z + z, w + w
        xx, yy, zz = x2 * x, y2 * y, z2 * z
        xy, xz, yz = x2 * y, x2 * z, y2 * z
        wx, wy, wz = w2 * x, w2 * y, w2 * z
        r00, r01, r02 = 1.0 - (yy + zz), xy - wz, xz + wy
        r10, r11, r12 = xy + wz, 1.0 - (xx + zz), yz - wx
        r20, r21, r22 = xz - wy, yz + wx, 1.0 - (xx + yy)
        dn = r00 * dvx + r01 * dvy + r02 * dvz
        de = r10 * dvx + r11 * dvy + r12 * dvz
        dd = r20 * dvx + r21 * dvy + r22 * dvz
        vn, ve, vd = self.v
        v1n, v1e, v1d = vn + dn, ve + de, vd + dd + GRAVITY_MPS2 * dt_s
        h = 0.5 * dt_s
        p = self.p
        self.p = [p[0] + (vn + v1n) * h, p[1] + (ve + v1e) * h, p[2] + (vd + v1d) * h]
        self.v = [v1n, v1e, v1d]
        inv_dt = 1.0 / dt_s
        self.accel_ned = [dn * inv_dt, de * inv_dt, dd * inv_dt + GRAVITY_MPS2]
        self.q = quat_mul_rotvec(x, y, z, w, dax, day, daz)
        decay = self._decay
        gb = self.gb
        self.gb = [gb[0] * decay, gb[1] * decay, gb[2] * decay]

        # error-state transition F = I + A dt (first order; the position row keeps the ½ dt² terms).
        # Its attitude-dependent 3×3 blocks are written in one indexed assignment: −R dt (attitude ←
        # gyro bias, velocity ← accel bias), −[R δv]× (velocity ← attitude), and the position rows' ½ dt².
        m = -dt_s
        a0, a1, a2 = r00 * m, r01 * m, r02 * m
        a3, a4, a5 = r10 * m, r11 * m, r12 * m
        a6, a7, a8 = r20 * m, r21 * m, r22 * m
        hdd, hde, hdn = h * dd, h * de, h * dn
        # packed to bytes first: numpy converts a tuple of floats element by element, ~3x slower
        self._F_flat[_DYN_INDEX] = np.frombuffer(_PACK_DYN(
            a0, a1, a2, a3, a4, a5, a6, a7, a8,
            0.0, dd, -de, -dd, 0.0, dn, de, -dn, 0.0,
            a0, a1, a2, a3, a4, a5, a6, a7, a8,
            0.0, hdd, -hde, -hdd, 0.0, hdn, hde, -hdn, 0.0,
            a0 * h, a1 * h, a2 * h, a3 * h, a4 * h, a5 * h, a6 * h, a7 * h, a8 * h))
        self.kf.predict()

    def fuse(self, H: np.ndarray, innov: np.ndarray, r_var: np.ndarray) -> None:
        """One filterpy vector update with diagonal measurement noise, then inject the error estimate."""
        kf = self.kf
        kf.update(innov, R=np.diag(r_var), H=H)
        self.inject(kf.x.tolist())
        kf.x = np.zeros(N_STATES)

    def scalar_innovation_sd(self, h: tuple[tuple[int, float], ...],
                             r_var: float) -> tuple[np.ndarray, list[float], float]:
        """``(P hᵀ, the same as a list, sqrt(h P hᵀ + r))`` for a sparse measurement row ``h``
        ((state index, value), ...)."""
        hd = self._h
        for j, c in h:
            hd[j] = c
        pht = self.kf.P.dot(hd)
        for j, _ in h:
            hd[j] = 0.0                 # the scratch row stays all-zero between calls
        pl = pht.tolist()
        s = r_var
        for j, c in h:
            s += c * pl[j]
        return pht, pl, sqrt(s)

    def unit_row_variances(self, index: tuple[np.ndarray, np.ndarray, tuple[int, ...]],
                           r_var: list[float]) -> list[float]:
        """Diagonal of ``H P Hᵀ + R`` for an H whose entries are 0 or ±1, from :func:`unit_rows_index` (the
        same sum, term for term, as ``einsum("ij,jk,ik->i", H, P, H)``, without its 24×24 passes)."""
        flat_index, signs, ends = index
        e = (self.kf.P.take(flat_index) * signs).tolist()
        out = []
        k = 0
        for end, r in zip(ends, r_var):
            s = e[k]
            for m in range(k + 1, end):
                s += e[m]
            out.append(s + r)
            k = end
        return out

    def fuse_scalar(self, pht: np.ndarray, pht_list: list[float], innov_sd: float, innov: float) -> None:
        """Kalman update for one scalar reading, from :meth:`scalar_innovation_sd`'s output.

        filterpy's ``KalmanFilter.update`` is bypassed here, for speed only: for a scalar reading it
        builds a dense H, inverts a 1×1 S, forms four 24×24 products for the Joseph form and copies x, P
        and z — about 23 µs, some 20 % of the filter's cost at 100 compass and baro fusions per second.
        The optimal-gain form on the sparse row (K = P hᵀ / S, P −= K S Kᵀ as an in-place BLAS rank-1
        update; P is symmetric, so its C-ordered buffer is also the Fortran-ordered one) costs ~5 µs and
        equals filterpy's Joseph form to rounding (``tests/test_fusion_filterpy.py``).
        """
        s = innov_sd * innov_sd
        self.inject(pht_list, innov / s)
        dger(-1.0 / s, pht, pht, a=self.kf.P.T, overwrite_a=1)

    def symmetrize(self) -> None:
        P = self.kf.P
        self.kf.P = (P + P.T) * 0.5       # in place (P += P.T) would copy P.T first: slower, same bits

    def inject(self, dx: list[float], scale: float = 1.0) -> None:
        """Add an error-state correction ``scale · dx`` to the nominal state."""
        (d0, d1, d2, d3, d4, d5, d6, d7, d8, d9, d10, d11, d12, d13, d14, d15, d16, d17, d18,
         d19, d20, d21, d22, d23) = dx
        if scale != 1.0:
            k = scale
            d0, d1, d2, d3, d4, d5, d6 = d0 * k, d1 * k, d2 * k, d3 * k, d4 * k, d5 * k, d6 * k
            d7, d8, d9, d10, d11, d12 = d7 * k, d8 * k, d9 * k, d10 * k, d11 * k, d12 * k
            d13, d14, d15, d16, d17, d18 = d13 * k, d14 * k, d15 * k, d16 * k, d17 * k, d18 * k
            d19, d20, d21, d22, d23 = d19 * k, d20 * k, d21 * k, d22 * k, d23 * k
        self.q = rotvec_mul_quat(d0, d1, d2, self.q)
        vn, ve, vd = self.v
        pn, pe, pd = self.p
        gx, gy, gz = self.bg
        ax, ay, az = self.ba
        bn, be, bd = self.gb
        self.v = [vn + d3, ve + d4, vd + d5]
        self.p = [pn + d6, pe + d7, pd + d8]
        self.bg = [gx + d9, gy + d10, gz + d11]
        self.ba = [ax + d12, ay + d13, az + d14]
        self.bb += d15
        self.gb = [bn + d16, be + d17, bd + d18]
        g0 = self.g0
        self.g0 = [g0[0] + d19, g0[1] + d20, g0[2] + d21]
        w = self.wind
        self.wind = [w[0] + d22, w[1] + d23]

    def reset_state(self, i: int, coeffs: tuple[tuple[int, float], ...], r_var: float) -> None:
        """Covariance after state ``i`` is reset onto a measurement, so that its error becomes
        ``δx_i = Σ c_j δx_j − w`` with ``w`` of variance ``r_var`` (``coeffs`` never names ``i``): e.g. a
        position snapped to GPS, ``p = z − b_gps``, has ``δp = −δb_gps − w``. Keeps P consistent (PSD)."""
        P = self.kf.P
        row = np.zeros(N_STATES)
        var = r_var
        for j, c in coeffs:
            row += c * P[j]
            for k, d in coeffs:
                var += c * d * P[j, k]
        P[i, :] = row
        P[:, i] = row
        P[i, i] = var

    def finite(self, diagonal: list[float] | None = None) -> bool:
        """No NaN/inf in the state or the covariance diagonal (a NaN anywhere in P reaches the diagonal
        within a step), no negative variance. ``diagonal``: P's diagonal, if the caller has it."""
        d = self.kf.P.diagonal().tolist() if diagonal is None else diagonal
        return math.isfinite(sum(d) + sum(self.q) + sum(self.v) + sum(self.p)) and min(d) >= 0.0


def unit_rows_index(rows: tuple[tuple[tuple[int, float], ...], ...]
                    ) -> tuple[np.ndarray, np.ndarray, tuple[int, ...]]:
    """For :meth:`ErrorStateEkf.unit_row_variances`: each row of H as its (column, ±1) entries; returns the
    flat indices into P of every (j, k) pair of a row's columns, row-major, their sign products, and where
    each row ends."""
    flat, signs, ends = [], [], []
    for row in rows:
        flat += [j * N_STATES + k for j, _ in row for k, _ in row]
        signs += [c * d for _, c in row for _, d in row]
        ends.append(len(flat))
    return np.array(flat), np.array(signs), tuple(ends)


def dcm(x: float, y: float, z: float, w: float) -> list[list[float]]:
    """Rotation matrix (rows) of a unit quaternion, ``v_ned = R v_frd`` (as :func:`frames.quat_to_dcm`;
    ``2x·y`` has the same bits as ``2·(x·y)``: scaling by 2 is exact)."""
    x2, y2, z2, w2 = x + x, y + y, z + z, w + w
    xx, yy, zz = x2 * x, y2 * y, z2 * z
    xy, xz, yz = x2 * y, x2 * z, y2 * z
    wx, wy, wz = w2 * x, w2 * y, w2 * z
    return [[1.0 - (yy + zz), xy - wz, xz + wy],
            [xy + wz, 1.0 - (xx + zz), yz - wx],
            [xz - wy, yz + wx, 1.0 - (xx + yy)]]


def rotvec_quat(ax: float, ay: float, az: float) -> tuple[float, float, float, float]:
    """``exp(a)``: the unit quaternion (x, y, z, w) of a rotation vector ``a`` (rad); first order near 0."""
    ang = sqrt(ax * ax + ay * ay + az * az)
    if ang > 1e-9:
        s = sin(0.5 * ang) / ang
        return ax * s, ay * s, az * s, cos(0.5 * ang)
    return 0.5 * ax, 0.5 * ay, 0.5 * az, 1.0


def quat_product_unit(ax: float, ay: float, az: float, aw: float,
                      bx: float, by: float, bz: float, bw: float) -> list[float]:
    """``a ⊗ b`` (scalar last), normalised (hand-written on floats: it runs at the filter rate)."""
    nx = aw * bx + ax * bw + ay * bz - az * by
    ny = aw * by - ax * bz + ay * bw + az * bx
    nz = aw * bz + ax * by - ay * bx + az * bw
    nw = aw * bw - ax * bx - ay * by - az * bz
    n = 1.0 / sqrt(nx * nx + ny * ny + nz * nz + nw * nw)
    return [nx * n, ny * n, nz * n, nw * n]


def quat_mul_rotvec(qx: float, qy: float, qz: float, qw: float, ax: float, ay: float, az: float) -> list[float]:
    """``q ⊗ exp(a)`` for a body-frame rotation vector ``a`` (rad), normalised."""
    return quat_product_unit(qx, qy, qz, qw, *rotvec_quat(ax, ay, az))


def rotvec_mul_quat(ax: float, ay: float, az: float, q: list[float]) -> list[float]:
    """``exp(a) ⊗ q`` for a NED-frame rotation vector ``a`` (rad), normalised."""
    return quat_product_unit(*rotvec_quat(ax, ay, az), *q)
