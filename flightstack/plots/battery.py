"""The battery: voltage, current and the charge drawn (the current integrated over time)."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from scipy.integrate import cumulative_trapezoid

from flightstack.plots.flight_data import FlightData
from flightstack.plots.timeline import time_figure

MAH_PER_AS = 1000.0 / 3600.0


def drawn_mah(t_s: np.ndarray, current_a: np.ndarray) -> np.ndarray:
    """Charge drawn since the first reading, mAh (trapezoids between the readings)."""
    return cumulative_trapezoid(current_a, t_s, initial=0.0) * MAH_PER_AS


def battery_figure(data: FlightData) -> Figure:
    fig, axes = time_figure(data, "Battery", 3, height_in=2.0)
    axes[0].plot(*data.sampled("batt_voltage_v"), color="tab:blue", label="voltage")
    axes[0].set_ylabel("voltage (V)")
    t_s, current_a = data.sampled("batt_current_a")
    axes[1].plot(t_s, current_a, color="tab:red", label="current")
    axes[1].set_ylabel("current (A)")
    drawn = drawn_mah(t_s, current_a)
    axes[2].plot(t_s, drawn, color="tab:purple", label=f"drawn ({drawn[-1]:.1f} mAh)" if drawn.size else "drawn")
    axes[2].set_ylabel("drawn (mAh)")
    for ax in axes:
        ax.legend(loc="best", fontsize=8)
    return fig
