"""LAND: hold the horizontal position where the mode began and descend until the land detector fires.

Without a GPS-aided position (the estimator failsafe's LAND after a GPS loss) the horizontal position and
velocity estimates drift, and holding them would lean the vehicle after that drift all the way down:
the descent is then flown level (no horizontal acceleration asked; the vehicle drifts with the wind only),
as ArduCopter's LAND without GPS and PX4's Descend. Should the position come back, it is held from there.
"""

from __future__ import annotations

import math

import numpy as np

from flightstack.copter.control.setpoints import PositionSetpoint
from flightstack.copter.navigation.task import TaskContext, heading_rad


class LandTask:
    name = "land"

    def __init__(self) -> None:
        self._xy: np.ndarray | None = np.zeros(2)      # the position held; None: none (level descent)
        self._yaw = 0.0
        self._landed = False

    @property
    def done(self) -> bool:
        return self._landed

    def activate(self, ctx: TaskContext) -> None:
        self._xy = ctx.state.pos_ned_m[:2].copy() if ctx.position_valid else None
        self._yaw = heading_rad(ctx.state)
        self._landed = ctx.landed

    def shift(self, delta_ned_m: np.ndarray) -> None:
        """The estimate was reset by ``delta_ned_m``: the position held, taken from it, moves with it (a GPS
        glitch reset onto must not fly the vehicle back to where the estimate was)."""
        if self._xy is not None:
            self._xy += delta_ned_m[:2]

    def update(self, ctx: TaskContext, dt_s: float) -> PositionSetpoint:
        self._landed = ctx.landed
        p = ctx.params
        height_m = ctx.home_ned_m[2] - ctx.state.pos_ned_m[2]
        speed = p["LAND_SPEED_HIGH"] if height_m > p["LAND_ALT_LOW"] else p["LAND_SPEED"]
        if not ctx.position_valid:
            self._xy = None
            return PositionSetpoint(np.array([math.nan, math.nan, math.nan]), self._yaw,
                                    np.array([math.nan, math.nan, speed]))
        if self._xy is None:
            self._xy = ctx.state.pos_ned_m[:2].copy()
        return PositionSetpoint(np.array([self._xy[0], self._xy[1], np.nan]), self._yaw,
                                np.array([0.0, 0.0, speed]))
