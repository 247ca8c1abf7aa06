"""GUIDED: fly to position targets, follow velocity or attitude targets, and take off on command."""

from __future__ import annotations

import numpy as np

from flightstack.copter.control.setpoints import AttitudeSetpoint, PositionSetpoint
from flightstack.copter.navigation.line_trajectory import LineTrajectory
from flightstack.copter.navigation.task import TaskContext, heading_rad, hold_here

NAN3 = np.full(3, np.nan)


class GuidedTask:
    """Holds one target at a time. Velocity and attitude targets expire after GUID_TIMEOUT s without a
    refresh (the vehicle then holds position), as ArduCopter's guided mode does."""

    name = "guided"

    def __init__(self) -> None:
        self._hold: PositionSetpoint | None = None
        self._line: LineTrajectory | None = None
        self._line_yaw = 0.0
        self._velocity: tuple[np.ndarray, float | None, float] | None = None
        self._attitude: tuple[AttitudeSetpoint, int] | None = None
        self._last_t_us = 0
        self._yaw_override: float | None = None

    @property
    def done(self) -> bool:
        return self._line is None or self._line.finished

    def activate(self, ctx: TaskContext) -> None:
        self._hold = hold_here(ctx.state)
        self._line = self._velocity = self._attitude = None
        self._yaw_override = None

    # --- targets -------------------------------------------------------------------------------
    def goto(self, ctx: TaskContext, target_ned_m: np.ndarray, speed_mps: float | None = None,
             yaw_rad: float | None = None) -> None:
        start = self._current_reference(ctx)
        p = ctx.params
        speed = speed_mps or p["WPNAV_SPEED"]
        if abs(target_ned_m[0] - start[0]) + abs(target_ned_m[1] - start[1]) < 1e-6:
            speed = p["PILOT_SPEED_UP"] if target_ned_m[2] < start[2] else p["PILOT_SPEED_DN"]
        # a new target mid-leg carries the carrot's speed along the new direction (no stop-and-go
        # when a client streams moving position targets)
        carried_mps = 0.0
        if self._line is not None:
            delta = target_ned_m - start
            dist = float(np.linalg.norm(delta))
            if dist > 1e-6:
                carried_mps = max(0.0, float(self._line.sample()[1] @ delta) / dist)
        self._line = LineTrajectory(start, target_ned_m, speed, p["WPNAV_ACCEL"], carried_mps)
        self._line_yaw = heading_rad(ctx.state) if yaw_rad is None else yaw_rad
        self._velocity = self._attitude = None

    def takeoff(self, ctx: TaskContext, height_m: float) -> None:
        target = ctx.state.pos_ned_m.copy()
        target[2] = ctx.state.pos_ned_m[2] - height_m
        p = ctx.params
        self._line = LineTrajectory(ctx.state.pos_ned_m, target, p["TKOFF_SPEED"], p["WPNAV_ACCEL"])
        self._line_yaw = heading_rad(ctx.state)
        self._velocity = self._attitude = None

    def set_velocity(self, t_us: int, vel_ned_mps: np.ndarray, yaw_rad: float | None = None,
                     yaw_rate_radps: float = 0.0) -> None:
        self._velocity = (np.array(vel_ned_mps, float), yaw_rad, yaw_rate_radps)
        self._last_t_us = t_us
        self._line = self._attitude = None

    def set_attitude(self, t_us: int, setpoint: AttitudeSetpoint) -> None:
        self._attitude = (setpoint, t_us)
        self._last_t_us = t_us
        self._line = self._velocity = None

    def set_yaw(self, yaw_rad: float) -> None:
        self._yaw_override = yaw_rad
        if self._hold is not None:
            self._hold.yaw_rad = yaw_rad
        self._line_yaw = yaw_rad

    def set_speed(self, speed_mps: float) -> None:
        if self._line is not None:
            self._line.speed_mps = speed_mps

    # --- cycle ---------------------------------------------------------------------------------
    def _current_reference(self, ctx: TaskContext) -> np.ndarray:
        if self._line is not None:
            return self._line.sample()[0]
        if self._hold is not None and self._velocity is None and self._attitude is None:
            return self._hold.pos_ned_m.copy()
        return ctx.state.pos_ned_m.copy()

    def update(self, ctx: TaskContext, dt_s: float) -> PositionSetpoint | AttitudeSetpoint:
        timeout_us = int(ctx.params["GUID_TIMEOUT"] * 1e6)
        if (self._velocity or self._attitude) and ctx.t_us - self._last_t_us > timeout_us:
            self._velocity = self._attitude = None
            self._hold = hold_here(ctx.state)
        if self._attitude is not None:
            return self._attitude[0]
        if self._velocity is not None:
            vel, yaw, yaw_rate = self._velocity
            return PositionSetpoint(NAN3.copy(), heading_rad(ctx.state) if yaw is None else yaw,
                                    vel.copy(), yaw_rate_radps=yaw_rate)
        if self._line is not None:
            self._line.advance(dt_s)
            pos, vel, acc = self._line.sample()
            if self._line.finished:
                self._hold = PositionSetpoint(pos, self._line_yaw)
            return PositionSetpoint(pos, self._line_yaw, vel, acc)
        if self._hold is None:
            self._hold = hold_here(ctx.state)
        return self._hold

    def shift(self, delta_ned_m: np.ndarray) -> None:
        """The estimate was reset by ``delta_ned_m``: the hold and the leg being flown move with it, so the
        vehicle does not fly the step (ArduCopter's position controller does the same on an EKF reset)."""
        if self._hold is not None:
            self._hold.pos_ned_m = self._hold.pos_ned_m + delta_ned_m
        if self._line is not None:
            self._line.start = self._line.start + delta_ned_m
            self._line.goal = self._line.goal + delta_ned_m

