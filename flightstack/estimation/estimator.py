"""The interface of a state estimator as the autopilot uses it."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from flightstack.sensor_sample import SensorSample
from flightstack.vehicle_state import VehicleState


class Estimator(Protocol):
    origin: tuple[float, float, float] | None   # geodetic (lat_deg, lon_deg, alt_m) of the NED origin
    converged: bool                             # ready for arming
    healthy: bool                               # False → estimator failsafe
    position_valid: bool                        # horizontal position usable for position control
    in_air: bool                                # written by the autopilot each cycle: armed and not landed
    yaw_resets: int                             # emergency yaw resets this flight (a new one: an event)
    position_reset_ned_m: tuple[float, float, float]   # sum of the position steps of every reset so far
    innovations: np.ndarray                     # the last innovations and test ratios (.innovations), NaN: none

    def update(self, sample: SensorSample) -> VehicleState:
        """Fuse one control cycle's sensor data; return the state estimate at ``sample.t_us``."""
