"""An estimator position reset moves the targets taken from the estimate with it (ArduCopter's
``handle_ekf_xy_reset``, PX4's reset deltas), in the real SITL: a 30 m GPS glitch, rejected for the retry
time and then reset onto, leaves a GUIDED hold where the vehicle physically is. Without the shift the
vehicle flew the 30 m step (measured 30.1 m)."""

from __future__ import annotations

import numpy as np

from flightstack.copter.modes import CopterMode
from flightstack.frames import ned_to_geodetic
from scenario import hover_with_events

GLITCH_NORTH_M = 30.0


def test_a_glitch_reset_onto_leaves_the_guided_hold_in_place():
    sim, events = hover_with_events(5, 10.0, 3.0)
    ap = sim.autopilot
    sim.params.set("EKF_FS_ACT", 0)               # no estimator failsafe: the hold flies through the reset
    here = sim.truth.pos_ned_m.copy()
    lat, _, _ = ned_to_geodetic(np.array([GLITCH_NORTH_M, 0.0, 0.0]), sim.config.home)
    sim.params.set("SIM_GPS_GLITCH_X", lat - sim.config.home[0])
    drift = []
    sim.wait_until(lambda: drift.append(float(np.linalg.norm(sim.truth.pos_ned_m - here))) and False, 20.0)
    reset = np.array(ap.estimator.position_reset_ned_m)
    assert abs(reset[0] - GLITCH_NORTH_M) < 1.5 and abs(reset[1]) < 0.5      # the filter did reset onto it
    assert ap.mode == CopterMode.GUIDED and ap.armed and not events
    assert max(drift) < 1.0, f"flew {max(drift):.1f} m"
    sim.close()
