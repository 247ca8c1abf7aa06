"""Landed / airborne detection from the estimate and the thrust demand (no contact switch needed)."""

from __future__ import annotations

import math

from flightstack.vehicle_state import VehicleState

TAKEOFF_HEIGHT_M = 0.3
TAKEOFF_CLIMB_MPS = 0.3
LANDED_VZ_MPS = 0.2
LANDED_VXY_MPS = 0.5
LANDED_THRUST_FRAC = 0.8     # of hover thrust


class LandDetector:
    """Airborne once the vehicle has risen TAKEOFF_HEIGHT_M above where it was landed (or climbs
    faster than TAKEOFF_CLIMB_MPS); landed again once it is still and the thrust demand stays below
    LANDED_THRUST_FRAC of hover for ``land_time_s`` — the vehicle is resting on something. Without GPS
    aiding the horizontal velocity estimate drifts, so "still" is then vertical only (PX4's land detector
    also tests horizontal movement only with a valid horizontal estimate)."""

    def __init__(self) -> None:
        self.landed = True
        self._ground_down_m = 0.0
        self._still_s = 0.0

    def reset_on_ground(self, state: VehicleState) -> None:
        self.landed = True
        self._ground_down_m = state.pos_ned_m[2]
        self._still_s = 0.0

    def update(self, state: VehicleState, thrust: float, hover_thrust: float, armed: bool,
               land_time_s: float, dt_s: float, horizontal_valid: bool = True) -> bool:
        v = state.vel_ned_mps
        if not armed:
            self.reset_on_ground(state)
        elif self.landed:
            risen = self._ground_down_m - state.pos_ned_m[2]
            if risen > TAKEOFF_HEIGHT_M or (v[2] < -TAKEOFF_CLIMB_MPS and thrust > hover_thrust * 0.5):
                self.landed = False
                self._still_s = 0.0
            elif thrust < 0.3 * hover_thrust:
                self._ground_down_m = state.pos_ned_m[2]
        else:
            still = abs(v[2]) < LANDED_VZ_MPS and (not horizontal_valid or math.hypot(v[0], v[1]) < LANDED_VXY_MPS)
            if still and thrust < LANDED_THRUST_FRAC * hover_thrust:
                self._still_s += dt_s
                if self._still_s >= land_time_s:
                    self.reset_on_ground(state)
            else:
                self._still_s = 0.0
        return self.landed
