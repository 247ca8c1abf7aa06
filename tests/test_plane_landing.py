"""The landing's flare ends on touchdown, not on the estimated height: the filter's height can be half a
metre off, and leaving the flare while still flying balloons the aircraft and floats it far down the
runway. Touchdown is the land detector's jolt of the wheels meeting the runway, or no sink for
HELD_UP_S although a firm descent is asked for."""

from __future__ import annotations

import numpy as np

from flightstack.frames import GRAVITY_MPS2
from flightstack.params import default_store
from flightstack.plane.land_detector import JOLT_HOLD_US, PlaneLandDetector
from flightstack.plane.navigation.demand import PlaneTaskContext
from flightstack.plane.navigation.landing import HELD_UP_S, LandingPhase, LandingRun
from flightstack.vehicle_state import VehicleState

PARAMS = default_store(vehicle="plane")
DT_S = 0.02


def context(north_m: float, height_m: float, sink_mps: float, jolted: bool = False) -> PlaneTaskContext:
    state = VehicleState(pos_ned_m=np.array([north_m, 0.0, -height_m]), vel_ned_mps=np.array([14.0, 0.0, sink_mps]),
                         airspeed_mps=14.0)
    return PlaneTaskContext(0, state, PARAMS, np.zeros(3), None, False, jolted)


def flaring_run() -> LandingRun:
    run = LandingRun((-400.0, 0.0), 30.0, (0.0, 0.0), 0.0)
    run.update(context(-60.0, 1.5, 0.4), DT_S)
    assert run.phase is LandingPhase.FLARE
    return run


def test_the_flare_goes_on_below_the_estimated_ground_while_still_sinking():
    run = flaring_run()
    for i in range(50):                              # the estimate reads 0.1 m below the point, still sinking
        run.update(context(-20.0 + 0.28 * i, -0.1, 0.4), DT_S)
    assert run.phase is LandingPhase.FLARE


def test_a_jolt_near_the_ground_is_touchdown():
    run = flaring_run()
    run.update(context(-10.0, 0.4, 0.5, jolted=True), DT_S)
    assert run.phase is LandingPhase.ROLLOUT


def test_a_float_is_not_touchdown_but_being_held_up_is():
    """An updraft in the flare held the aircraft level for 1.4 s in a SITL crosswind landing."""
    run = flaring_run()
    float_steps = round(1.4 / DT_S)
    for i in range(float_steps):                     # level at 0.8 m while the flare asks to sink (a float)
        run.update(context(-25.0 + 0.28 * i, 0.8, 0.0), DT_S)
    assert run.phase is LandingPhase.FLARE
    for i in range(round(HELD_UP_S / DT_S) - float_steps + 1):   # ... held up for HELD_UP_S: on the wheels
        run.update(context(-5.0 + 0.28 * i, 0.8, 0.0), DT_S)
    assert run.phase is LandingPhase.ROLLOUT


def test_land_detector_feels_a_jolt_and_holds_it_briefly():
    det = PlaneLandDetector()
    level = np.array([0.0, 0.0, -GRAVITY_MPS2])
    det.sense(level + [0.0, 0.0, -1.5], 1_000)      # a gust in the flare
    assert not det.jolted(1_000)
    det.sense(level + [0.0, 8.0, -12.0], 2_000)      # the wheels meet the runway
    assert det.jolted(2_000 + JOLT_HOLD_US) and not det.jolted(2_001 + JOLT_HOLD_US)
