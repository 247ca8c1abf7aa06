"""Attitude (roll, pitch, yaw) and body rates, truth and estimate against the setpoints."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from flightstack.plots.flight_data import FlightData
from flightstack.plots.timeline import time_figure

ANGLES = ("roll", "pitch", "yaw")


def _attitude_setpoint_rad(data: FlightData) -> np.ndarray | None:
    """(N, 3) roll, pitch, yaw setpoints: the quad's attitude quaternion, the plane's roll and pitch."""
    if data.has("sp_att_qw"):
        return data.euler_rad("sp_att_q")
    if data.has("sp_roll_rad", "sp_pitch_rad"):
        c = data.columns
        return np.column_stack([c["sp_roll_rad"], c["sp_pitch_rad"], np.full(len(c["t_s"]), np.nan)])
    return None


def attitude_figure(data: FlightData) -> Figure:
    fig, axes = time_figure(data, "Attitude", 3)
    t = data.t_s
    truth, est, sp = data.euler_rad("truth_q"), data.euler_rad("est_q"), _attitude_setpoint_rad(data)
    for i, (ax, name) in enumerate(zip(axes, ANGLES)):
        ax.plot(t, np.degrees(truth[:, i]), color="tab:blue", label="truth")
        ax.plot(t, np.degrees(est[:, i]), color="tab:orange", ls="--", label="estimate")
        if sp is not None and np.isfinite(sp[:, i]).any():
            ax.plot(t, np.degrees(sp[:, i]), color="tab:green", ls=":", label="setpoint")
        ax.set_ylabel(f"{name} (deg)")
        ax.legend(loc="upper right", fontsize=8)
    return fig


def rates_figure(data: FlightData) -> Figure:
    """Body rates about FRD x (roll), y (pitch), z (yaw)."""
    fig, axes = time_figure(data, "Body rates", 3)
    t, c = data.t_s, data.columns
    for ax, axis, name in zip(axes, "xyz", ANGLES):
        ax.plot(t, np.degrees(c[f"truth_rate_{axis}_radps"]), color="tab:blue", label="truth")
        ax.plot(t, np.degrees(c[f"est_rate_{axis}_radps"]), color="tab:orange", ls="--", label="estimate")
        if data.has(f"sp_rate_{axis}_radps"):
            ax.plot(t, np.degrees(c[f"sp_rate_{axis}_radps"]), color="tab:green", ls=":", label="setpoint")
        ax.set_ylabel(f"{name} rate, {axis} (deg/s)")
        ax.legend(loc="upper right", fontsize=8)
    return fig
