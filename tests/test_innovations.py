"""The estimator's innovations and test ratios in the flight log (flightstack.estimation.innovations), from
a real SITL flight: small in a calm hover, and a 50 m GPS glitch shows as a 50 m north innovation whose test
ratio is past the gate — what a pilot looks for in ``flightstack plot``'s innovations figure."""

from __future__ import annotations

import numpy as np

from flightstack.estimation.health import SENSORS
from flightstack.estimation.innovations import INNOVATION_COLUMNS
from flightstack.frames import ned_to_geodetic
from flightstack.logs.flight_log import read_flight_log
from flightstack.plots.flight_data import FlightData
from flightstack.plots.innovations import innovations_figure
from scenario import fly_to_hover, make_sim

GLITCH_NORTH_M = 50.0


def test_a_gps_glitch_shows_in_the_logged_innovations_and_past_the_gate(tmp_path):
    sim = make_sim(seed=5, log_dir=tmp_path / "log")
    fly_to_hover(sim, 10.0, settle_s=3.0)
    glitch_at_s = sim.time_s
    lat, _, _ = ned_to_geodetic(np.array([GLITCH_NORTH_M, 0.0, 0.0]), sim.config.home)
    sim.params.set("SIM_GPS_GLITCH_X", lat - sim.config.home[0])
    sim.run_for(2.0)
    cleared_at_s = sim.time_s
    sim.params.set("SIM_GPS_GLITCH_X", 0.0)
    sim.run_for(2.0)
    sim.close()

    log = read_flight_log(tmp_path / "log")
    col = {n: log.table.column(n).to_numpy() for n in log.table.column_names}
    assert set(INNOVATION_COLUMNS) <= set(col)
    t = col["t_s"]
    # the GPS's 150 ms latency and the filter's fusion horizon: a glitched fix is fused ~0.3 s after it is set
    calm = (t > glitch_at_s - 3.0) & (t < glitch_at_s)
    glitched = (t > glitch_at_s + 0.5) & (t < cleared_at_s)
    after = t > cleared_at_s + 1.0
    north, ratio = col["innov_gps_pos_n_m"], col["innov_ratio_gps_pos"]
    assert np.all(np.abs(north[calm]) < 0.5) and np.all(ratio[calm] < 1.0)
    assert np.all(np.abs(north[glitched] - GLITCH_NORTH_M) < 2.0), north[glitched].min()
    assert np.all(ratio[glitched] > 1.0)                       # every glitched fix rejected
    assert np.all(np.abs(col["innov_gps_pos_e_m"][glitched]) < 0.5)
    assert np.all(ratio[after] < 1.0) and np.all(np.abs(north[after]) < 0.5)
    assert np.all(col["innov_ratio_baro"][calm] < 1.0) and np.isfinite(col["innov_mag_rad"][calm]).all()
    assert np.isnan(col["innov_tas_mps"]).all()               # no airspeed sensor on the quad

    fig = innovations_figure(FlightData.from_log(log, "log"))
    ratios = {ln.get_label().split(",")[0]: ln for ln in fig.axes[-1].get_lines()}
    assert set(SENSORS) - {"tas", "beta"} <= set(ratios)
    np.testing.assert_array_equal(ratios["gps_pos"].get_ydata(), ratio)
    north_line = next(ln for ln in fig.axes[0].get_lines() if ln.get_label() == "GPS north")
    np.testing.assert_array_equal(north_line.get_ydata(), north)
