"""Setpoints passed down the fixed-wing cascade: path → roll (L1), height and airspeed → pitch and throttle
(TECS), attitude → surfaces.

Horizontal points are ``(north, east)`` in metres in the world NED frame (:mod:`flightstack.frames`);
heights are metres above the NED origin (``−down``). Surface commands follow the vehicle's servo
convention: +1 makes a positive body moment (roll right, nose up, nose right).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

NE = tuple[float, float]


@dataclass(frozen=True, slots=True)
class PathSetpoint:
    """A straight leg from ``prev_ne_m`` to ``next_ne_m``, or a loiter circle (``center_ne_m`` set) of
    ``radius_m`` flown clockwise seen from above (``direction`` +1) or anticlockwise (−1)."""
    prev_ne_m: NE | None = None
    next_ne_m: NE | None = None
    center_ne_m: NE | None = None
    radius_m: float = 0.0
    direction: int = 1

    def __post_init__(self) -> None:
        if self.center_ne_m is None:
            if self.prev_ne_m is None or self.next_ne_m is None:
                raise ValueError("a leg needs prev_ne_m and next_ne_m (or give center_ne_m for a loiter)")
        elif self.radius_m <= 0 or self.direction not in (1, -1):
            raise ValueError("a loiter needs radius_m > 0 and direction ±1")

    @classmethod
    def straight(cls, prev_ne_m: NE, next_ne_m: NE) -> "PathSetpoint":
        return cls(prev_ne_m=(float(prev_ne_m[0]), float(prev_ne_m[1])),
                   next_ne_m=(float(next_ne_m[0]), float(next_ne_m[1])))

    @classmethod
    def loiter(cls, center_ne_m: NE, radius_m: float, direction: int = 1) -> "PathSetpoint":
        return cls(center_ne_m=(float(center_ne_m[0]), float(center_ne_m[1])), radius_m=float(radius_m),
                   direction=direction)

    @property
    def is_loiter(self) -> bool:
        return self.center_ne_m is not None


@dataclass(frozen=True, slots=True)
class EnergySetpoint:
    """Height above the NED origin and true airspeed to hold. ``takeoff`` asks for the climb-out
    behaviour: full throttle, pitch holding the airspeed; ``landing`` lets the throttle shed energy down to
    TECS_SINK_MAX (a landing approach must lose speed and height at once); ``height_rate_mps`` is how fast
    ``height_m`` itself moves (+ up), fed forward; ``speed_weight`` (0..2) stands in for TECS_SPDWEIGHT
    (a landing approach moves it towards 0, height first, as ArduPlane's TECS_LAND_SPDWGT)."""
    height_m: float
    airspeed_mps: float
    takeoff: bool = False
    landing: bool = False
    height_rate_mps: float = 0.0
    speed_weight: float | None = None


@dataclass(frozen=True, slots=True)
class PlaneAttitudeSetpoint:
    """Roll and pitch to hold (Z-Y-X Euler angles), throttle 0..1 passed through, and a yaw rate
    (world z, rad/s) added to the turn-coordination rate."""
    roll_rad: float
    pitch_rad: float
    throttle: float
    yaw_rate_radps: float = 0.0


@dataclass(frozen=True, slots=True)
class SurfaceCommand:
    """Normalised surface deflections −1..1 (+ = positive body moment) and throttle 0..1."""
    aileron: float
    elevator: float
    rudder: float
    throttle: float


@dataclass(frozen=True, slots=True)
class LateralDemand:
    """What L1 guidance asks for, with the figures NAV_CONTROLLER_OUTPUT reports.

    ``crosstrack_m``: on a leg the signed distance from the line, + right of it; on a loiter the
    radial error, distance from the centre less the radius (+ outside);
    ``nav_bearing_rad``: bearing of the L1 reference direction; ``target_bearing_rad``: bearing to the
    next waypoint (to the circle's centre on a loiter); ``wp_distance_m``: distance to it."""
    roll_rad: float
    lateral_accel_mps2: float
    crosstrack_m: float
    nav_bearing_rad: float
    target_bearing_rad: float
    wp_distance_m: float


class PitchThrottle(NamedTuple):
    """TECS output: pitch demand (rad) and throttle 0..1."""
    pitch_rad: float
    throttle: float
