"""The position spans' setpoint trim: a conditional integrator that moves the position setpoint a policy
is given by the integral of its error, so that a policy holding position with a steady offset (a vehicle
off the one it was trained on, a steady wind) settles on the setpoint — what a PID's integrator does
for its proportional term. A feed-forward policy trained on a randomised vehicle has no memory to learn
that trim from (the training task's estimator-error model swamps a centimetre's integral), so the
runtime keeps it, beside the span, as ArduCopter keeps its integrators beside its P terms.

Integration (``gain_per_s``, ``NN_POS_I``) runs only while the setpoint stands still (its feed-forward
below :data:`STILL_MPS`) and on the axes whose error is within :data:`ZONE_M`: the steady hold, not a
goto's, a take-off's or a throw's transient, which the policy flies on its own. The trim is bounded per
axis by ``limit_m`` (``NN_POS_IMAX``) and restarts at zero when the policy is engaged or reset. A NaN setpoint
axis is not trimmed.
"""

from __future__ import annotations

import numpy as np

from flightstack.copter.control.setpoints import PositionSetpoint
from flightstack.vehicle_state import VehicleState

ZONE_M = 0.25
STILL_MPS = 0.05


class PositionTrim:
    def __init__(self) -> None:
        self.trim_ned_m = np.zeros(3)

    def reset(self) -> None:
        self.trim_ned_m[:] = 0.0

    def update(self, sp: PositionSetpoint, state: VehicleState, gain_per_s: float, limit_m: float,
               dt_s: float) -> PositionSetpoint:
        """Integrate this call's error (where it may), then the setpoint moved by the trim."""
        err = sp.pos_ned_m - state.pos_ned_m
        if gain_per_s > 0.0 and float(np.abs(sp.vel_ff_ned_mps).max()) < STILL_MPS:
            near = np.abs(err) < ZONE_M                   # False on a NaN axis
            self.trim_ned_m += np.where(near, err, 0.0) * (gain_per_s * dt_s)
        np.clip(self.trim_ned_m, -limit_m, limit_m, out=self.trim_ned_m)
        if not self.trim_ned_m.any():
            return sp
        return PositionSetpoint(sp.pos_ned_m + self.trim_ned_m, sp.yaw_rad, sp.vel_ff_ned_mps,
                                sp.accel_ff_ned_mps2, sp.yaw_rate_radps)
