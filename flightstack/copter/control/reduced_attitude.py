"""Flight on the two rotors of one arm after a rotor of the other arm has failed (Mueller & D'Andrea,
"Stability and control of a quadrocopter despite the complete loss of one, two, or three propellers",
ICRA 2014): the failed rotor's opposite is switched off too, the vehicle spins freely in yaw (the two
remaining rotors turn the same way; the rotors' drag bounds the spin), and only the thrust axis is
controlled — the reduced attitude — with the remaining pair's differential thrust, one torque axis.

The spin couples the two tilt axes (``(I_zz − I_xx) r`` and the rotation of the body frame), which makes the
one-input system controllable. Linearised about the spinning hover, with ``n`` the desired thrust direction
in body axes (``(0, 0, −1)`` when met) and ``τ_act`` the lagging differential torque:

    ṗ = −a q + e_x τ_act / I_xx,   q̇ = a p + e_y τ_act / I_yy,   a = (I_zz − I_xx) r / I_xx
    ṅx = q + r ny,   ṅy = −p − r nx,   τ̇_act = (τ − τ_act) / τ_motor

An LQR gain is computed for the measured spin rate (cached per 0.5 rad/s).
"""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np
from scipy.linalg import solve_continuous_are

from flightstack.copter.control.mixer import QUAD_PLUS_LAYOUT
from flightstack.frames import quat_to_dcm
from flightstack.params import ParamStore

MIN_SPIN_RADPS = 2.0        # the gain of a slower spin is that of this one (no spin: one tilt axis is lost)
SPIN_STEP_RADPS = 0.5       # gain cache resolution
MAX_TILT_RAD = math.radians(15.0)   # the desired thrust axis is kept within this of vertical
MOTOR_TAU_S = 0.02          # the motors' speed lag, spin-up and spin-down averaged
Q_RATE, Q_AXIS, Q_TORQUE, R_TORQUE = 1.0, 2000.0, 0.0, 1.0 / 0.3 ** 2


class ReducedAttitude:
    """Rotor speed fractions for the pair left when rotor ``failed`` (mixer order) and its opposite are off."""

    def __init__(self, params: ParamStore, failed: int):
        self.params = params
        self.pair = ((failed + 1) % 4, (failed + 3) % 4)
        x, y, _ = QUAD_PLUS_LAYOUT[self.pair[0]]
        # differential thrust Δ = T_pair0 − T_pair1 gives torque arm·Δ about axis e (FRD body)
        self.axis = np.array([-y, x])
        self.tau_act_nm = 0.0

    def update(self, thrust_dir_ned: np.ndarray, thrust_n: float, quat: np.ndarray,
               rate_frd_radps: np.ndarray, dt_s: float) -> np.ndarray:
        p = self.params
        arm_m, t_max = p["FRAME_ARM_M"], p["MOT_THST_MAX_N"]
        d = _limit_tilt(np.asarray(thrust_dir_ned, float), MAX_TILT_RAD)
        n = quat_to_dcm(quat).T @ d                    # desired thrust direction in body axes
        r = float(rate_frd_radps[2])
        spin = math.copysign(max(abs(r), MIN_SPIN_RADPS), r if r else 1.0)
        k = _gain(round(spin / SPIN_STEP_RADPS) * SPIN_STEP_RADPS, p["FRAME_IXX"], p["FRAME_IYY"],
                  p["FRAME_IZZ"], float(self.axis[0]), float(self.axis[1]))
        x = np.array([rate_frd_radps[0], rate_frd_radps[1], n[0], n[1], self.tau_act_nm])
        tau_nm = float(-k @ x)
        # both rotors within 0 … T_max: the collective is kept, the differential clipped to what is left
        half = min(max(thrust_n, 0.0), 2.0 * t_max) / 2.0
        delta_max = 2.0 * min(half, t_max - half)
        delta = min(max(tau_nm / arm_m, -delta_max), delta_max)
        self.tau_act_nm += (delta * arm_m - self.tau_act_nm) * (-math.expm1(-dt_s / MOTOR_TAU_S))
        out = np.zeros(4)
        out[self.pair[0]] = math.sqrt((half + delta / 2.0) / t_max)
        out[self.pair[1]] = math.sqrt(max(half - delta / 2.0, 0.0) / t_max)
        return out


def _limit_tilt(d: np.ndarray, max_rad: float) -> np.ndarray:
    """Unit thrust direction (NED, pointing up: z < 0) within ``max_rad`` of vertical."""
    norm = float(np.linalg.norm(d))
    if not math.isfinite(norm) or norm < 1e-6:
        return np.array([0.0, 0.0, -1.0])
    d = d / norm
    horizontal = math.hypot(d[0], d[1])
    tilt = math.atan2(horizontal, -d[2])
    if tilt <= max_rad:
        return d
    s = math.sin(max_rad) / horizontal
    return np.array([d[0] * s, d[1] * s, -math.cos(max_rad)])


@lru_cache(maxsize=512)
def _gain(spin_radps: float, ixx: float, iyy: float, izz: float, ex: float, ey: float) -> np.ndarray:
    """LQR gain on (p, q, nx, ny, τ_act) for the differential torque about body axis (ex, ey)."""
    r = spin_radps
    a = np.array([[0.0, -(izz - ixx) * r / ixx, 0.0, 0.0, ex / ixx],
                  [(izz - iyy) * r / iyy, 0.0, 0.0, 0.0, ey / iyy],
                  [0.0, 1.0, 0.0, r, 0.0],
                  [-1.0, 0.0, -r, 0.0, 0.0],
                  [0.0, 0.0, 0.0, 0.0, -1.0 / MOTOR_TAU_S]])
    b = np.array([[0.0], [0.0], [0.0], [0.0], [1.0 / MOTOR_TAU_S]])
    q = np.diag([Q_RATE, Q_RATE, Q_AXIS, Q_AXIS, Q_TORQUE])
    p = solve_continuous_are(a, b, q, np.array([[R_TORQUE]]))
    return (b.T @ p / R_TORQUE).ravel()
