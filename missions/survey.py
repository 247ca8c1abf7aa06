#!/usr/bin/env python3
"""Quad survey: a lawn-mower pattern over a polygon, photos every few metres (DO_SET_CAM_TRIGG_DIST), RTL.

    flightstack sitl --vehicle quad --speedup 5 &
    python3 missions/survey.py                       # --lanes 20 --spacing 1.5 --trigger 4 --alt 15

The polygon (north, east metres from home) is cut into ``--lanes`` parallel north-south lanes ``--spacing``
apart; each lane is a leg from one edge of the polygon to the other, flown in alternate directions, every
waypoint with an acceptance radius of ``--radius`` metres. The script checks, from the vehicle's own
position reports, that every waypoint was reached within its acceptance radius, and counts the photos
(CAMERA_TRIGGER). Exit 0 when every waypoint was reached and the vehicle landed back home.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Sequence

from vehicle_link import MAV, FlightFailed, Vehicle, latlon_to_ne, ne_to_latlon, parser, run

from flightstack.navigation.mission import Cmd, Frame, MissionItem, command_item, home_item, waypoint

#: a quadrilateral north-east of home, (north, east) metres
POLYGON_NE_M = ((4.0, 0.0), (8.0, 0.0), (8.75, 30.0), (4.75, 30.0))
SPEED_MPS = 5.0
POSITION_RATE_HZ = 20.0


def lawnmower(polygon_ne_m: Sequence[tuple[float, float]], lanes: int,
              spacing_m: float) -> list[tuple[float, float]]:
    """Waypoints (north, east) of ``lanes`` north-south lanes ``spacing_m`` apart, from the polygon's west
    edge, each from one side of the polygon to the other, in alternate directions (a convex polygon)."""
    west = min(e for _, e in polygon_ne_m)
    points = []
    for i in range(lanes):
        east = west + (i + 0.5) * spacing_m
        crossings = []
        for (n0, e0), (n1, e1) in zip(polygon_ne_m, [*polygon_ne_m[1:], polygon_ne_m[0]]):
            if (e0 <= east < e1) or (e1 <= east < e0):
                crossings.append(n0 + (n1 - n0) * (east - e0) / (e1 - e0))
        if len(crossings) < 2:
            raise ValueError(f"lane {i + 1} at {east:.1f} m east misses the polygon: fewer lanes or less spacing")
        lane = [(min(crossings), east), (max(crossings), east)]
        points += lane if i % 2 == 0 else lane[::-1]
    return points


def survey_mission(home: tuple[float, float, float], points: Sequence[tuple[float, float]], alt_m: float,
                   radius_m: float, trigger_m: float) -> tuple[list[MissionItem], dict[int, tuple[float, float]]]:
    """Take-off, speed, the lanes (photos from the first waypoint to the last), RTL; and the waypoints' seq →
    (north, east)."""
    items = [home_item(*home), MissionItem(1, Frame.GLOBAL_RELATIVE_ALT_INT, Cmd.NAV_TAKEOFF, z=alt_m),
             command_item(2, Cmd.DO_CHANGE_SPEED, (1.0, SPEED_MPS, -1.0, 0.0))]
    targets = {}
    for i, (north, east) in enumerate(points):
        lat, lon = ne_to_latlon(home[:2], north, east)
        targets[len(items)] = (north, east)
        items.append(waypoint(len(items), lat, lon, alt_m, params=(0.0, radius_m, 0.0, math.nan)))
        if i == 0:
            items.append(command_item(len(items), Cmd.DO_SET_CAM_TRIGG_DIST, (trigger_m, 0.0, 1.0, 0.0)))
    items.append(command_item(len(items), Cmd.DO_SET_CAM_TRIGG_DIST, (0.0, 0.0, 0.0, 0.0)))
    items.append(MissionItem(len(items), Frame.MISSION, Cmd.NAV_RETURN_TO_LAUNCH))
    return items, targets


def fly(args) -> None:
    try:
        points = lawnmower(POLYGON_NE_M, args.lanes, args.spacing)
    except ValueError as exc:
        raise FlightFailed(str(exc)) from None
    v = Vehicle(args.connect, args.timeout)
    for msg_id in (MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,):
        v.command(MAV.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / POSITION_RATE_HZ)
    home = v.home()
    items, targets = survey_mission(home, points, args.alt, args.radius, args.trigger)
    print(f"survey: {args.lanes} lanes {args.spacing:g} m apart over a {len(POLYGON_NE_M)}-corner polygon, "
          f"{len(targets)} waypoints at {args.alt:g} m, acceptance radius {args.radius:g} m, a photo every "
          f"{args.trigger:g} m", flush=True)
    v.upload(items)
    v.arm("GUIDED")
    if v.command(MAV.MAV_CMD_MISSION_START, 0, 0) != 0:
        raise FlightFailed("mission start refused")
    print("AUTO: mission started", flush=True)
    nearest_m = {seq: math.inf for seq in targets}
    current, reached, photos = 0, [], 0

    def on_message(msg) -> None:
        nonlocal current, photos
        kind = msg.get_type()
        if kind == "MISSION_CURRENT":
            current = msg.seq
        elif kind == "MISSION_ITEM_REACHED":
            reached.append(msg.seq)
            if msg.seq in targets:
                print(f"reached waypoint {msg.seq} (nearest {nearest_m[msg.seq]:.2f} m)", flush=True)
        elif kind == "CAMERA_TRIGGER":
            photos += 1
        elif kind == "GLOBAL_POSITION_INT":
            here = latlon_to_ne(home[:2], msg.lat / 1e7, msg.lon / 1e7)
            for seq in {current, reached[-1] if reached else 0} & targets.keys():
                d = math.dist((*here, msg.relative_alt / 1e3), (*targets[seq], args.alt))
                nearest_m[seq] = min(nearest_m[seq], d)

    v.wait_disarmed(on_message, ["MISSION_CURRENT", "MISSION_ITEM_REACHED", "CAMERA_TRIGGER", "GLOBAL_POSITION_INT"])
    missing = sorted(set(targets) - set(reached))
    worst = max(nearest_m.values())
    print(f"waypoints reached: {len(targets) - len(missing)}/{len(targets)}; nearest approach worst "
          f"{worst:.2f} m, mean {sum(nearest_m.values()) / len(nearest_m):.2f} m (radius {args.radius:g} m); "
          f"photos: {photos}", flush=True)
    if missing:
        raise FlightFailed(f"waypoints never reached: {missing}")
    outside = {s: round(d, 2) for s, d in nearest_m.items() if d > args.radius}
    if outside:
        raise FlightFailed(f"waypoints reached only outside their acceptance radius: {outside}")
    if photos == 0:
        raise FlightFailed("no photo taken")
    print("survey complete", flush=True)


def main() -> int:
    ap = parser(__doc__.splitlines()[1])
    ap.add_argument("--lanes", type=int, default=20, help="number of lanes (legs)")
    ap.add_argument("--spacing", type=float, default=1.5, help="lane spacing, m")
    ap.add_argument("--alt", type=float, default=15.0, help="survey altitude above home, m")
    ap.add_argument("--radius", type=float, default=1.0, help="acceptance radius of every waypoint, m")
    ap.add_argument("--trigger", type=float, default=4.0, help="distance between photos, m")
    return run(fly, ap.parse_args())


if __name__ == "__main__":
    sys.exit(main())
