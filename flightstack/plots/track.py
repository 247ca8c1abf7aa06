"""The flight path: top-down (east right, north up) and in 3-D, truth and estimate against the plan."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from flightstack.plots.flight_data import FlightData
from flightstack.plots.plan import Plan

TRUTH, ESTIMATE, PLAN, SETPOINT = "truth", "estimate", "plan", "position setpoint"


def _setpoint_ned_m(data: FlightData) -> np.ndarray | None:
    """The quad's position setpoint (NaN where no position loop ran), the plan when the log has no mission."""
    return data.vec("sp_pos", "ned", "m") if data.has("sp_pos_n_m") else None


def track_figure(data: FlightData, plan: Plan | None) -> Figure:
    """Top-down track: x east, y north (metres from home), the plan's points numbered by sequence."""
    fig = Figure(figsize=(8, 8), layout="constrained")
    ax = fig.add_subplot()
    truth, est = data.vec("truth_pos", "ned", "m"), data.vec("est_pos", "ned", "m")
    ax.plot(truth[:, 1], truth[:, 0], color="tab:blue", lw=1.5, label=TRUTH)
    ax.plot(est[:, 1], est[:, 0], color="tab:orange", lw=1.0, ls="--", label=ESTIMATE)
    if plan is not None and plan.points:
        p = plan.pos_ned_m
        ax.plot(p[:, 1], p[:, 0], color="tab:green", lw=1.0, ls=":", marker="D", ms=6, label=PLAN)
        for point in plan.points:
            ax.annotate(f"{point.seq} {point.command}", (point.pos_ned_m[1], point.pos_ned_m[0]),
                        xytext=(5, 5), textcoords="offset points", fontsize=7, color="tab:green")
    elif (sp := _setpoint_ned_m(data)) is not None:
        ax.plot(sp[:, 1], sp[:, 0], color="tab:green", lw=1.0, ls=":", label=SETPOINT)
    ax.plot([0.0], [0.0], "k^", ms=8, label="home")
    ax.plot(truth[-1, 1], truth[-1, 0], "bs", ms=6, label="end")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east of home (m)")
    ax.set_ylabel("north of home (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    source = f" (plan: {plan.source})" if plan is not None else ""
    ax.set_title(f"Track, top-down — {data.name}{source}", fontsize=9)
    return fig


def track_3d_figure(data: FlightData, plan: Plan | None) -> Figure:
    """The track in 3-D: east, north, height above home (metres)."""
    fig = Figure(figsize=(9, 8), layout="constrained")
    ax = fig.add_subplot(projection="3d")
    truth, est = data.vec("truth_pos", "ned", "m"), data.vec("est_pos", "ned", "m")
    ax.plot(truth[:, 1], truth[:, 0], -truth[:, 2], color="tab:blue", lw=1.5, label=TRUTH)
    ax.plot(est[:, 1], est[:, 0], -est[:, 2], color="tab:orange", lw=1.0, ls="--", label=ESTIMATE)
    if plan is not None and plan.points:
        p = plan.pos_ned_m
        ax.plot(p[:, 1], p[:, 0], -p[:, 2], color="tab:green", lw=1.0, ls=":", marker="D", ms=5, label=PLAN)
    elif (sp := _setpoint_ned_m(data)) is not None:
        ax.plot(sp[:, 1], sp[:, 0], -sp[:, 2], color="tab:green", lw=1.0, ls=":", label=SETPOINT)
    ax.set_aspect("equalxy")                       # east and north to one scale; height stretched to fit
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.set_zlabel("height above home (m)")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(f"Track, 3-D — {data.name}", fontsize=9)
    return fig
