"""The stick-flown modes: STABILIZE (self-levelling, manual throttle), ALT_HOLD (height held, sticks
tilt), LOITER (position held, sticks command velocity). Without a pilot the sticks read centred, with
zero throttle in STABILIZE."""

from __future__ import annotations

import math

import numpy as np

from flightstack.copter.control.setpoints import AttitudeSetpoint, PositionSetpoint
from flightstack.frames import GRAVITY_MPS2, quat_from_euler, wrap_pi
from flightstack.copter.navigation.task import TaskContext, heading_rad
from flightstack.pilot_input import PilotInput

THROTTLE_DEADBAND = 0.1


def _sticks(ctx: TaskContext, manual_throttle: bool) -> PilotInput:
    if ctx.pilot is not None:
        return ctx.pilot
    return PilotInput(ctx.t_us, throttle=0.0 if manual_throttle else 0.5)


def climb_rate_mps(throttle: float, up_max_mps: float, down_max_mps: float) -> float:
    """Throttle stick → climb rate (positive up) with a centre deadband."""
    offset = throttle - 0.5
    if abs(offset) < THROTTLE_DEADBAND / 2:
        return 0.0
    span = 0.5 - THROTTLE_DEADBAND / 2
    frac = (abs(offset) - THROTTLE_DEADBAND / 2) / span
    return math.copysign(frac * (up_max_mps if offset > 0 else down_max_mps), offset)


class _YawStick:
    def __init__(self) -> None:
        self.yaw_rad = 0.0
        self.rate_radps = 0.0

    def reset(self, ctx: TaskContext) -> None:
        self.yaw_rad = heading_rad(ctx.state)

    def update(self, ctx: TaskContext, stick: float, dt_s: float) -> float:
        self.rate_radps = stick * math.radians(ctx.params["ATC_RATE_Y_MAX"])
        self.yaw_rad = wrap_pi(self.yaw_rad + self.rate_radps * dt_s)
        return self.yaw_rad


class StabilizeTask:
    name = "stabilize"
    done = False

    def __init__(self) -> None:
        self._yaw = _YawStick()

    def activate(self, ctx: TaskContext) -> None:
        self._yaw.reset(ctx)

    def update(self, ctx: TaskContext, dt_s: float) -> AttitudeSetpoint:
        sticks = _sticks(ctx, manual_throttle=True)
        angle_max = math.radians(ctx.params["ANGLE_MAX"])
        yaw = self._yaw.update(ctx, sticks.yaw, dt_s)
        if ctx.landed and sticks.throttle < 0.05:
            yaw = self._yaw.yaw_rad = heading_rad(ctx.state)
        quat = quat_from_euler(sticks.roll * angle_max, -sticks.pitch * angle_max, yaw)
        hover = ctx.hover_thrust
        t = sticks.throttle
        thrust = 2 * t * hover if t <= 0.5 else hover + (t - 0.5) * 2 * (1 - hover)
        return AttitudeSetpoint(quat, thrust, self._yaw.rate_radps)


class AltHoldTask:
    name = "alt_hold"
    done = False

    def __init__(self) -> None:
        self._yaw = _YawStick()
        self._down_m = 0.0

    def activate(self, ctx: TaskContext) -> None:
        self._yaw.reset(ctx)
        self._down_m = ctx.state.pos_ned_m[2]

    def shift(self, delta_ned_m: np.ndarray) -> None:
        """The estimate was reset by ``delta_ned_m``: the held height, taken from it, moves with it."""
        self._down_m += float(delta_ned_m[2])

    def _vertical(self, ctx: TaskContext, sticks: PilotInput, dt_s: float) -> tuple[float, float]:
        p = ctx.params
        climb = climb_rate_mps(sticks.throttle, p["PILOT_SPEED_UP"], p["PILOT_SPEED_DN"])
        if ctx.landed and climb <= 0:
            self._down_m = ctx.state.pos_ned_m[2]
        self._down_m -= climb * dt_s
        return self._down_m, -climb

    def update(self, ctx: TaskContext, dt_s: float) -> PositionSetpoint:
        sticks = _sticks(ctx, manual_throttle=False)
        down_m, vel_d = self._vertical(ctx, sticks, dt_s)
        yaw = self._yaw.update(ctx, sticks.yaw, dt_s)
        angle_max = math.radians(ctx.params["ANGLE_MAX"])
        # stick tilt as a horizontal acceleration in the heading frame
        a_fwd = GRAVITY_MPS2 * math.tan(sticks.pitch * angle_max)
        a_right = GRAVITY_MPS2 * math.tan(sticks.roll * angle_max)
        c, s = math.cos(yaw), math.sin(yaw)
        accel = np.array([c * a_fwd - s * a_right, s * a_fwd + c * a_right, 0.0])
        return PositionSetpoint(np.array([np.nan, np.nan, down_m]), yaw,
                                np.array([np.nan, np.nan, vel_d]), accel, self._yaw.rate_radps)


class LoiterTask(AltHoldTask):
    name = "loiter"

    def __init__(self) -> None:
        super().__init__()
        self._xy = np.zeros(2)

    def activate(self, ctx: TaskContext) -> None:
        super().activate(ctx)
        self._xy = ctx.state.pos_ned_m[:2].copy()

    def shift(self, delta_ned_m: np.ndarray) -> None:
        super().shift(delta_ned_m)
        self._xy += delta_ned_m[:2]

    def update(self, ctx: TaskContext, dt_s: float) -> PositionSetpoint:
        sticks = _sticks(ctx, manual_throttle=False)
        down_m, vel_d = self._vertical(ctx, sticks, dt_s)
        yaw = self._yaw.update(ctx, sticks.yaw, dt_s)
        speed = ctx.params["LOIT_SPEED"]
        v_fwd, v_right = sticks.pitch * speed, sticks.roll * speed
        c, s = math.cos(yaw), math.sin(yaw)
        vel_xy = np.array([c * v_fwd - s * v_right, s * v_fwd + c * v_right])
        if ctx.landed:
            self._xy = ctx.state.pos_ned_m[:2].copy()
        self._xy += vel_xy * dt_s
        return PositionSetpoint(np.array([self._xy[0], self._xy[1], down_m]), yaw,
                                np.array([vel_xy[0], vel_xy[1], vel_d]), yaw_rate_radps=self._yaw.rate_radps)
