"""Crash check (ArduCopter's FS_CRASH_CHECK): cut the motors of a copter lying tipped on something.

Armed and not landed, the attitude further than :data:`ANGLE_DEG` from its setpoint while the vehicle does
not accelerate (the estimate's kinematic acceleration under :data:`ACCEL_MPS2`) for :data:`HOLD_S`: it is
resting on the ground, a tree or a wall with its motors fighting to right it, which a land detector does not
see as landed (it waits for a level, low-thrust rest). A vehicle tumbling in the air accelerates at about
1 g and is left alone.
"""

from __future__ import annotations

import math

import numpy as np

ANGLE_DEG = 30.0          # ArduCopter's CRASH_CHECK_ANGLE_DEVIATION_DEG
ACCEL_MPS2 = 3.0          # CRASH_CHECK_ACCEL_MAX
HOLD_S = 2.0              # CRASH_CHECK_TRIGGER_SEC


def attitude_error_rad(q_sp_xyzw: np.ndarray, q_xyzw: np.ndarray) -> float:
    """Angle of the rotation between two attitudes (scalar-last unit quaternions), 0 … π."""
    dot = abs(float(np.dot(q_sp_xyzw, q_xyzw)))
    return 2.0 * math.acos(min(1.0, dot))


class CrashCheck:
    def __init__(self) -> None:
        self._since_s = 0.0
        self.error_deg = 0.0          # of the last update, for the event's text

    def reset(self) -> None:
        self._since_s = 0.0

    def update(self, q_sp_xyzw: np.ndarray, q_xyzw: np.ndarray, accel_ned_mps2: np.ndarray, dt_s: float) -> bool:
        """True once the crash conditions have held for :data:`HOLD_S` (then keeps returning True)."""
        self.error_deg = math.degrees(attitude_error_rad(q_sp_xyzw, q_xyzw))
        if self.error_deg > ANGLE_DEG and float(np.linalg.norm(accel_ned_mps2)) < ACCEL_MPS2:
            self._since_s += dt_s
        else:
            self._since_s = 0.0
        return self._since_s >= HOLD_S
