"""The interface of a flight task: what a mode flies, expressed as a setpoint for the cascade.

Each mode owns one task (PX4's FlightTasks idea). A task returns either a
:class:`~flightstack.copter.control.setpoints.PositionSetpoint` (entering the cascade at the position loop;
NaN axes fall through to velocity or acceleration feed-forward) or an
:class:`~flightstack.copter.control.setpoints.AttitudeSetpoint` (entering at the attitude loop). A task
that holds a target taken from the estimate also has ``shift(delta_ned_m)``, called when the estimator
resets its position by that step, so that the target stays where the vehicle physically is.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from flightstack.copter.control.setpoints import AttitudeSetpoint, PositionSetpoint
from flightstack.frames import quat_to_euler
from flightstack.params import ParamStore
from flightstack.pilot_input import PilotInput
from flightstack.vehicle_state import VehicleState


@dataclass(slots=True)
class TaskContext:
    t_us: int
    state: VehicleState
    params: ParamStore
    home_ned_m: np.ndarray
    pilot: PilotInput | None
    landed: bool
    hover_thrust: float
    return_point: Callable[[], np.ndarray] | None = None   # where RTL goes (home or a rally point)
    position_valid: bool = True     # the estimate's horizontal position and velocity are aided (GPS)


class FlightTask(Protocol):
    name: str

    def activate(self, ctx: TaskContext) -> None:
        """Called when the mode is entered: capture whatever the task starts from."""

    def update(self, ctx: TaskContext, dt_s: float) -> PositionSetpoint | AttitudeSetpoint:
        """Setpoint for this control cycle."""

    @property
    def done(self) -> bool:
        """True once the task has reached its end (landed, arrived, ...)."""


def heading_rad(state: VehicleState) -> float:
    return quat_to_euler(state.quat)[2]


def hold_here(state: VehicleState) -> PositionSetpoint:
    """Hold the current position and heading."""
    return PositionSetpoint(state.pos_ned_m.copy(), heading_rad(state))
