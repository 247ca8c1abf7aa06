"""MAVSDK (the PyPI package, unmodified) against the endpoint as against ArduPilot: discovery, health,
parameters (float and int, get and set), arm, takeoff to its set altitude, goto, land. The vehicle listens on
an ephemeral port; MAVSDK dials out to it."""

from __future__ import annotations

import time

from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.param import Param
from mavsdk.plugins.telemetry import Telemetry

from mavlink_sitl import SitlThread


def _until(condition, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.05)
    return False


def test_mavsdk_params_and_a_hop():
    with SitlThread(["udpin:127.0.0.1:0"], speedup=2.0) as sitl:
        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            sdk.add_any_connection(f"udpout://127.0.0.1:{sitl.endpoint.local_addresses[0][1]}")
            system = sdk.first_autopilot(10.0)
            assert system is not None
            telemetry, action, param = Telemetry(system), Action(system), Param(system)
            assert _until(lambda: (h := telemetry.health()).is_global_position_ok and h.is_home_position_ok
                          and h.is_armable and h.is_gyrometer_calibration_ok, 30)

            assert param.get_param_float("RTL_ALT") == 15.0
            param.set_param_float("RTL_ALT", 17.5)
            assert param.get_param_float("RTL_ALT") == 17.5 and sitl.sim.params["RTL_ALT"] == 17.5
            assert param.get_param_int("FS_GCS_ENABLE") == 1
            param.set_param_int("FS_GCS_ENABLE", 5)
            assert sitl.sim.params["FS_GCS_ENABLE"] == 5

            action.set_takeoff_altitude(4.0)
            action.arm()
            action.takeoff()                                   # MAVSDK switches to GUIDED, then NAV_TAKEOFF
            assert _until(lambda: telemetry.position().relative_altitude_m > 3.7, 20)
            assert abs(sitl.altitude_m - 4.0) < 0.5
            pos = telemetry.position()
            action.goto_location(pos.latitude_deg + 4e-5, pos.longitude_deg, pos.absolute_altitude_m, 0.0)
            assert _until(lambda: sitl.sim.truth.pos_ned_m[0] > 4.0, 20)
            action.land()
            assert _until(lambda: not telemetry.armed(), 40)
        finally:
            sdk.destroy()
