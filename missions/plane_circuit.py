#!/usr/bin/env python3
"""Fixed-wing circuit in AUTO: take-off along the runway, a left-hand pattern, an approach and a landing.

    flightstack sitl --vehicle plane --speedup 5 &
    python3 missions/plane_circuit.py                    # --height 60 --length 1000 --width 300

The runway starts at home and points ``--heading`` degrees (the SITL's ``--home`` heading, default 0:
north). The mission: NAV_TAKEOFF to ``--height``; the pattern's corners ``--length`` metres apart along
the runway (from 400 m behind its start) and ``--width`` metres to its left; the last corner at
``--approach`` metres as the start of the final; NAV_LAND on the runway start. The script arms, starts the
mission, prints each item reached and where the plane stopped, and exits 1 unless every item before the
landing was reached and the plane landed, disarmed and stopped within ``--land-within`` metres of the runway start.
"""

from __future__ import annotations

import math
import sys

from vehicle_link import MAV, FlightFailed, Vehicle, latlon_to_ne, ne_to_latlon, parser, run

from flightstack.navigation.mission import Cmd, Frame, MissionItem, home_item, waypoint

FINAL_M = 400.0                 # length of the final approach (the pattern's far end is this far behind)


def circuit(home: tuple[float, float, float], heading_deg: float, height_m: float, length_m: float,
            width_m: float, approach_m: float) -> list[MissionItem]:
    h = math.radians(heading_deg)

    def at(seq: int, cmd: int, along_m: float, right_m: float, alt_m: float) -> MissionItem:
        north = along_m * math.cos(h) - right_m * math.sin(h)
        east = along_m * math.sin(h) + right_m * math.cos(h)
        return waypoint(seq, *ne_to_latlon(home[:2], north, east), alt_m, cmd, params=(0.0, 0.0, 0.0, 0.0))

    far = length_m - FINAL_M
    corners = ((far, 0.0), (far, -width_m), (-FINAL_M, -width_m), (-FINAL_M, 0.0))
    items = [home_item(*home), MissionItem(1, Frame.GLOBAL_RELATIVE_ALT_INT, Cmd.NAV_TAKEOFF, z=height_m)]
    for i, (along, right) in enumerate(corners):
        items.append(at(len(items), Cmd.NAV_WAYPOINT, along, right, approach_m if i == 3 else height_m))
    items.append(at(len(items), Cmd.NAV_LAND, 0.0, 0.0, 0.0))
    return items


def fly(args) -> None:
    v = Vehicle(args.connect, args.timeout)
    home = v.home()
    items = circuit(home, args.heading, args.height, args.length, args.width, args.approach)
    print(f"circuit: take-off to {args.height:g} m, a {args.length:g} x {args.width:g} m left-hand pattern, "
          f"final from {args.approach:g} m over {FINAL_M:g} m, landing at home", flush=True)
    v.upload(items)
    v.arm(None)
    if v.command(MAV.MAV_CMD_MISSION_START, 0, 0) != 0:
        raise FlightFailed("mission start refused")
    print("AUTO: mission started", flush=True)
    reached, top_m = [], 0.0
    land_seq = len(items) - 1

    def on_message(msg) -> None:
        nonlocal top_m
        if msg.get_type() == "MISSION_ITEM_REACHED":
            reached.append(msg.seq)
            print(f"reached item {msg.seq}/{land_seq} at {v.relative_alt_m():.1f} m", flush=True)
        else:
            top_m = max(top_m, msg.relative_alt / 1e3)

    v.wait_disarmed(on_message, ["MISSION_ITEM_REACHED", "GLOBAL_POSITION_INT"])
    p = v.position
    stopped_m = math.hypot(*latlon_to_ne(home[:2], p.lat / 1e7, p.lon / 1e7))
    print(f"highest {top_m:.1f} m; stopped {stopped_m:.1f} m from the runway start", flush=True)
    missing = sorted(set(range(1, land_seq)) - set(reached))      # the landing ends in the disarm
    if missing:
        raise FlightFailed(f"items never reached: {missing}")
    if stopped_m > args.land_within:
        raise FlightFailed(f"stopped {stopped_m:.1f} m from the runway start (> {args.land_within:g} m)")


def main() -> int:
    ap = parser(__doc__.splitlines()[1])
    ap.add_argument("--heading", type=float, default=0.0, help="runway heading, degrees (the SITL's --home heading)")
    ap.add_argument("--height", type=float, default=60.0, help="circuit height above home, m")
    ap.add_argument("--length", type=float, default=1000.0, help="pattern length along the runway, m")
    ap.add_argument("--width", type=float, default=300.0, help="pattern width (to the left), m")
    ap.add_argument("--approach", type=float, default=25.0, help="height at the start of the final, m")
    ap.add_argument("--land-within", type=float, default=150.0, help="largest stop distance from the runway start, m")
    return run(fly, ap.parse_args())


if __name__ == "__main__":
    sys.exit(main())
