"""RTL: climb to the return altitude, fly home (or to the rally point the autopilot picks), hover for
RTL_LOIT_TIME, then land. With the altitude fence on, the return altitude stays FENCE_MARGIN below
FENCE_ALT_MAX (descending to it if higher), as ArduCopter."""

from __future__ import annotations

from enum import Enum

import numpy as np

from flightstack.copter.control.setpoints import PositionSetpoint
from flightstack.copter.navigation.land import LandTask
from flightstack.copter.navigation.line_trajectory import LineTrajectory
from flightstack.commander.geofence import TYPE_ALT_MAX
from flightstack.copter.navigation.task import TaskContext, heading_rad


class RtlPhase(Enum):
    CLIMB = "climb"
    RETURN = "return"
    LOITER = "loiter"
    LAND = "land"


class RtlTask:
    name = "rtl"

    def __init__(self) -> None:
        self.phase = RtlPhase.CLIMB
        self._line: LineTrajectory | None = None
        self._land = LandTask()
        self._loiter_until_us = 0
        self._yaw = 0.0
        self.target_ned_m = np.zeros(3)       # where it returns to and lands

    @property
    def done(self) -> bool:
        return self.phase is RtlPhase.LAND and self._land.done

    def activate(self, ctx: TaskContext) -> None:
        self._yaw = heading_rad(ctx.state)
        p = ctx.params
        here = ctx.state.pos_ned_m
        self.target_ned_m = (ctx.home_ned_m if ctx.return_point is None else ctx.return_point()).copy()
        return_down_m = min(here[2], ctx.home_ned_m[2] - p["RTL_ALT"])
        if p["FENCE_ENABLE"] and int(p["FENCE_TYPE"]) & TYPE_ALT_MAX:
            return_down_m = max(return_down_m, ctx.home_ned_m[2] - (p["FENCE_ALT_MAX"] - p["FENCE_MARGIN"]))
        self.phase = RtlPhase.CLIMB
        self._line = LineTrajectory(here, np.array([here[0], here[1], return_down_m]),
                                    p["PILOT_SPEED_UP"], p["WPNAV_ACCEL"])

    def update(self, ctx: TaskContext, dt_s: float) -> PositionSetpoint:
        p = ctx.params
        if self.phase is RtlPhase.LAND:
            return self._land.update(ctx, dt_s)
        if self.phase is RtlPhase.LOITER:
            if ctx.t_us >= self._loiter_until_us:
                self.phase = RtlPhase.LAND
                self._land.activate(ctx)
                return self._land.update(ctx, dt_s)
            return PositionSetpoint(self._line.goal.copy(), self._yaw)
        self._line.advance(dt_s)
        if self._line.finished:
            if self.phase is RtlPhase.CLIMB:
                above_home = np.array([self.target_ned_m[0], self.target_ned_m[1], self._line.goal[2]])
                self.phase = RtlPhase.RETURN
                self._line = LineTrajectory(self._line.goal, above_home, p["RTL_SPEED"], p["WPNAV_ACCEL"])
            else:
                self.phase = RtlPhase.LOITER
                self._loiter_until_us = ctx.t_us + int(p["RTL_LOIT_TIME"] * 1e6)
        pos, vel, acc = self._line.sample()
        return PositionSetpoint(pos, self._yaw, vel, acc)
