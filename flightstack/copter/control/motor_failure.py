"""On-board detection of a motor that gives no thrust: the torque and thrust the commanded rotors should
make against what the gyros and the accelerometer show.

Each cycle the expected rotor thrusts are the commanded speed fractions through the motors' first-order
lag (spin-up and spin-down time constants) and ``T = T_max u²``; the measured body torque is
``I ω̇ + ω × I ω`` from the estimated body rate, the measured collective thrust ``−m f_z`` from the
specific force (``m`` from the hover thrust). All are low-passed alike. A rotor that gives nothing leaves a
roll/pitch torque residual of its own expected thrust times its arm, pointing away from it, and the same
thrust missing from the collective; the thrust deficit of rotor ``i`` is the torque residual projected
onto that rotor's torque direction. Both deficits over LOSS_FRACTION of what the rotor should give, held
LOSS_HOLD_S, make a failed motor. A weak motor (70 % thrust) stays under it; ground contact adds thrust
(the ground holds the vehicle up) and so never reads as a deficit.
"""

from __future__ import annotations

import math

import numpy as np

from flightstack.copter.control.mixer import QUAD_PLUS_LAYOUT
from flightstack.frames import GRAVITY_MPS2
from flightstack.params import ParamStore
from flightstack.vehicle_state import VehicleState

MOTOR_TAU_UP_S = 0.0125   # rotor speed lag, spinning up / down (the Hummingbird's motors, RotorS figures)
MOTOR_TAU_DOWN_S = 0.025
FILTER_HZ = 30.0          # low-pass of the expected and measured torques (differentiated gyro noise)
LOSS_FRACTION = 0.6       # deficit over this share of the rotor's expected thrust: failed
LOSS_HOLD_S = 0.01        # ... for this long
MIN_EXPECTED_N = 0.5      # rotors expected to give less are not judged


class MotorFailureDetector:
    """Feeds on the motor commands the autopilot sent and the estimated body rate and acceleration;
    :attr:`failed` is the failed rotor's index (mixer order, bit ``i`` of SIM_ENGINE_FAIL) once one is found,
    else None. Scalar Python on floats: it runs every cycle, and numpy's call overhead would dominate."""

    def __init__(self, params: ParamStore):
        self.params = params
        # per rotor: roll and pitch torque per newton over the arm length (FRD), (−y, x)
        self._torque_dir = tuple((-y, x) for x, y, _ in QUAD_PLUS_LAYOUT)
        self._dt_s = -1.0
        self.reset()

    def reset(self) -> None:
        self.failed: int | None = None
        self.deficit_frac = (0.0,) * 4             # the torque check's thrust deficit per rotor, last cycle
        self._speed = [0.0] * 4                    # modelled rotor speed fractions (after the motor lag)
        self._thrust_n = [0.0] * 4
        self._tau_expected = [0.0, 0.0]            # filtered roll/pitch torques, N m
        self._tau_measured = [0.0, 0.0]
        self._collective_deficit_n = 0.0           # filtered
        self._prev_rate: tuple[float, float, float] | None = None
        self._held_s = [0.0] * 4

    def update(self, motors: np.ndarray, state: VehicleState, hover_thrust_n: float, judging: bool,
               dt_s: float) -> int | None:
        """One control cycle: ``motors`` the speed fractions just sent, ``hover_thrust_n`` the collective
        that holds the vehicle up, ``judging`` False on the ground. Returns the newly failed rotor's index
        on the cycle it is found."""
        if dt_s <= 0.0:
            return None
        if dt_s != self._dt_s:
            self._dt_s = dt_s
            self._a_up = -math.expm1(-dt_s / MOTOR_TAU_UP_S)
            self._a_down = -math.expm1(-dt_s / MOTOR_TAU_DOWN_S)
            self._a_filter = -math.expm1(-dt_s * 2.0 * math.pi * FILTER_HZ)
        p = self.params
        arm_m, t_max = p["FRAME_ARM_M"], p["MOT_THST_MAX_N"]
        ixx, iyy, izz = p["FRAME_IXX"], p["FRAME_IYY"], p["FRAME_IZZ"]
        speed, thrust = self._speed, self._thrust_n
        for i, c in enumerate(motors.tolist()):
            w = speed[i]
            w += (c - w) * (self._a_up if c > w else self._a_down)
            speed[i] = w
            thrust[i] = t_max * w * w
        pr, qr, rr = state.rate_frd_radps.tolist()
        prev, self._prev_rate = self._prev_rate, (pr, qr, rr)
        if prev is None:
            return None
        a = self._a_filter
        # measured I ω̇ + ω × Iω against expected, roll and pitch
        tx = ixx * (pr - prev[0]) / dt_s + (izz - iyy) * qr * rr
        ty = iyy * (qr - prev[1]) / dt_s + (ixx - izz) * pr * rr
        ex = ey = 0.0
        for (gx, gy), t in zip(self._torque_dir, thrust):
            ex += gx * t
            ey += gy * t
        te, tm = self._tau_expected, self._tau_measured
        te[0] += (ex * arm_m - te[0]) * a
        te[1] += (ey * arm_m - te[1]) * a
        tm[0] += (tx - tm[0]) * a
        tm[1] += (ty - tm[1]) * a
        # collective: expected Σ T against −m f_z, f_z the body-z specific force (body z · (a − g), NED)
        qx, qy, qz, qw = state.quat.tolist()
        an, ae, ad = state.accel_ned_mps2.tolist()
        f_z = 2.0 * (qx * qz + qw * qy) * an + 2.0 * (qy * qz - qw * qx) * ae \
            + (1.0 - 2.0 * (qx * qx + qy * qy)) * (ad - GRAVITY_MPS2)
        collective = sum(thrust) + hover_thrust_n / GRAVITY_MPS2 * f_z
        self._collective_deficit_n += (collective - self._collective_deficit_n) * a
        # a rotor short by δ newtons leaves residual −δ g_i (g_i its torque per newton, |g_i| = arm)
        rx, ry = tm[0] - te[0], tm[1] - te[1]
        self.deficit_frac = frac = tuple(-(rx * gx + ry * gy) / arm_m / max(t, MIN_EXPECTED_N)
                                         for (gx, gy), t in zip(self._torque_dir, thrust))
        if self.failed is not None or not judging:
            self._held_s = [0.0] * 4
            return None
        held = self._held_s
        for i, t in enumerate(thrust):
            over = frac[i] > LOSS_FRACTION and t > MIN_EXPECTED_N and self._collective_deficit_n > LOSS_FRACTION * t
            held[i] = held[i] + dt_s if over else 0.0
            if held[i] >= LOSS_HOLD_S:
                self.failed = i
                return i
        return None
