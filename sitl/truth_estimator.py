"""``--state truth``: hands the simulator's ground truth to the autopilot in place of its estimate.

A debugging switch only — it lets a controller be tuned apart from estimation errors. It implements the
autopilot's :class:`~flightstack.estimation.estimator.Estimator` interface, so the autopilot cannot tell
the difference.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from flightstack.estimation.innovations import empty_innovations
from flightstack.sensor_sample import SensorSample
from flightstack.vehicle_state import VehicleState
from sitl.vehicle import TruthState


class TruthEstimator:
    converged = True
    healthy = True
    position_valid = True
    in_air = False
    yaw_resets = 0
    innovations = empty_innovations()     # nothing is fused
    position_reset_ned_m = (0.0, 0.0, 0.0)

    def __init__(self, truth: Callable[[], TruthState], home: tuple[float, float, float], airspeed: bool = False):
        """``airspeed``: hand over the true airspeed too (a vehicle with an airspeed sensor)."""
        self.truth = truth
        self.origin = home
        self.airspeed = airspeed

    def update(self, sample: SensorSample) -> VehicleState:
        t = self.truth()
        airspeed = float(np.linalg.norm(t.airspeed_frd_mps)) if self.airspeed else math.nan
        return VehicleState(sample.t_us, t.pos_ned_m.copy(), t.vel_ned_mps.copy(), t.quat.copy(),
                            t.rate_frd_radps.copy(), t.accel_ned_mps2.copy(), True, airspeed)
