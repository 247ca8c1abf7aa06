"""Height above home and vertical speed against their setpoints (the plane: also airspeed against TECS's)."""

from __future__ import annotations

from matplotlib.figure import Figure

from flightstack.plots.flight_data import FlightData
from flightstack.plots.timeline import time_figure


def altitude_figure(data: FlightData) -> Figure:
    c, t = data.columns, data.t_s
    plane = data.has("sp_airspeed_mps")
    fig, axes = time_figure(data, "Altitude", 3 if plane else 2)
    ax = axes[0]
    ax.plot(t, -c["truth_pos_d_m"], color="tab:blue", label="truth")
    ax.plot(t, -c["est_pos_d_m"], color="tab:orange", ls="--", label="estimate")
    t_gps, gps_alt_m = data.sampled("gps_alt_m")
    ax.plot(t_gps, gps_alt_m - data.home[2], color="0.5", lw=0.8, label="GPS (AMSL − home)")
    if data.has("sp_pos_d_m"):
        ax.plot(t, -c["sp_pos_d_m"], color="tab:green", ls=":", label="setpoint")
    if data.has("sp_height_m"):
        ax.plot(t, c["sp_height_m"], color="tab:green", ls=":", label="setpoint (TECS)")
    ax.set_ylabel("height above home (m)")
    ax.legend(loc="upper right", fontsize=8)
    ax = axes[1]
    ax.plot(t, -c["truth_vel_d_mps"], color="tab:blue", label="truth")
    ax.plot(t, -c["est_vel_d_mps"], color="tab:orange", ls="--", label="estimate")
    if data.has("sp_vel_d_mps"):
        ax.plot(t, -c["sp_vel_d_mps"], color="tab:green", ls=":", label="setpoint")
    ax.set_ylabel("climb rate (m/s)")
    ax.legend(loc="upper right", fontsize=8)
    if plane:
        ax = axes[2]
        ax.plot(t, c["est_airspeed_mps"], color="tab:orange", label="airspeed, estimate")
        ax.plot(t, c["sp_airspeed_mps"], color="tab:green", ls=":", label="airspeed setpoint (TECS)")
        ground = (c["truth_vel_n_mps"] ** 2 + c["truth_vel_e_mps"] ** 2) ** 0.5
        ax.plot(t, ground, color="tab:blue", lw=0.8, label="ground speed, truth")
        ax.set_ylabel("speed (m/s)")
        ax.legend(loc="upper right", fontsize=8)
    return fig
