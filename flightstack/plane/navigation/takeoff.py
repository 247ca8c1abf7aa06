"""Automatic take-off (ArduPlane's TAKEOFF mode and NAV_TAKEOFF), from a runway or, with
TKOFF_THR_MINACC > 0, from a throw; done at the take-off height.

Runway (TKOFF_THR_MINACC 0): roll along the heading held at the start at full throttle (TKOFF_THR_MAX),
elevator neutral, wings level, the rudder and nose wheel hold the runway heading; above TKOFF_ROTATE_SPD
climb out along the runway's centre line at full throttle with TECS holding the airspeed.

Hand launch (TKOFF_THR_MINACC > 0): armed, the motor stays off, wings level and the pitch at
TKOFF_LVL_PITCH, until :class:`~flightstack.plane.navigation.launch.LaunchDetector` sees the throw on the
estimate's acceleration and TKOFF_THR_DELAY has passed. Then full throttle, wings level and the pitch at
least TKOFF_LVL_PITCH (TECS may ask for more) up to TKOFF_LVL_ALT above the start; above it the climb-out
as from a runway, along the launch heading.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from enum import Enum

from flightstack.frames import quat_to_euler
from flightstack.plane.control.setpoints import EnergySetpoint, PathSetpoint
from flightstack.plane.navigation.demand import PlaneDemand, PlaneTaskContext, loiter_demand
from flightstack.plane.navigation.launch import (LaunchDetector, LaunchEvent, LaunchThresholds,
                                                 forward_accel_mps2)

CLIMB_LINE_M = 2000.0          # the climb-out tracks the runway line this far ahead
TAKEOFF_DONE_M = 2.0           # done within this of the take-off height


class TakeoffPhase(Enum):
    LAUNCH = "launch"          # armed, motor off, waiting for the throw (hand launch)
    ROLL = "roll"
    CLIMB = "climb"
    DONE = "done"


class TakeoffRun:
    """One take-off from where it is created to ``height_m`` above the start; ``inform(text)`` sends a
    STATUSTEXT (the launch's)."""

    def __init__(self, ctx: PlaneTaskContext, height_above_start_m: float,
                 inform: Callable[[str], None] | None = None):
        self.start_ne_m = ctx.pos_ne_m
        self.start_height_m = ctx.height_m
        self.heading_rad = ctx.heading_rad
        self.target_height_m = ctx.height_m + height_above_start_m
        n, e = self.start_ne_m
        self.line = PathSetpoint.straight(self.start_ne_m, (n + CLIMB_LINE_M * math.cos(self.heading_rad),
                                                            e + CLIMB_LINE_M * math.sin(self.heading_rad)))
        self.phase = TakeoffPhase.ROLL if ctx.landed else TakeoffPhase.CLIMB
        self.launch: LaunchDetector | None = None
        if ctx.landed and ctx.params["TKOFF_THR_MINACC"] > 0:
            self.phase = TakeoffPhase.LAUNCH
            self.launch = LaunchDetector(LaunchThresholds.from_params(ctx.params))
        self._inform = inform or (lambda text: None)
        if ctx.height_m >= self.target_height_m - TAKEOFF_DONE_M:
            self.phase = TakeoffPhase.DONE

    @property
    def done(self) -> bool:
        return self.phase is TakeoffPhase.DONE

    def update(self, ctx: PlaneTaskContext, dt_s: float) -> PlaneDemand:
        p = ctx.params
        airspeed = ctx.state.airspeed_mps
        speed = airspeed if math.isfinite(airspeed) else math.hypot(*ctx.state.vel_ned_mps[:2])
        if self.phase is TakeoffPhase.LAUNCH:
            self._detect_launch(ctx)
        if self.phase is TakeoffPhase.ROLL and speed >= p["TKOFF_ROTATE_SPD"]:
            self.phase = TakeoffPhase.CLIMB
        if self.phase is TakeoffPhase.CLIMB and ctx.height_m >= self.target_height_m - TAKEOFF_DONE_M:
            self.phase = TakeoffPhase.DONE
        level_pitch_rad = math.radians(p["TKOFF_LVL_PITCH"])
        if self.phase is TakeoffPhase.LAUNCH:
            return PlaneDemand(pitch_rad=level_pitch_rad, throttle=0.0, launch=True)
        if self.phase is TakeoffPhase.ROLL:
            return PlaneDemand(pitch_rad=0.0, throttle=p["TKOFF_THR_MAX"] * 0.01, ground=True,
                               heading_rad=self.heading_rad)
        climb_speed = max(p["TKOFF_ROTATE_SPD"] + 2.0, p["AIRSPEED_MIN"])
        energy = EnergySetpoint(self.target_height_m, climb_speed, takeoff=True)
        if self.launch is not None and ctx.height_m < self.start_height_m + p["TKOFF_LVL_ALT"]:
            return PlaneDemand(roll_rad=0.0, energy=energy, pitch_min_rad=level_pitch_rad)
        return PlaneDemand(path=self.line, energy=energy)

    def _detect_launch(self, ctx: PlaneTaskContext) -> None:
        state = ctx.state
        roll, pitch, _ = quat_to_euler(state.quat)
        ground_speed = math.hypot(float(state.vel_ned_mps[0]), float(state.vel_ned_mps[1]))
        accel = forward_accel_mps2(state.accel_ned_mps2, self.heading_rad)
        event = self.launch.update(ctx.t_us, accel, ground_speed, roll, pitch)
        if event is LaunchEvent.THROW:
            self._inform(f"Launch detected: {accel:.1f} m/s² forward")
        elif event is LaunchEvent.EXPIRED:
            self._inform("Launch not confirmed (speed or attitude): waiting for a throw")
        elif event is LaunchEvent.LAUNCHED:
            self._inform(f"Launched: motor on at {ground_speed:.1f} m/s ground speed")
            self.phase = TakeoffPhase.CLIMB


class TakeoffTask:
    """TAKEOFF mode: a take-off to TKOFF_ALT above the start, then circle where it ended."""
    name = "takeoff"

    def __init__(self, inform: Callable[[str], None] | None = None) -> None:
        self._inform = inform
        self.run: TakeoffRun | None = None
        self._loiter_ne_m = (0.0, 0.0)

    @property
    def done(self) -> bool:
        return self.run is not None and self.run.done

    def activate(self, ctx: PlaneTaskContext) -> None:
        self.run = TakeoffRun(ctx, ctx.params["TKOFF_ALT"], self._inform)

    def update(self, ctx: PlaneTaskContext, dt_s: float) -> PlaneDemand:
        run = self.run
        if not run.done:
            demand = run.update(ctx, dt_s)
            self._loiter_ne_m = ctx.pos_ne_m
            if not run.done:
                return demand
        return loiter_demand(ctx, self._loiter_ne_m, run.target_height_m)
