"""The estimator against ground truth: position, velocity and attitude errors (estimate − truth)."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from flightstack.plots.flight_data import FlightData
from flightstack.plots.timeline import time_figure

_COLOURS = ("tab:blue", "tab:orange", "tab:green")


def wrap_deg(angle_deg: np.ndarray) -> np.ndarray:
    return (angle_deg + 180.0) % 360.0 - 180.0


def estimator_figure(data: FlightData) -> Figure:
    fig, axes = time_figure(data, "Estimator error (estimate − truth)", 3)
    t = data.t_s
    pos = data.vec("est_pos", "ned", "m") - data.vec("truth_pos", "ned", "m")
    vel = data.vec("est_vel", "ned", "mps") - data.vec("truth_vel", "ned", "mps")
    att = wrap_deg(np.degrees(data.euler_rad("est_q") - data.euler_rad("truth_q")))
    for ax, err, axes_names, unit in ((axes[0], pos, "NED", "m"), (axes[1], vel, "NED", "m/s"),
                                      (axes[2], att, ("roll", "pitch", "yaw"), "deg")):
        for i, name in enumerate(axes_names):
            rms = float(np.sqrt(np.nanmean(err[:, i] ** 2)))
            ax.plot(t, err[:, i], color=_COLOURS[i], lw=0.8, label=f"{name} (RMS {rms:.3g} {unit})")
        ax.legend(loc="upper right", fontsize=8)
    axes[0].set_ylabel("position error (m)")
    axes[1].set_ylabel("velocity error (m/s)")
    axes[2].set_ylabel("attitude error (deg)")
    return fig
