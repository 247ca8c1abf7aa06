"""Health report of the navigation filter: per-sensor fusion statistics, MAVLink estimator flags, status.

``InsStatus`` carries what EKF_STATUS_REPORT and SYS_STATUS need. As in ArduPilot and PX4, the
``*_variance`` fields of EKF_STATUS_REPORT are *innovation test ratios* (|innovation| divided by the gate
times the innovation's standard deviation: above 1 the reading was rejected); the estimate's own
standard deviations are reported separately (``*_sd_*``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntFlag

SENSORS = ("gps_pos", "gps_hgt", "gps_vel", "baro", "mag", "tas", "beta")


class EstimatorFlags(IntFlag):
    """MAVLink ``ESTIMATOR_STATUS_FLAGS`` (same bit values)."""
    ATTITUDE = 1
    VELOCITY_HORIZ = 2
    VELOCITY_VERT = 4
    POS_HORIZ_REL = 8
    POS_HORIZ_ABS = 16
    POS_VERT_ABS = 32
    POS_VERT_AGL = 64
    CONST_POS_MODE = 128
    PRED_POS_HORIZ_REL = 256
    PRED_POS_HORIZ_ABS = 512
    GPS_GLITCH = 1024
    ACCEL_ERROR = 2048


@dataclass(slots=True)
class FusionStats:
    """Running statistics of one measurement stream, in fusion-horizon time."""
    test_ratio: float = 0.0               # of the last reading tested
    accepted: int = 0
    rejected: int = 0
    last_fused_us: int | None = None
    rejecting_since_us: int | None = None  # first rejection of the current run of rejections

    def record(self, t_us: int, ratio: float) -> bool:
        """Count one gated reading; True if it passes (ratio ≤ 1)."""
        self.test_ratio = ratio
        if ratio <= 1.0:
            self.accepted += 1
            self.last_fused_us = t_us
            self.rejecting_since_us = None
            return True
        self.rejected += 1
        if self.rejecting_since_us is None:
            self.rejecting_since_us = t_us
        return False

    def rejected_for_us(self, t_us: int) -> int:
        """How long the stream has gone without a fusion while being rejected (0 if the last passed)."""
        if self.rejecting_since_us is None:
            return 0
        return t_us - (self.last_fused_us if self.last_fused_us is not None else self.rejecting_since_us)

    def since_fused_s(self, t_us: int) -> float:
        return float("inf") if self.last_fused_us is None else (t_us - self.last_fused_us) * 1e-6


@dataclass(slots=True)
class InsStatus:
    """Snapshot of the filter's health (``InertialNav.status()``)."""
    t_us: int
    aligned: bool
    converged: bool
    healthy: bool
    gps_lost: bool                  # GPS was in use and nothing was fused for EK_POS_TOUT
    pos_horiz_valid: bool           # horizontal position good enough for position control
    flags: int                      # EstimatorFlags bitmask
    velocity_variance: float        # EKF_STATUS_REPORT fields: innovation test ratios
    pos_horiz_variance: float
    pos_vert_variance: float
    compass_variance: float
    terrain_alt_variance: float
    airspeed_variance: float
    test_ratio: dict[str, float] = field(default_factory=dict)     # per sensor, last reading
    rejected: dict[str, int] = field(default_factory=dict)         # per sensor, since reset
    since_fused_s: dict[str, float] = field(default_factory=dict)  # per sensor (inf: never)
    vel_sd_mps: tuple[float, float, float] = (0.0, 0.0, 0.0)      # estimate 1σ, NED
    pos_sd_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tilt_sd_rad: float = 0.0
    yaw_sd_rad: float = 0.0
    gyro_bias_radps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    accel_bias_mps2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    baro_offset_m: float = 0.0      # barometric height minus height above the origin
    wind_ne_mps: tuple[float, float] | None = None   # estimated wind (None: no airspeed fused yet)


def estimator_flags(attitude: bool, vel_horiz: bool, vel_vert: bool, pos_horiz: bool, pos_vert: bool,
                    const_pos: bool, pred_pos_horiz: bool, gps_glitch: bool) -> int:
    """ESTIMATOR_STATUS_FLAGS from the filter's solution status (relative and absolute horizontal
    position coincide: the only horizontal position source is GPS)."""
    f = EstimatorFlags(0)
    if attitude:
        f |= EstimatorFlags.ATTITUDE
    if vel_horiz:
        f |= EstimatorFlags.VELOCITY_HORIZ
    if vel_vert:
        f |= EstimatorFlags.VELOCITY_VERT
    if pos_horiz:
        f |= EstimatorFlags.POS_HORIZ_REL | EstimatorFlags.POS_HORIZ_ABS
    if pos_vert:
        f |= EstimatorFlags.POS_VERT_ABS
    if const_pos:
        f |= EstimatorFlags.CONST_POS_MODE
    if pred_pos_horiz:
        f |= EstimatorFlags.PRED_POS_HORIZ_REL | EstimatorFlags.PRED_POS_HORIZ_ABS
    if gps_glitch:
        f |= EstimatorFlags.GPS_GLITCH
    return int(f)
