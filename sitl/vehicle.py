"""The interface every simulated vehicle implements, and the ground truth it exposes.

A vehicle (MuJoCo quad, JSBSim plane, ...) owns its physics and advances in fixed steps of
``physics_dt_us``. The lockstep runner feeds it actuator commands and wind, reads its truth for the
sensor models, the logs and SIM_STATE, and never looks inside. Frames follow :mod:`flightstack.frames`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from flightstack.actuator_command import ActuatorCommand
from flightstack.frames import quat_identity


@dataclass(slots=True)
class TruthState:
    t_us: int = 0
    pos_ned_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    vel_ned_mps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    quat: np.ndarray = field(default_factory=quat_identity)          # FRD→NED, scalar-last
    rate_frd_radps: np.ndarray = field(default_factory=lambda: np.zeros(3))
    accel_ned_mps2: np.ndarray = field(default_factory=lambda: np.zeros(3))        # kinematic, no gravity
    specific_force_frd_mps2: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -9.80665]))
    airspeed_frd_mps: np.ndarray = field(default_factory=lambda: np.zeros(3))      # air-relative velocity
    on_ground: bool = True


class Vehicle(Protocol):
    """A simulated airframe stepped in lockstep."""

    name: str
    motor_count: int
    servo_count: int
    physics_dt_us: int

    def reset(self, rng: np.random.Generator) -> None:
        """Put the vehicle at rest on the ground at the home position."""

    def step(self, command: ActuatorCommand, wind_ned_mps: np.ndarray) -> None:
        """Advance the physics by exactly ``physics_dt_us``."""

    def truth(self) -> TruthState:
        """Ground truth after the last step."""

    def electrical_power_w(self) -> float:
        """Power drawn from the battery by the propulsion during the last step."""

    def set_supply_voltage(self, voltage_v: float) -> None:
        """Battery voltage now at the motors (limits their top speed)."""

    def set_thrust_scale(self, scale: tuple[float, ...]) -> None:
        """Fault injection: motor ``i`` gives ``scale[i]`` (0 … 1) of its thrust from the next step."""
