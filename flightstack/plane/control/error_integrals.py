"""The plane attitude policy's memory: running integrals of the roll and pitch errors and of the lateral
specific force, the quantities the PID attitude loop integrates (:mod:`flightstack.plane.control.attitude`),
so that a feed-forward network can hold a trim without a steady error, as the PID's integrators do.

Like the PID's, they integrate only while flying (airspeed at least half ``SCALING_SPEED``) and stay within
:data:`ANGLE_INT_LIMIT_RAD_S` / :data:`FORCE_INT_LIMIT_MPS`; they restart at zero when the loop is reset
(arming, a policy load). Training (:mod:`flightstack.learning.plane_bc`) runs the same class over a log.
"""

from __future__ import annotations

from typing import NamedTuple

from flightstack.frames import quat_to_euler
from flightstack.plane.control.attitude import lateral_specific_force_mps2
from flightstack.plane.control.setpoints import PlaneAttitudeSetpoint
from flightstack.vehicle_state import VehicleState

ANGLE_INT_LIMIT_RAD_S = 0.5
FORCE_INT_LIMIT_MPS = 2.0


class PolicyInput(NamedTuple):
    """What the plane attitude policy's observation is built from, besides the state."""
    setpoint: PlaneAttitudeSetpoint
    roll_err_int_rad_s: float
    pitch_err_int_rad_s: float
    lateral_force_int_mps: float


def _limit(x: float, limit: float) -> float:
    return max(-limit, min(limit, x))


class ErrorIntegrals:
    def __init__(self, scaling_speed_mps: float):
        self.min_speed_mps = 0.5 * scaling_speed_mps
        self.roll = self.pitch = self.force = 0.0

    def reset(self) -> None:
        self.roll = self.pitch = self.force = 0.0

    def update(self, setpoint: PlaneAttitudeSetpoint, state: VehicleState, dt_s: float) -> PolicyInput:
        if state.airspeed_mps >= self.min_speed_mps:        # False for NaN: no airspeed, no integration
            roll, pitch, _ = quat_to_euler(state.quat)
            self.roll = _limit(self.roll + (setpoint.roll_rad - roll) * dt_s, ANGLE_INT_LIMIT_RAD_S)
            self.pitch = _limit(self.pitch + (setpoint.pitch_rad - pitch) * dt_s, ANGLE_INT_LIMIT_RAD_S)
            self.force = _limit(self.force + lateral_specific_force_mps2(state) * dt_s, FORCE_INT_LIMIT_MPS)
        return PolicyInput(setpoint, self.roll, self.pitch, self.force)
