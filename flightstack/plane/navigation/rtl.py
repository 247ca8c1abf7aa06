"""RTL: fly home (or to the rally point the autopilot picks) at ALT_HOLD_RTL (its current height when that
is negative) and circle it at RTL_RADIUS (WP_LOITER_RAD when 0)."""

from __future__ import annotations

from flightstack.plane.navigation.demand import PlaneDemand, PlaneTaskContext, loiter_demand


class RtlTask:
    name = "rtl"
    done = False

    def __init__(self) -> None:
        self.height_m = 0.0
        self.centre_ne_m = (0.0, 0.0)

    def activate(self, ctx: PlaneTaskContext) -> None:
        alt_cm = ctx.params["ALT_HOLD_RTL"]
        self.height_m = ctx.height_m if alt_cm < 0 else ctx.home_height_m + alt_cm * 0.01
        target = ctx.home_ned_m if ctx.return_point is None else ctx.return_point()
        self.centre_ne_m = (float(target[0]), float(target[1]))

    def update(self, ctx: PlaneTaskContext, dt_s: float) -> PlaneDemand:
        radius = ctx.params["RTL_RADIUS"] or ctx.params["WP_LOITER_RAD"]
        return loiter_demand(ctx, self.centre_ne_m, self.height_m, radius)
