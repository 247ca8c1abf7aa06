#!/usr/bin/env python3
"""Upload a mission file over MAVLink, fly it in AUTO and wait for the vehicle to land.

    flightstack sitl --vehicle quad --speedup 5 &
    python3 missions/fly_mission.py missions/square.waypoints        # or a QGroundControl .plan

A plain pymavlink client — it works the same against ArduCopter SITL. A ``.plan``'s fence and rally
points are uploaded too. Exits 0 once the mission was flown to its end and the vehicle disarmed on the
ground; 1 on a refusal or a timeout (wall seconds); 2 for a file that cannot be read.
"""

from __future__ import annotations

import sys

from vehicle_link import MAV, FlightFailed, Vehicle, parser, run

from flightstack.mavlink import mission_client
from flightstack.navigation.mission import MissionType
from flightstack.navigation.plan_files import PlanFileError, read_mission_file


def fly(args) -> None:
    lists = read_mission_file(args.mission)
    mission = lists[MissionType.MISSION]
    v = Vehicle(args.connect, args.timeout)
    print(f"vehicle {v.conn.target_system}: {len(mission)} items from {args.mission}", flush=True)
    for mission_type, items in lists.items():
        mission_client.upload(v.conn, items, mission_type)
    v.arm("GUIDED")
    if v.command(MAV.MAV_CMD_MISSION_START, 0, 0) != 0:
        raise FlightFailed("mission start refused")
    last = len(mission) - 1
    v.wait_disarmed(lambda m: print(f"reached item {m.seq}/{last}", flush=True), ["MISSION_ITEM_REACHED"])


def main() -> int:
    ap = parser(__doc__.splitlines()[1])
    ap.add_argument("mission", help=".plan or QGC WPL 110 file (item 0 = home)")
    args = ap.parse_args()
    try:
        read_mission_file(args.mission)
    except PlanFileError as exc:
        print(f"FAILED: {exc}", file=sys.stderr)
        return 2
    return run(fly, args)


if __name__ == "__main__":
    sys.exit(main())
