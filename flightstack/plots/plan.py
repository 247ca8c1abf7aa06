"""The plan a flight is drawn against: the mission's positions in the log's truth NED frame (origin at the
run's home), from a mission file (``.plan`` or ``QGC WPL 110``) beside the log or named by the caller, or
from the telemetry log: the last mission list that went over MAVLink (uploaded or downloaded) and was
acknowledged."""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightstack.frames import geodetic_to_ned
from flightstack.navigation.mission import (GLOBAL_FRAMES, NAV_COMMANDS, RELATIVE_FRAMES, Cmd, MissionItem,
                                            MissionType)
from flightstack.navigation.plan_files import read_mission_file

TLOG_FILE = "flight.tlog"                 # flightstack.mavlink.tlog.TLOG_FILE, without importing the endpoint
MISSION_FILE_SUFFIXES = (".plan", ".waypoints")


@dataclass(frozen=True, slots=True)
class PlanPoint:
    seq: int
    command: str               # e.g. "WAYPOINT", "TAKEOFF", "LAND"
    pos_ned_m: np.ndarray


@dataclass(frozen=True)
class Plan:
    points: tuple[PlanPoint, ...]
    source: str                # the file it came from

    @property
    def pos_ned_m(self) -> np.ndarray:
        """(N, 3) positions of the points, in flying order."""
        return np.array([p.pos_ned_m for p in self.points]).reshape(-1, 3)


def plan_points(items: Sequence[MissionItem], home: tuple[float, float, float]) -> tuple[PlanPoint, ...]:
    """Where the mission's navigation items (item 0, home, left out) take the vehicle, NED from ``home``;
    lat = lon = 0 means "where the vehicle is" (the point before, home for the first) and RTL flies home at
    the altitude it was at."""
    prev = np.zeros(3)
    points = []
    for it in items[1:]:
        if it.command not in NAV_COMMANDS or it.command == Cmd.NAV_DELAY:
            continue
        if it.command == Cmd.NAV_RETURN_TO_LAUNCH:
            pos = np.array([0.0, 0.0, prev[2]])
        elif it.frame in GLOBAL_FRAMES:
            up_m = it.z if it.frame in RELATIVE_FRAMES else it.z - home[2]
            ne = geodetic_to_ned(it.lat_deg, it.lon_deg, home[2], home)[:2] if it.has_latlon else prev[:2]
            pos = np.array([ne[0], ne[1], -up_m])
        else:
            continue
        points.append(PlanPoint(it.seq, Cmd(it.command).name.removeprefix("NAV_"), pos))
        prev = pos
    return tuple(points)


def mission_file_beside(folder: str | os.PathLike) -> Path | None:
    """The first (by name) ``.plan`` or ``.waypoints`` file in a log folder, if it holds one."""
    found = sorted(p for p in Path(folder).iterdir() if p.suffix in MISSION_FILE_SUFFIXES and p.is_file())
    return found[0] if found else None


def read_plan_file(path: str | os.PathLike, home: tuple[float, float, float]) -> Plan:
    """The mission of a ``.plan`` or ``QGC WPL 110`` file; raises PlanFileError (a ValueError)."""
    items = read_mission_file(path).get(MissionType.MISSION, [])
    return Plan(plan_points(items, home), str(path))


def tlog_mission(path: str | os.PathLike) -> list[MissionItem] | None:
    """The last mission list a telemetry log saw go over the link in full (MISSION_COUNT, every
    MISSION_ITEM_INT, then an accepting MISSION_ACK), in either direction; None if it holds none."""
    from pymavlink import mavutil
    log = mavutil.mavlink_connection(str(path), dialect="ardupilotmega")
    accepted: list[MissionItem] | None = None
    pending: list[MissionItem | None] | None = None
    try:
        while (msg := log.recv_match(type=["MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ACK"])) is not None:
            if getattr(msg, "mission_type", 0) != MissionType.MISSION:
                continue
            kind = msg.get_type()
            if kind == "MISSION_COUNT":
                pending = [None] * msg.count
            elif kind == "MISSION_ITEM_INT" and pending is not None and 0 <= msg.seq < len(pending):
                pending[msg.seq] = MissionItem(msg.seq, msg.frame, msg.command, msg.param1, msg.param2, msg.param3,
                                               msg.param4, msg.x, msg.y, msg.z, msg.autocontinue)
            elif kind == "MISSION_ACK" and msg.type == mavutil.mavlink.MAV_MISSION_ACCEPTED and \
                    pending is not None and all(it is not None for it in pending):
                accepted, pending = list(pending), None
    finally:
        log.close()
    return accepted


def find_plan(folder: str | os.PathLike, home: tuple[float, float, float],
              plan_file: str | os.PathLike | None = None) -> Plan | None:
    """The plan of a log folder: ``plan_file``, else a mission file in the folder, else the mission in its
    telemetry log; None when there is none. Raises PlanFileError for a mission file that cannot be read."""
    if plan_file is None:
        plan_file = mission_file_beside(folder)
    if plan_file is not None:
        return read_plan_file(plan_file, home)
    tlog = Path(folder) / TLOG_FILE
    items = tlog_mission(tlog) if tlog.is_file() else None
    return Plan(plan_points(items, home), str(tlog)) if items else None
