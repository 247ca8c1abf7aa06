"""What a fixed-wing flight task asks of the cascade each navigation cycle, and what it reads.

Outermost first: a path for L1 guidance (or a bank angle), a height and airspeed for TECS (or a pitch and
throttle), or, in MANUAL, the sticks straight to the surfaces. ``ground`` marks a runway phase (take-off
roll, roll-out): wings level, the rudder and nose wheel hold ``heading_rad``. ``pitch_min_rad`` floors the pitch TECS asks for (a hand launch's climb-out); ``launch``
marks an armed wait for a throw, the motor off (not idle: no auto-disarm). Heights are metres above the
NED origin (−down), as in :mod:`flightstack.plane.control.setpoints`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from flightstack.frames import quat_to_euler
from flightstack.params import ParamStore
from flightstack.pilot_input import PilotInput
from flightstack.plane.control.setpoints import EnergySetpoint, PathSetpoint, SurfaceCommand
from flightstack.vehicle_state import VehicleState


@dataclass(slots=True)
class PlaneDemand:
    path: PathSetpoint | None = None
    roll_rad: float = 0.0                  # bank angle when there is no path
    energy: EnergySetpoint | None = None
    pitch_rad: float = 0.0                 # pitch and throttle when there is no energy setpoint
    throttle: float = 0.0
    manual: SurfaceCommand | None = None   # MANUAL: surfaces and throttle as the sticks say
    ground: bool = False
    heading_rad: float = 0.0
    pitch_min_rad: float = -math.inf
    launch: bool = False


@dataclass(slots=True)
class PlaneTaskContext:
    t_us: int
    state: VehicleState
    params: ParamStore
    home_ned_m: np.ndarray
    pilot: PilotInput | None
    landed: bool
    jolted: bool = False          # the land detector felt a jolt (touchdown) just now
    return_point: Callable[[], np.ndarray] | None = None   # where RTL goes (home or a rally point)

    @property
    def height_m(self) -> float:
        return -float(self.state.pos_ned_m[2])

    @property
    def home_height_m(self) -> float:
        return -float(self.home_ned_m[2])

    @property
    def pos_ne_m(self) -> tuple[float, float]:
        return float(self.state.pos_ned_m[0]), float(self.state.pos_ned_m[1])

    @property
    def heading_rad(self) -> float:
        return quat_to_euler(self.state.quat)[2]

    @property
    def cruise_airspeed_mps(self) -> float:
        return self.params["TRIM_ARSPD_CM"] * 0.01


def distance_ne_m(a: tuple[float, float] | np.ndarray, b: tuple[float, float] | np.ndarray) -> float:
    return math.hypot(float(b[0]) - float(a[0]), float(b[1]) - float(a[1]))


def loiter_demand(ctx: PlaneTaskContext, center_ne_m: tuple[float, float], height_m: float,
                  radius_m: float | None = None, airspeed_mps: float | None = None) -> PlaneDemand:
    """Circle ``center_ne_m`` at ``height_m``; radius WP_LOITER_RAD (negative: anticlockwise)."""
    r = ctx.params["WP_LOITER_RAD"] if radius_m is None else radius_m
    path = PathSetpoint.loiter(center_ne_m, abs(r), 1 if r >= 0 else -1)
    return PlaneDemand(path=path, energy=EnergySetpoint(height_m, airspeed_mps or ctx.cruise_airspeed_mps))
