"""AUTO for the fixed wing: the mission's NAV items flown as ArduPlane flies them.

Sequencing (DO items, jumps, MISSION_CURRENT) is :class:`flightstack.navigation.mission_runner.MissionRunner`'s.

* NAV_WAYPOINT: L1 along the line from the previous point, the height moving linearly from the previous
  point's to the waypoint's along the track; reached within WP_RADIUS or once past the waypoint's finish
  line (the perpendicular through it).
* NAV_TAKEOFF: a runway take-off or, with TKOFF_THR_MINACC > 0, a hand launch
  (:mod:`flightstack.plane.navigation.takeoff`) to the item's altitude.
* NAV_LOITER_UNLIM / _TIME / _TURNS / _TO_ALT: circle the item's location (param3 the radius, negative
  anticlockwise; 0 WP_LOITER_RAD; param2 for LOITER_TO_ALT) for ever / param1 s / param1 turns / until at
  the item's altitude, counted from reaching the circle.
* NAV_LAND: :mod:`flightstack.plane.navigation.landing` onto the item's location, approached from the
  previous point; the mission ends on the ground. A location off the runway the plane took off from is
  moved onto it, with a warning (a landing point beyond the runway is not obeyed). NAV_RETURN_TO_LAUNCH: circle home at the RTL height.
  NAV_DELAY: circle here for param1 s. DO_LAND_START marks where a landing sequence begins.
* DO_CHANGE_SPEED param1 0 (airspeed) or 1 (ground speed, flown as airspeed) sets the cruise airspeed.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from flightstack.navigation.mission import Cmd, MissionItem
from flightstack.navigation.mission_runner import MissionRunner
from flightstack.plane.control.setpoints import EnergySetpoint, PathSetpoint
from flightstack.plane.navigation.demand import PlaneDemand, PlaneTaskContext, distance_ne_m, loiter_demand
from flightstack.plane.navigation.landing import LandingPhase, LandingRun
from flightstack.plane.navigation.runway import Runway
from flightstack.plane.navigation.takeoff import TakeoffRun

LOITER_CAPTURE = 0.25          # on the circle within this fraction of its radius (at least 10 m)
LOITER_ALT_DONE_M = 3.0


def _ne(ned: np.ndarray) -> tuple[float, float]:
    return float(ned[0]), float(ned[1])


class _Waypoint:
    lands = False
    descending = False

    def __init__(self, start_ned_m: np.ndarray, goal_ned_m: np.ndarray, radius_m: float, airspeed_mps: float):
        self.goal = goal_ned_m
        self.start_ne_m, self.goal_ne_m = _ne(start_ned_m), _ne(goal_ned_m)
        self.start_h_m, self.goal_h_m = -float(start_ned_m[2]), -float(goal_ned_m[2])
        self.length_m = distance_ne_m(self.start_ne_m, self.goal_ne_m)
        self.radius_m = radius_m
        self.airspeed_mps = airspeed_mps
        self.path = PathSetpoint.straight(self.start_ne_m, self.goal_ne_m) if self.length_m > 1.0 else None
        self.arrived = False

    hold_point = property(lambda self: self.goal)

    def done(self, t_us: int) -> bool:
        return self.arrived

    def update(self, ctx: PlaneTaskContext, dt_s: float) -> PlaneDemand:
        pos = ctx.pos_ne_m
        if self.path is None:
            self.arrived = True
            return loiter_demand(ctx, self.goal_ne_m, self.goal_h_m)
        along = ((pos[0] - self.start_ne_m[0]) * (self.goal_ne_m[0] - self.start_ne_m[0])
                 + (pos[1] - self.start_ne_m[1]) * (self.goal_ne_m[1] - self.start_ne_m[1])) / self.length_m
        if distance_ne_m(pos, self.goal_ne_m) <= self.radius_m or along >= self.length_m:
            self.arrived = True
        frac = min(1.0, max(0.0, along / self.length_m))
        slope = (self.goal_h_m - self.start_h_m) / self.length_m
        height = self.start_h_m + frac * (self.goal_h_m - self.start_h_m)
        v = ctx.state.vel_ned_mps
        speed = ((self.goal_ne_m[0] - self.start_ne_m[0]) * v[0] + (self.goal_ne_m[1] - self.start_ne_m[1]) * v[1]) \
            / self.length_m
        rate = slope * float(speed) if 0.0 < frac < 1.0 else 0.0
        return PlaneDemand(path=self.path, energy=EnergySetpoint(height, self.airspeed_mps, height_rate_mps=rate))


class _Loiter:
    """Circle a point; done after ``seconds`` / ``turns`` from reaching the circle, or at the height
    (``to_height``), or never."""
    lands = False
    descending = False
    hold_point = None

    def __init__(self, center_ne_m: tuple[float, float], height_m: float, radius_m: float, airspeed_mps: float,
                 seconds: float = math.inf, turns: float = math.inf, to_height: bool = False):
        self.center_ne_m, self.height_m, self.radius_m = center_ne_m, height_m, radius_m
        self.airspeed_mps = airspeed_mps
        self.seconds, self.turns, self.to_height = seconds, turns, to_height
        self.arrived = False
        self._arrived_us = 0
        self._angle_rad = 0.0
        self._last_bearing: float | None = None
        self._finished = False

    def done(self, t_us: int) -> bool:
        return self._finished

    def update(self, ctx: PlaneTaskContext, dt_s: float) -> PlaneDemand:
        pos = ctx.pos_ne_m
        dist = distance_ne_m(pos, self.center_ne_m)
        if not self.arrived and abs(dist - abs(self.radius_m)) <= max(10.0, LOITER_CAPTURE * abs(self.radius_m)):
            self.arrived = True
            self._arrived_us = ctx.t_us
        if self.arrived:
            bearing = math.atan2(pos[1] - self.center_ne_m[1], pos[0] - self.center_ne_m[0])
            if self._last_bearing is not None:
                self._angle_rad += abs(math.remainder(bearing - self._last_bearing, 2 * math.pi))
            self._last_bearing = bearing
            if ((ctx.t_us - self._arrived_us) * 1e-6 >= self.seconds or self._angle_rad >= 2 * math.pi * self.turns
                    or (self.to_height and abs(ctx.height_m - self.height_m) <= LOITER_ALT_DONE_M)):
                self._finished = True
        return loiter_demand(ctx, self.center_ne_m, self.height_m, self.radius_m, self.airspeed_mps)


class _Takeoff:
    lands = False
    descending = False
    hold_point = None

    def __init__(self, ctx: PlaneTaskContext, height_m: float, inform: Callable[[str], None] | None = None):
        self.run = TakeoffRun(ctx, height_m - ctx.height_m, inform)

    @property
    def arrived(self) -> bool:
        return self.run.done

    def done(self, t_us: int) -> bool:
        return self.run.done

    def update(self, ctx: PlaneTaskContext, dt_s: float) -> PlaneDemand:
        return self.run.update(ctx, dt_s)


class _Landing:
    lands = True
    hold_point = None

    def __init__(self, run: LandingRun):
        self.run = run
        self._landed = False

    @property
    def descending(self) -> bool:
        return self.run.phase is not LandingPhase.APPROACH

    @property
    def arrived(self) -> bool:
        return self._landed

    def done(self, t_us: int) -> bool:
        return self._landed

    def update(self, ctx: PlaneTaskContext, dt_s: float) -> PlaneDemand:
        demand = self.run.update(ctx, dt_s)
        self._landed = self.run.phase is LandingPhase.ROLLOUT and ctx.landed
        return demand


class PlaneAutoTask(MissionRunner):
    def __init__(self, missions, origin, set_home, runway: Callable[[], Runway | None],
                 warn: Callable[[str], None], inform: Callable[[str], None] | None = None):
        """``runway()``: the runway of the take-off (None before one); ``warn(text)``, ``inform(text)``: a
        STATUSTEXT, a warning or a notice."""
        super().__init__(missions, origin, set_home)
        self._runway = runway
        self._warn, self._inform = warn, inform

    def _airspeed_mps(self, ctx: PlaneTaskContext) -> float:
        return self._speeds.get("horizontal", ctx.cruise_airspeed_mps)

    def _hold_here(self, ctx: PlaneTaskContext) -> Callable[[PlaneTaskContext, float], PlaneDemand]:
        center, height = ctx.pos_ne_m, ctx.height_m
        if ctx.landed:
            return lambda ctx, dt_s: PlaneDemand(ground=True, heading_rad=ctx.heading_rad)
        return lambda ctx, dt_s: loiter_demand(ctx, center, height)

    def _radius(self, ctx: PlaneTaskContext, value: float) -> float:
        return value if math.isfinite(value) and value != 0 else ctx.params["WP_LOITER_RAD"]

    def _nav_step(self, ctx: PlaneTaskContext, item: MissionItem, ref: np.ndarray):
        cmd, p = item.command, ctx.params
        speed = self._airspeed_mps(ctx)
        if cmd == Cmd.NAV_WAYPOINT:
            return _Waypoint(ref, self._target(ctx, item, ref), p["WP_RADIUS"], speed)
        if cmd == Cmd.NAV_TAKEOFF:
            here = ctx.state.pos_ned_m
            return _Takeoff(ctx, -float(self._target(ctx, item, here)[2]), self._inform)
        if cmd in (Cmd.NAV_LOITER_UNLIM, Cmd.NAV_LOITER_TIME, Cmd.NAV_LOITER_TURNS, Cmd.NAV_LOITER_TO_ALT):
            target = self._target(ctx, item, ref)
            radius = self._radius(ctx, item.param2 if cmd == Cmd.NAV_LOITER_TO_ALT else item.param3)
            kwargs = {Cmd.NAV_LOITER_TIME: {"seconds": item.param1}, Cmd.NAV_LOITER_TURNS: {"turns": item.param1},
                      Cmd.NAV_LOITER_TO_ALT: {"to_height": True}}.get(cmd, {})
            return _Loiter(_ne(target), -float(target[2]), radius, speed, **kwargs)
        if cmd == Cmd.NAV_DELAY:
            return _Loiter(ctx.pos_ne_m, ctx.height_m, p["WP_LOITER_RAD"], speed, seconds=item.param1)
        if cmd == Cmd.NAV_LAND:
            target = self._target(ctx, item, ctx.home_ned_m)     # no location: home
            runway = self._runway()
            if runway is not None:
                (target[0], target[1]), moved_m = runway.clamp(_ne(target))
                if moved_m > 0:
                    self._warn(f"Landing point {moved_m:.0f} m off the runway: moved onto it")
            return _Landing(LandingRun(_ne(ref), -float(ref[2]), _ne(target), -float(target[2])))
        alt_cm = p["ALT_HOLD_RTL"]                         # NAV_RETURN_TO_LAUNCH
        height = ctx.height_m if alt_cm < 0 else ctx.home_height_m + alt_cm * 0.01
        return _Loiter(_ne(ctx.home_ned_m), height, self._radius(ctx, p["RTL_RADIUS"]), speed)
