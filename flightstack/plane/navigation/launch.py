"""Hand-launch (throw) detection, in the sequence ArduPlane's automatic take-off uses when
TKOFF_THR_MINACC > 0.

1. The forward acceleration — the estimate's NED acceleration (the IMU's bias-corrected specific force,
   gravity removed) along the horizontal heading — reaching TKOFF_THR_MINACC (m/s²) starts a timer: the
   throw.
2. TKOFF_THR_DELAY (deciseconds) later the ground speed must be at least TKOFF_THR_MINSPD and the attitude
   sane (bank within ±BANK_MAX, pitch within PITCH_MIN … PITCH_MAX): then the motor may start.
3. If that has not happened CONFIRM_WINDOW_S after the delay, the throw is forgotten and the detector
   waits for another.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

BANK_MAX_RAD = math.radians(30.0)
PITCH_MIN_RAD, PITCH_MAX_RAD = math.radians(-30.0), math.radians(45.0)
CONFIRM_WINDOW_S = 2.5


class LaunchEvent(Enum):
    THROW = "throw"            # the acceleration passed the threshold: the timer runs
    LAUNCHED = "launched"      # the delay is over, speed and attitude are good: motor on
    EXPIRED = "expired"        # no good speed or attitude in time: waiting for a new throw


@dataclass(frozen=True, slots=True)
class LaunchThresholds:
    min_accel_mps2: float
    delay_s: float
    min_ground_speed_mps: float

    @classmethod
    def from_params(cls, params) -> "LaunchThresholds":
        return cls(params["TKOFF_THR_MINACC"], 0.1 * params["TKOFF_THR_DELAY"], params["TKOFF_THR_MINSPD"])


def forward_accel_mps2(accel_ned_mps2, heading_rad: float) -> float:
    """Horizontal acceleration along the heading (gravity excluded), m/s²."""
    return float(accel_ned_mps2[0]) * math.cos(heading_rad) + float(accel_ned_mps2[1]) * math.sin(heading_rad)


def attitude_ok(roll_rad: float, pitch_rad: float) -> bool:
    return abs(roll_rad) <= BANK_MAX_RAD and PITCH_MIN_RAD <= pitch_rad <= PITCH_MAX_RAD


class LaunchDetector:
    """Feed :meth:`update` every navigation cycle until :attr:`launched`."""

    def __init__(self, thresholds: LaunchThresholds):
        self.thresholds = thresholds
        self.launched = False
        self.throw_us: int | None = None
        self.peak_accel_mps2 = 0.0

    def update(self, t_us: int, accel_fwd_mps2: float, ground_speed_mps: float, roll_rad: float,
               pitch_rad: float) -> LaunchEvent | None:
        """What happened this cycle, if anything."""
        th = self.thresholds
        if self.launched:
            return None
        if self.throw_us is None:
            if accel_fwd_mps2 < th.min_accel_mps2:
                return None
            self.throw_us, self.peak_accel_mps2 = t_us, accel_fwd_mps2
            return LaunchEvent.THROW
        self.peak_accel_mps2 = max(self.peak_accel_mps2, accel_fwd_mps2)
        elapsed_s = (t_us - self.throw_us) * 1e-6
        if elapsed_s < th.delay_s:
            return None
        if ground_speed_mps >= th.min_ground_speed_mps and attitude_ok(roll_rad, pitch_rad):
            self.launched = True
            return LaunchEvent.LAUNCHED
        if elapsed_s > th.delay_s + CONFIRM_WINDOW_S:
            self.throw_us = None
            return LaunchEvent.EXPIRED
        return None
