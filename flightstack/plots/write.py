"""Every figure of a flight, saved as PNGs through Agg (no display, no pyplot state)."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from flightstack.plots.altitude import altitude_figure
from flightstack.plots.attitude import attitude_figure, rates_figure
from flightstack.plots.battery import battery_figure
from flightstack.plots.estimator import estimator_figure
from flightstack.plots.flight_data import FlightData
from flightstack.plots.innovations import has_innovations, innovations_figure
from flightstack.plots.outputs import outputs_figure
from flightstack.plots.plan import Plan
from flightstack.plots.timeline import events_figure
from flightstack.plots.track import track_3d_figure, track_figure

DPI = 110


def figures(data: FlightData, plan: Plan | None) -> dict[str, Callable[[], Figure]]:
    """The figures by file stem, each drawn when called (innovations: when the log has them)."""
    drawn = {"track": lambda: track_figure(data, plan), "track_3d": lambda: track_3d_figure(data, plan),
             "altitude": lambda: altitude_figure(data), "attitude": lambda: attitude_figure(data),
             "rates": lambda: rates_figure(data), "outputs": lambda: outputs_figure(data),
             "estimator": lambda: estimator_figure(data), "battery": lambda: battery_figure(data),
             "events": lambda: events_figure(data)}
    if has_innovations(data):
        drawn["innovations"] = lambda: innovations_figure(data)
    return drawn


def save_png(fig: Figure, path: str | os.PathLike) -> Path:
    FigureCanvasAgg(fig)                   # attaches itself as the figure's canvas
    fig.savefig(path, dpi=DPI, format="png")
    return Path(path)


def write_plots(data: FlightData, plan: Plan | None, out_dir: str | os.PathLike) -> list[Path]:
    """Draw and save every figure as ``out_dir/<stem>.png``; the paths written."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return [save_png(draw(), out / f"{stem}.png") for stem, draw in figures(data, plan).items()]
