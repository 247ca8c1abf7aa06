"""Fixed-wing land detection: airborne once clear of the ground, landed once stopped on it.

On the ground until the height above home exceeds AIRBORNE_M; landed again once the ground speed stays
under LANDED_SPEED_MPS and the vertical speed under LANDED_VSPEED_MPS for LAND_DET_TIME, at most
NEAR_GROUND_M above home (a plane slowly circling high up is not landed).

Touchdown itself shows as a jolt: the wheels meeting the runway move the specific force away from 1 g by
several m/s² for a few hundredths of a second (2.4 g at a 0.5 m/s touchdown in the SITL; gusts in the
flare move it by under 2 m/s²). Sensed at the IMU's rate and held for JOLT_HOLD_S, so a 50 Hz landing
task sees it (as ArduPlane's impact detection holds the accelerometers' peak).
"""

from __future__ import annotations

import math

from flightstack.frames import GRAVITY_MPS2
from flightstack.vehicle_state import VehicleState

AIRBORNE_M = 3.0
NEAR_GROUND_M = 5.0
LANDED_SPEED_MPS = 3.0
LANDED_VSPEED_MPS = 0.5
JOLT_MPS2 = 4.0                # specific force this far from 1 g: a jolt
JOLT_HOLD_US = 100_000


class PlaneLandDetector:
    def __init__(self) -> None:
        self.landed = True
        self._still_s = 0.0
        self._jolt_us: int | None = None

    def sense(self, accel_frd_mps2, t_us: int) -> None:
        """Every IMU sample: note a jolt."""
        a0, a1, a2 = float(accel_frd_mps2[0]), float(accel_frd_mps2[1]), float(accel_frd_mps2[2])
        if abs(math.sqrt(a0 * a0 + a1 * a1 + a2 * a2) - GRAVITY_MPS2) > JOLT_MPS2:
            self._jolt_us = t_us

    def jolted(self, t_us: int) -> bool:
        """A jolt within the last JOLT_HOLD_US."""
        return self._jolt_us is not None and 0 <= t_us - self._jolt_us <= JOLT_HOLD_US

    def update(self, state: VehicleState, home_down_m: float, detect_time_s: float, dt_s: float) -> bool:
        height = home_down_m - float(state.pos_ned_m[2])
        v = state.vel_ned_mps
        if not self.landed:
            still = (math.hypot(v[0], v[1]) < LANDED_SPEED_MPS and abs(v[2]) < LANDED_VSPEED_MPS
                     and height < NEAR_GROUND_M)
            self._still_s = self._still_s + dt_s if still else 0.0
            if self._still_s >= detect_time_s:
                self.landed = True
        elif height > AIRBORNE_M:
            self.landed = False
            self._still_s = 0.0
        return self.landed

    def reset_on_ground(self) -> None:
        self.landed = True
        self._still_s = 0.0
