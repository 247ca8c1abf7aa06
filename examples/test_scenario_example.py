"""SITL scenario tests to copy: run them with ``pytest examples/test_scenario_example.py`` (add ``-n 2`` for
two at a time). ``pip install flightstack`` brings the pytest plugin; nothing to import or configure.

``sitl_vehicle`` starts ``flightstack sitl`` in a subprocess with the options of the ``@pytest.mark.sitl``
marker and hands the test a connected ground-station client; ``sitl_vehicles.start(...)`` starts one from
inside the test. Each gets its own ports and log folder, and is stopped when the test ends, passed or not; a
failed test's report names its flight log and tlog (``flightstack plot`` / MAVExplorer open them).
Options: ``vehicle`` ("quad" | "plane"), ``speedup`` (0: as fast as it runs; ini ``sitl_speedup``), ``seed``,
``home`` (lat, lon, alt m[, heading deg]), ``wind`` (speed m/s, from deg[, gust m/s]), ``faults`` (``SIM_*``
parameters from boot, sitl/faults.py), ``params`` (any others), ``mavsdk`` (also a link for MAVSDK:
``vehicle.mavsdk_url``). Waits take wall seconds (``timeout_s``) and fail the test saying what they saw.
"""

import pytest

from flightstack.gcs.vehicle_client import ne_to_latlon
from flightstack.navigation.mission import Cmd, Frame, MissionItem, home_item, waypoint

ZURICH = (47.397742, 8.545594, 488.0)


@pytest.mark.sitl(vehicle="quad", seed=7, home=ZURICH, wind=(3.0, 270.0), faults={"SIM_BATT_RES_OHM": 0.02})
def test_quad_flies_out_and_back_in_a_west_wind(sitl_vehicle):
    """Take off to 5 m, fly 10 m north, land there: every item reached, then disarmed on the ground."""
    home = sitl_vehicle.home()
    lat, lon = ne_to_latlon(home[:2], 10.0, 0.0)
    mission = [home_item(*home),
               MissionItem(1, Frame.GLOBAL_RELATIVE_ALT_INT, Cmd.NAV_TAKEOFF, z=5.0),
               waypoint(2, lat, lon, 5.0),
               waypoint(3, lat, lon, 0.0, Cmd.NAV_LAND)]
    reached = sitl_vehicle.fly_mission(mission, timeout_s=90)
    assert reached[:2] == [1, 2]
    assert sitl_vehicle.relative_alt_m() < 0.5


@pytest.mark.sitl(vehicle="quad", seed=3, params={"BATT_FS_LOW_ACT": 1})
def test_battery_sag_in_flight_lands(sitl_vehicle):
    """A fault injected mid-flight: at 5 m the pack gains 0.3 ohm (a failing connector); the voltage sags
    under the hover current below BATT_LOW_VOLT, the low-battery failsafe (here: LAND) lands and disarms."""
    sitl_vehicle.take_off(5.0, timeout_s=60)
    sitl_vehicle.set_param("SIM_BATT_RES_OHM", 0.3)
    sitl_vehicle.wait_mode("LAND", timeout_s=30)
    sitl_vehicle.wait_disarmed(timeout_s=60)


def test_plane_on_the_runway_arms_in_manual(sitl_vehicles):
    """A plane, started from inside the test: it boots in MANUAL, and arms once its estimator is ready."""
    plane = sitl_vehicles.start(vehicle="plane", seed=1, home=(*ZURICH, 90.0))
    plane.wait_mode("MANUAL", timeout_s=30)
    plane.arm(None, timeout_s=60)
    assert plane.armed()
