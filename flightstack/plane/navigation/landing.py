"""Automatic landing (NAV_LAND): approach along the leg, glide slope, flare, roll-out.

* Approach: L1 along the line from the previous point to the landing point, TECS at TECS_LAND_ARSPD on the
  glide slope (its sink rate fed forward): the height falls linearly with the distance left, from where the
  leg began to LAND_FLARE_ALT above the landing point at the flare's aim point, one flare length
  (LAND_FLARE_ALT / TECS_LAND_SINK seconds at the ground speed along the leg) short of it.
* Flare from the aim point, or below LAND_FLARE_ALT above the landing point, still on the line: the sink
  rate demanded is the one that puts the wheels on the landing point (height left × ground speed /
  distance left: TECS_LAND_SINK when on the glide path), at least FLARE_SINK_MIN_MPS and at most
  LAND_SINK_MAX plus FLARE_SINK_PER_M per metre of height (so a flare begun high by a gust still comes down on the point, and slows as it nears it); the
  pitch holds it (PI on the sink
  rate error, from the pitch at flare entry) and the throttle holds TECS_LAND_ARSPD (P from
  TRIM_THROTTLE). Aiming at the point rather than flying a fixed sink rate keeps gusts and a high or low
  approach from moving the touchdown by tens of metres; pitch acts on the sink at once, where TECS's
  energy loops lag a height ramp by seconds.
* Roll-out from touchdown (below HELD_BELOW_M: the land detector's jolt of the wheels meeting the runway,
  or no sink for HELD_UP_S although a firm descent is asked for; or landed):
  wings level, the rudder and nose wheel hold the leg's bearing, throttle off
  (the wheel brakes are on); done once the vehicle is landed.
"""

from __future__ import annotations

import math
from enum import Enum

import numpy as np

from flightstack.frames import quat_to_euler
from flightstack.plane.control.setpoints import EnergySetpoint, PathSetpoint
from flightstack.plane.navigation.demand import PlaneDemand, PlaneTaskContext

FLARE_PITCH_P = 0.12           # rad of pitch per m/s of sink-rate error
FLARE_PITCH_I = 0.15           # rad per m/s·s
FLARE_PITCH_MAX_RAD = math.radians(12.0)
FLARE_THROTTLE_P = 0.1         # throttle per m/s of airspeed below TECS_LAND_ARSPD ...
FLARE_THROTTLE_SINK_P = 0.3    # ... and per m/s of sink faster than asked (a downdraft in the flare)
FLARE_SINK_PER_M = 0.4         # 1/s: the flare's sink-rate limit grows by this per metre above the point
FLARE_SINK_MIN_MPS = 0.1       # a flare short of the point (a downdraft) may all but level off and float
STOPPED_SINK_MPS = 0.15        # touchdown: sinking slower than this while at least HELD_SINK_MPS is asked,
HELD_SINK_MPS = 0.3            # for HELD_UP_S, below HELD_BELOW_M estimated height (the filter's height can
HELD_UP_S = 1.5                # be a few decimetres off: the wheels may be down at an estimated 0.5 m)
HELD_BELOW_M = 1.0
MIN_LEG_M = 1.0


class LandingPhase(Enum):
    APPROACH = "approach"
    FLARE = "flare"
    ROLLOUT = "rollout"


