"""The estimator's innovations (measured − predicted) and test ratios against their gate, per stream."""

from __future__ import annotations

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from flightstack.estimation.health import SENSORS
from flightstack.plots.flight_data import FlightData
from flightstack.plots.timeline import time_figure

#: (axis label, [(column, legend, scale to the axis unit)]) for the innovation panels
PANELS = (
    ("position innovation (m)", [("innov_gps_pos_n_m", "GPS north", 1.0), ("innov_gps_pos_e_m", "GPS east", 1.0),
                                 ("innov_gps_pos_d_m", "GPS down", 1.0), ("innov_baro_m", "baro height", 1.0)]),
    ("velocity innovation (m/s)", [("innov_gps_vel_n_mps", "GPS north", 1.0),
                                   ("innov_gps_vel_e_mps", "GPS east", 1.0), ("innov_gps_vel_d_mps", "GPS down", 1.0),
                                   ("innov_tas_mps", "airspeed", 1.0), ("innov_beta_mps", "sideslip", 1.0)]),
    ("heading innovation (deg)", [("innov_mag_rad", "compass", float(np.degrees(1.0)))]),
)
GATE = 1.0                 # a test ratio above this: the reading was rejected


def has_innovations(data: FlightData) -> bool:
    """Logs written before the innovations were logged have none of their columns."""
    return data.has(*(f"innov_ratio_{s}" for s in SENSORS))


def _held(ax: Axes, t_s: np.ndarray, values: np.ndarray, label: str) -> bool:
    """Draw a held (sample-and-hold) column as steps; False when the stream never had a reading."""
    if not np.isfinite(values).any():
        return False
    ax.plot(t_s, values, drawstyle="steps-post", lw=0.8, label=label)
    return True


def innovations_figure(data: FlightData) -> Figure:
    fig, axes = time_figure(data, "Estimator innovations and test ratios", len(PANELS) + 1)
    t = data.t_s
    for ax, (ylabel, series) in zip(axes, PANELS):
        drawn = [_held(ax, t, data.columns[column] * scale, legend)
                 for column, legend, scale in series if column in data.columns]
        ax.set_ylabel(ylabel)
        if any(drawn):
            ax.legend(loc="upper right", fontsize=8, ncols=len(series))
    ratios = axes[-1]
    for sensor in SENSORS:
        values = data.columns[f"innov_ratio_{sensor}"]
        finite = values[np.isfinite(values)]
        peak = f", peak {finite.max():.2f}" if finite.size else ""
        _held(ratios, t, values, f"{sensor}{peak}")
    ratios.axhline(GATE, color="tab:red", lw=1.0, ls="--", label="gate (rejected above)")
    ratios.set_ylabel("test ratio")
    ratios.set_ylim(bottom=0.0)
    ratios.legend(loc="upper right", fontsize=8, ncols=4)
    return fig
