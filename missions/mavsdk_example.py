#!/usr/bin/env python3
"""MAVSDK-Python: take off, fly to a point 20 m north, land — with MAVSDK's Action and Telemetry plugins.

    flightstack sitl --vehicle quad --speedup 5 &      # also sends to 127.0.0.1:14540, MAVSDK's port
    python3 missions/mavsdk_example.py                 # --connect udpin://127.0.0.1:14540

MAVSDK (``pip install mavsdk``, in the test extras) speaks to the SITL as it would to PX4 or ArduPilot;
``--connect`` takes MAVSDK's connection URL (``udpin://HOST:PORT`` listens, ``udpout://HOST:PORT`` dials
a SITL started with ``--mavlink udpin:HOST:PORT``). Exits 1 if a step fails or times out, or if the
vehicle stopped more than ``--within`` metres from the point.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import sys

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

EARTH_RADIUS_M = 6378137.0


async def first(aiter, until, timeout_s: float, what: str):
    """The first item of ``aiter`` that ``until`` accepts, within ``timeout_s`` (else TimeoutError)."""
    async def scan():
        async for value in aiter:
            if until(value):
                return value
    try:
        return await asyncio.wait_for(scan(), timeout_s)
    except asyncio.TimeoutError:
        raise TimeoutError(f"timed out waiting for {what}") from None


async def fly(args) -> None:
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(args.connect)
        print(f"connecting on {args.connect}", flush=True)
        system = await sdk.first_autopilot(timeout_s=args.step_timeout)
        if system is None:
            raise TimeoutError("no autopilot heartbeat")
        telemetry, action = TelemetryAsync(system), ActionAsync(system)
        await first(telemetry.subscribe_health(), lambda h: h.is_global_position_ok and h.is_home_position_ok
                    and h.is_armable, args.step_timeout, "a position estimate and home")
        home = await telemetry.home()
        print(f"home {home.latitude_deg:.7f}, {home.longitude_deg:.7f}, {home.absolute_altitude_m:.1f} m", flush=True)
        await action.arm()
        await action.set_takeoff_altitude(args.alt)
        await action.takeoff()
        print(f"armed, taking off to {args.alt:g} m", flush=True)
        await first(telemetry.subscribe_position(), lambda p: p.relative_altitude_m > args.alt - 0.5,
                    args.step_timeout, f"{args.alt:g} m")
        lat = home.latitude_deg + math.degrees(args.north / EARTH_RADIUS_M)
        await action.goto_location(lat, home.longitude_deg, home.absolute_altitude_m + args.alt, math.nan)
        print(f"going {args.north:g} m north", flush=True)

        def off_m(p) -> float:
            return math.hypot(math.radians(p.latitude_deg - lat) * EARTH_RADIUS_M,
                              math.radians(p.longitude_deg - home.longitude_deg) * EARTH_RADIUS_M
                              * math.cos(math.radians(lat)))
        def speed_mps(pv) -> float:
            return math.hypot(pv.velocity.north_m_s, pv.velocity.east_m_s)
        pv = telemetry.subscribe_position_velocity_ned()
        await first(pv, lambda pv: speed_mps(pv) > 1.0, args.step_timeout, "the vehicle to move")
        await first(pv, lambda pv: speed_mps(pv) < 0.1, args.step_timeout, "the vehicle to stop")
        p = await telemetry.position()
        print(f"stopped {off_m(p):.2f} m from the point at {p.relative_altitude_m:.1f} m; landing", flush=True)
        await action.land()
        await first(telemetry.subscribe_armed(), lambda armed: not armed, args.step_timeout, "the landing")
        print("landed and disarmed", flush=True)
        if off_m(p) > args.within:
            raise RuntimeError(f"stopped {off_m(p):.2f} m from the point (> {args.within:g} m)")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--connect", default="udpin://127.0.0.1:14540", help="MAVSDK connection URL")
    ap.add_argument("--alt", type=float, default=10.0, help="takeoff height, m")
    ap.add_argument("--north", type=float, default=20.0, help="distance of the point north of home, m")
    ap.add_argument("--within", type=float, default=1.0, help="largest distance from the point once stopped, m")
    ap.add_argument("--step-timeout", type=float, default=60.0, help="wall seconds allowed for each step")
    args = ap.parse_args()
    try:
        asyncio.run(fly(args))
    except Exception as exc:                     # MAVSDK's ActionError and the timeouts alike
        print(f"FAILED: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