class LandingRun:
    """One landing on ``land_ne_m`` at ``land_height_m``, approached from ``start_ne_m`` at ``start_height_m``."""

    def __init__(self, start_ne_m: tuple[float, float], start_height_m: float, land_ne_m: tuple[float, float],
                 land_height_m: float):
        self.land_ne_m = land_ne_m
        self.land_height_m = land_height_m
        d = np.subtract(land_ne_m, start_ne_m)
        length = float(np.hypot(*d))
        if length < MIN_LEG_M:             # no leg: approach on the current heading is not known; land north
            d, length = np.array([1.0, 0.0]), 1.0
            start_ne_m = (land_ne_m[0] - 1.0, land_ne_m[1])
        self.bearing_rad = math.atan2(d[1], d[0])
        self.length_m = length
        self.start_height_m = start_height_m
        self.line = PathSetpoint.straight(start_ne_m, land_ne_m)
        self.phase = LandingPhase.APPROACH
        self._flare_pitch_rad = 0.0
        self._pitch_i_rad = 0.0
        self._held_s = 0.0

    def distance_left_m(self, pos_ne_m: tuple[float, float]) -> float:
        """Along-track distance to the landing point (negative past it)."""
        rel = np.subtract(self.land_ne_m, pos_ne_m)
        return float(rel[0] * math.cos(self.bearing_rad) + rel[1] * math.sin(self.bearing_rad))

    def update(self, ctx: PlaneTaskContext, dt_s: float) -> PlaneDemand:
        p = ctx.params
        above_m = ctx.height_m - self.land_height_m
        v = ctx.state.vel_ned_mps
        speed = max(float(v[0] * math.cos(self.bearing_rad) + v[1] * math.sin(self.bearing_rad)), 1.0)
        left_m = self.distance_left_m(ctx.pos_ne_m)
        flare_m = speed * p["LAND_FLARE_ALT"] / max(p["TECS_LAND_SINK"], 0.1)
        if self.phase is LandingPhase.APPROACH and (above_m < p["LAND_FLARE_ALT"] or (
                left_m < flare_m and above_m < 2.0 * p["LAND_FLARE_ALT"])):
            self.phase = LandingPhase.FLARE
            self._flare_pitch_rad = quat_to_euler(ctx.state.quat)[1]
        if self.phase is LandingPhase.FLARE:
            sink = self._flare_sink_mps(p, above_m, left_m, speed)
            # no longer sinking although a firm descent is asked for: the wheels are on the runway. The
            # estimated height cannot tell (it may be half a metre off), and leaving the flare early,
            # still flying, balloons the aircraft and floats it far down the runway.
            held = float(v[2]) < STOPPED_SINK_MPS and above_m < HELD_BELOW_M and sink >= HELD_SINK_MPS
            self._held_s = self._held_s + dt_s if held else 0.0
            if ctx.landed or self._held_s >= HELD_UP_S or (ctx.jolted and above_m < HELD_BELOW_M):
                self.phase = LandingPhase.ROLLOUT
            else:
                err = float(v[2]) - sink                                              # + sinking too fast
                self._pitch_i_rad = min(max(self._pitch_i_rad + FLARE_PITCH_I * err * dt_s, -0.2), 0.2)
                pitch = self._flare_pitch_rad + FLARE_PITCH_P * err + self._pitch_i_rad
                airspeed = ctx.state.airspeed_mps if math.isfinite(ctx.state.airspeed_mps) else speed
                throttle = (p["TRIM_THROTTLE"] * 0.01 + FLARE_THROTTLE_P * (p["TECS_LAND_ARSPD"] - airspeed)
                            + FLARE_THROTTLE_SINK_P * err)
                return PlaneDemand(path=self.line, pitch_rad=min(pitch, FLARE_PITCH_MAX_RAD),
                                   throttle=min(max(throttle, 0.0), 1.0))
        if self.phase is LandingPhase.APPROACH:
            # the glide path ends LAND_FLARE_ALT above the landing point, one flare length short of it
            aim_m = self.land_height_m + p["LAND_FLARE_ALT"]
            glide_m = max(self.length_m - flare_m, MIN_LEG_M)
            slope = max(0.0, self.start_height_m - aim_m) / glide_m
            left = max(0.0, left_m - flare_m)
            height = min(self.start_height_m, aim_m + slope * left)
            sinking = 0.0 < left and height < self.start_height_m
            weight = p["TECS_LAND_SPDWGT"]
            if weight < 0:                  # from TECS_SPDWEIGHT where the glide begins to 0 at the flare
                weight = p["TECS_SPDWEIGHT"] * min(1.0, left / glide_m)
            return PlaneDemand(path=self.line, energy=EnergySetpoint(
                height, p["TECS_LAND_ARSPD"], landing=True, height_rate_mps=-slope * speed if sinking else 0.0,
                speed_weight=weight))
        return PlaneDemand(pitch_rad=0.0, throttle=0.0, ground=True, heading_rad=self.bearing_rad)

    @staticmethod
    def _flare_sink_mps(p, above_m: float, left_m: float, speed_mps: float) -> float:
        """The flare's sink rate: the one that puts the wheels on the point, within its limits."""
        sink_max = p["LAND_SINK_MAX"] + FLARE_SINK_PER_M * max(above_m, 0.0)   # a high flare may sink faster
        sink = sink_max if left_m <= 1.0 else above_m * speed_mps / left_m
        return min(max(sink, FLARE_SINK_MIN_MPS), sink_max)
