"""``flightstack mission upload|download|show FILE [--connect URL]``: plan files to and from a vehicle.

FILE is a QGroundControl ``.plan`` (mission, geofence and rally points) or a ``QGC WPL 110`` file
(MAVProxy's ``.waypoints``: the mission only), told apart by its contents on upload and show, by its
extension on download. A ground-station tool on pymavlink (:mod:`flightstack.mavlink.mission_client`):
it works with any MAVLink vehicle, and does not import the simulator.

Exit codes: 0 done; 1 the vehicle refused, or none answered; 2 a file that cannot be read or written.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Sequence

from flightstack.navigation.mission import GLOBAL_FRAMES, Cmd, Frame, MissionItem, MissionType
from flightstack.navigation.plan_files import PlanFileError, format_plan, format_waypoints, read_mission_file

DEFAULT_CONNECT = "udpin:127.0.0.1:14550"      # where `flightstack sitl` (and ArduPilot SITL) send by default
PLAN_TYPES = (MissionType.MISSION, MissionType.FENCE, MissionType.RALLY)


def add_parser(sub) -> None:
    m = sub.add_parser("mission", help="upload, download or show a mission file (.plan or QGC WPL 110)")
    m.add_argument("action", choices=("upload", "download", "show"),
                   help="upload FILE to the vehicle, download the vehicle's plan into FILE, or print FILE")
    m.add_argument("file", metavar="FILE", help=".plan (mission, fence, rally) or .waypoints (QGC WPL 110)")
    m.add_argument("--connect", default=DEFAULT_CONNECT, metavar="URL",
                   help=f"pymavlink connection to the vehicle (default {DEFAULT_CONNECT})")
    m.add_argument("--timeout", type=float, default=10.0, metavar="S",
                   help="seconds to wait for the vehicle's heartbeat (default 10)")


def run_mission(args: argparse.Namespace) -> int:
    try:
        if args.action == "show":
            print(describe(read_mission_file(args.file)), end="")
            return 0
        if args.action == "upload":
            lists = read_mission_file(args.file)
        elif not args.file.endswith((".plan", ".waypoints", ".txt")):
            raise PlanFileError(f"{args.file}: name it .plan (QGroundControl) or .waypoints (QGC WPL 110)")
    except (PlanFileError, OSError) as exc:
        print(f"flightstack mission: {exc}", file=sys.stderr)
        return 2
    from flightstack.mavlink import mission_client as client    # pymavlink only where a vehicle is needed
    try:
        conn = client.connect(args.connect, args.timeout)
    except client.MissionClientError as exc:
        print(f"flightstack mission: {exc}", file=sys.stderr)
        return 1
    try:
        if args.action == "upload":
            return _upload(client, conn, lists, args.file)
        return _download(client, conn, args.file)
    except client.MissionClientError as exc:
        print(f"flightstack mission: {exc}", file=sys.stderr)
        return 1
    finally:
        conn.close()


def _upload(client, conn, lists: dict[MissionType, list[MissionItem]], path: str) -> int:
    for mission_type, items in lists.items():
        client.upload(conn, items, mission_type)
        print(f"uploaded {len(items)} {mission_type.name.lower()} items from {path}")
    return 0


def _download(client, conn, path: str) -> int:
    plan = path.endswith(".plan")
    lists = {t: client.download(conn, t) for t in (PLAN_TYPES if plan else (MissionType.MISSION,))}
    try:
        text = format_plan(lists) if plan else format_waypoints(lists[MissionType.MISSION])
        with open(path, "w") as f:
            f.write(text)
    except (PlanFileError, OSError) as exc:
        print(f"flightstack mission: {exc}", file=sys.stderr)
        return 2
    counts = ", ".join(f"{len(items)} {t.name.lower()}" for t, items in lists.items())
    print(f"downloaded {counts} items into {path}")
    return 0


def _name(enum, value: int) -> str:
    return enum(value).name if value in enum._value2member_map_ else str(value)


def _params(it: MissionItem) -> str:
    return " ".join("-" if math.isnan(p) else f"{p:g}" for p in (it.param1, it.param2, it.param3, it.param4))


def describe(lists: dict[MissionType, Sequence[MissionItem]]) -> str:
    """One line per item: seq, command, frame, params 1-4, position."""
    out = []
    for mission_type, items in lists.items():
        out.append(f"{mission_type.name.lower()}: {len(items)} items" + (" (item 0: home)" if
                                                                           mission_type is MissionType.MISSION and items else ""))
        for it in items:
            where = (f"{it.lat_deg:.7f} {it.lon_deg:.7f} {it.z:g} m" + (" AMSL" if it.frame in (Frame.GLOBAL,
                     Frame.GLOBAL_INT) else " above home")) if it.frame in GLOBAL_FRAMES else ""
            out.append(f"  {it.seq:4d} {_name(Cmd, it.command):34s} {_name(Frame, it.frame):23s} "
                       f"params {_params(it):24s} {where}".rstrip())
    return "\n".join(out) + "\n"
