"""The real MAVSDK client (the ``mavsdk`` package: the native binding, v4) flies the SITL: health, arm,
takeoff, a 4-waypoint mission through the Mission plugin, return to launch, landed and disarmed.

The SITL runs as its own process, as a user would start it: ``flightstack sitl --mavlink udpin:…``, on an
ephemeral port it prints; MAVSDK dials out to it.

ArduPilot numbering: the vehicle identifies as ArduPilot, so mission item 0 is home. MAVSDK's Mission
plugin (checked with 4.1.0: it sends the first MissionItem as sequence 0) does not insert a home item
for ArduPilot, so — exactly as with a real ArduCopter — a plan's first item would be taken as home and
never flown. A MAVSDK user flying ArduPilot therefore puts a placeholder at index 0, as done here; the
mission progress then counts in the same indices as MISSION_CURRENT.
"""

from __future__ import annotations

import asyncio
import math
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from clients import Console
from flightstack.frames import geodetic_to_ned
from flightstack.logs.flight_log import read_flight_log

REPO = Path(__file__).resolve().parents[1]
SPEEDUP = 4.0
SIDE_M = 15.0
ALT_M = 12.0
REACH_M = 2.0          # acceptance radius 1 m + estimate-to-telemetry lag while holding 0.5 s


async def within(seconds: float, aiter_or_coro, until=None):
    """Await a coroutine, or the first item of an async iterator satisfying ``until``, in ``seconds``."""
    async def first():
        async for value in aiter_or_coro:
            if until(value):
                return value
    return await asyncio.wait_for(first() if until is not None else aiter_or_coro, seconds)


async def fly(port: int) -> dict:
    log: dict = {"reached": []}
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(f"udpout://127.0.0.1:{port}")
        system = await sdk.first_autopilot(timeout_s=30.0)
        assert system is not None, "no autopilot heartbeat"
        telemetry, action, mission = TelemetryAsync(system), ActionAsync(system), MissionAsync(system)
        await within(60.0, telemetry.subscribe_health(),
                     lambda h: h.is_global_position_ok and h.is_home_position_ok and h.is_armable)
        home = await telemetry.home()
        await within(10.0, action.arm())
        await action.set_takeoff_altitude(10.0)
        await within(10.0, action.takeoff())
        await within(30.0, telemetry.subscribe_position(), lambda p: p.relative_altitude_m > 9.5)
        assert await telemetry.in_air()

        origin = (home.latitude_deg, home.longitude_deg, home.absolute_altitude_m)
        dlat = math.degrees(SIDE_M / 6371000.0)
        dlon = dlat / math.cos(math.radians(home.latitude_deg))
        corners = [(dlat, 0.0), (dlat, dlon), (0.0, dlon), (0.0, 0.0)]
        items = [MissionItem(latitude_deg=home.latitude_deg, longitude_deg=home.longitude_deg,
                             relative_altitude_m=0.0)]                      # index 0: home (ArduPilot)
        items += [MissionItem(latitude_deg=home.latitude_deg + a, longitude_deg=home.longitude_deg + b,
                              relative_altitude_m=ALT_M, speed_m_s=5.0, is_fly_through=False,
                              acceptance_radius_m=1.0) for a, b in corners]
        await within(20.0, mission.upload_mission(MissionPlan(items)))
        await within(10.0, mission.start_mission())
        async def follow():
            async for progress in mission.subscribe_mission_progress():
                if progress.current >= 2:                  # item current-1 is done: we should be there
                    p = await telemetry.position()
                    wp = items[progress.current - 1]
                    ned = geodetic_to_ned(p.latitude_deg, p.longitude_deg, 0.0,
                                          (wp.latitude_deg, wp.longitude_deg, 0.0))
                    log["reached"].append((progress.current - 1, math.hypot(ned[0], ned[1]),
                                           p.relative_altitude_m - wp.relative_altitude_m))
                if progress.current == progress.total:
                    return
        await asyncio.wait_for(follow(), 60.0)
        log["finished"] = await mission.is_mission_finished()

        await within(10.0, action.return_to_launch())
        await within(90.0, telemetry.subscribe_armed(), lambda armed: not armed)
        await within(10.0, telemetry.subscribe_in_air(), lambda in_air: not in_air)
        log["in_air"] = await telemetry.in_air()
        log["armed"] = await telemetry.armed()
        p = await telemetry.position()
        ned = geodetic_to_ned(p.latitude_deg, p.longitude_deg, 0.0, origin)
        log["landed_from_home_m"] = math.hypot(ned[0], ned[1])
    return log


@pytest.mark.parametrize("controller", ["pid", "neural"])
def test_mavsdk_takeoff_mission_rtl(controller, tmp_path):
    """With ``--controller neural`` (no ``--policy``: the shipped default policy) the policy flies it all,
    from takeoff to touchdown, on the estimate."""
    sitl = Console([sys.executable, "-m", "flightstack.cli", "sitl", "--log-dir", str(tmp_path), "--seed", "2",
                    "--speedup", str(SPEEDUP), "--mavlink", "udpin:127.0.0.1:0", "--controller", controller], REPO)
    t0 = time.monotonic()
    try:
        port = int(sitl.expect(r"MAVLink: udpin:127\.0\.0\.1:0 \(local 127\.0\.0\.1:(\d+)\)", 30)[1])
        log = asyncio.run(fly(port))
    finally:
        returncode = sitl.close(eof=False)
    output = sitl.output
    print(f"\nMAVSDK flight: {time.monotonic() - t0:.1f} s wall; reached {log['reached']}")
    assert returncode == 0, output[-2000:]
    assert [seq for seq, _, _ in log["reached"]] == [1, 2, 3, 4], log
    for seq, horizontal_m, vertical_m in log["reached"]:
        assert horizontal_m < REACH_M and abs(vertical_m) < REACH_M, (seq, horizontal_m, vertical_m)
    assert log["finished"]
    assert not log["in_air"] and not log["armed"]
    assert log["landed_from_home_m"] < 2.0
    assert "Mode AUTO" in output and "Mode RTL" in output and "Disarming motors" in output
    (folder,) = tmp_path.iterdir()
    log = read_flight_log(folder)
    airborne = (log.column("armed") == 1) & (log.column("landed") == 0)
    flew = log.column("controller")[airborne]
    assert airborne.sum() > 400 * 30 and set(log.column("mode")[airborne]) >= {3.0, 4.0, 6.0}  # AUTO, GUIDED, RTL
    if controller == "neural":
        assert "NN fallback" not in output and "Controller: neural" in output
        assert np.all(flew == 1), f"PID flew {np.sum(flew != 1)} of {flew.size} airborne steps"
    else:
        assert np.all(flew == 0)
