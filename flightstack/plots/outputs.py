"""What the autopilot commanded: the quad's motors (0…1) and thrust, the plane's surfaces (−1…1) and throttle."""

from __future__ import annotations

from matplotlib.figure import Figure

from flightstack.plots.flight_data import FlightData
from flightstack.plots.timeline import time_figure

SURFACES = ("out_aileron", "out_elevator", "out_rudder")


def outputs_figure(data: FlightData) -> Figure:
    t, c = data.t_s, data.columns
    motors = sorted((n for n in c if n.startswith("motor_")), key=lambda n: int(n.split("_")[1]))
    if motors:
        fig, axes = time_figure(data, "Motor outputs", 2)
        for name in motors:
            axes[0].plot(t, c[name], lw=0.8, label=f"motor {name.split('_')[1]}")
        axes[0].set_ylabel("motor command (0…1)")
        if data.has("sp_thrust"):
            axes[1].plot(t, c["sp_thrust"], color="tab:green", label="collective thrust setpoint")
        if data.has("hover_thrust"):
            axes[1].plot(t, c["hover_thrust"], color="0.5", ls="--", label="hover thrust estimate")
        axes[1].set_ylabel("thrust (0…1)")
    else:
        fig, axes = time_figure(data, "Control surfaces and throttle", 2)
        for name in SURFACES:
            if name in c:
                axes[0].plot(t, c[name], lw=0.8, label=name.removeprefix("out_"))
        axes[0].set_ylabel("surface command (−1…1)")
        if data.has("out_throttle"):
            axes[1].plot(t, c["out_throttle"], color="tab:red", label="throttle")
        if data.has("sp_throttle"):
            axes[1].plot(t, c["sp_throttle"], color="tab:green", ls=":", label="throttle setpoint")
        axes[1].set_ylabel("throttle (0…1)")
    for ax in axes:
        ax.legend(loc="upper right", fontsize=8)
    return fig
