"""Mission files, read and written: ``QGC WPL 110`` text (MAVProxy's ``wp load``/``wp save``, Mission
Planner) and QGroundControl ``.plan`` JSON (mission, geofence and rally points).

The writers put down exactly what MISSION_ITEM_INT carries — latitude and longitude as the integer
degrees × 1e7 (7 decimals), params and altitude as the float32 they travel in (the shortest decimal that
reads back to the same float32) — so a file written here, uploaded, downloaded and written again comes
back byte for byte. What a vehicle does not store (a ``.plan``'s cruise and hover speeds, QGC's
``doJumpId``) is written from the items or from the writer's arguments. Mission item 0 is home (the
``.waypoints`` file's first line; ``plannedHomePosition`` in a ``.plan``).

Both formats are simple enough that a few lines beat a dependency on pymavlink's ``mavwp`` or MAVSDK's
importer, which would also pull MAVLink into the autopilot. Every reader error is a :class:`PlanFileError`
naming the file (and line or item) and what is wrong.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path

import numpy as np

from flightstack.navigation.mission import (DEG_E7, GLOBAL_FRAMES, RELATIVE_FRAMES, Cmd, Frame, MissionItem,
                                            MissionType, home_item, waypoint)

WPL_HEADER = "QGC WPL 110"
#: QGroundControl's MAV_AUTOPILOT (3: ArduPilot) and MAV_TYPE (2: quadrotor) for a plan written here
QGC_FIRMWARE_ARDUPILOT, QGC_VEHICLE_QUADROTOR = 3, 2
_POLYGON = {Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION: True, Cmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION: False}
_CIRCLE = {Cmd.NAV_FENCE_CIRCLE_INCLUSION: True, Cmd.NAV_FENCE_CIRCLE_EXCLUSION: False}


class PlanFileError(ValueError):
    """A mission file that cannot be read, or items that the format cannot hold."""


def _renumber(items: Sequence[MissionItem], mission_type: int) -> list[MissionItem]:
    return [replace(it, seq=i, mission_type=mission_type) for i, it in enumerate(items)]


def _f32(value: float) -> float:
    """The shortest decimal that reads back to ``value`` as a float32 (what MAVLink carries)."""
    if not math.isfinite(value):
        return value
    return float(np.format_float_positional(np.float32(value), unique=True, trim="-"))


def _deg(e7: int) -> float:
    return e7 / DEG_E7


# ---------------------------------------------------------------------------------------------- QGC WPL 110
def read_waypoints(path: str | os.PathLike) -> list[MissionItem]:
    """Items of a ``QGC WPL 110`` file (line 2 on: seq current frame command p1 p2 p3 p4 lat lon alt
    autocontinue, tab-separated; ``#`` comment lines skipped); the first item is home."""
    lines = Path(path).read_text().splitlines()
    if not lines or not lines[0].startswith(WPL_HEADER):
        raise PlanFileError(f"{path}: not a {WPL_HEADER} file (first line {lines[0][:40] if lines else ''!r})")
    items = []
    for lineno, line in enumerate(lines[1:], 2):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        f = line.split()
        if len(f) != 12:
            raise PlanFileError(f"{path}:{lineno}: expected 12 fields, got {len(f)}")
        try:
            frame, command = int(f[2]), int(f[3])
            p1, p2, p3, p4, x, y, z = (float(v) for v in f[4:11])
            autocontinue = int(f[11])
        except ValueError as exc:
            raise PlanFileError(f"{path}:{lineno}: {exc}") from None
        if frame in GLOBAL_FRAMES:
            x, y = x * DEG_E7, y * DEG_E7
        if not (math.isfinite(x) and math.isfinite(y)):
            raise PlanFileError(f"{path}:{lineno}: latitude and longitude must be numbers")
        items.append(MissionItem(len(items), frame, command, p1, p2, p3, p4, round(x), round(y), z, autocontinue))
    if not items:
        raise PlanFileError(f"{path}: no items (not even home)")
    return _renumber(items, MissionType.MISSION)


def _wpl_number(value: float) -> str:
    return f"{_f32(value):f}"


def format_waypoints(items: Sequence[MissionItem]) -> str:
    """The ``QGC WPL 110`` text of a mission (item 0 home, marked current as MAVProxy does): MAVProxy's
    layout, but 7 decimals of latitude and longitude (MISSION_ITEM_INT's resolution) instead of 6."""
    lines = [WPL_HEADER]
    for i, it in enumerate(items):
        x, y = (f"{_deg(it.x):.7f}", f"{_deg(it.y):.7f}") if it.frame in GLOBAL_FRAMES else (str(it.x), str(it.y))
        params = "\t".join(_wpl_number(p) for p in (it.param1, it.param2, it.param3, it.param4))
        lines.append(f"{i}\t{int(i == 0)}\t{it.frame}\t{it.command}\t{params}\t{x}\t{y}\t{_wpl_number(it.z)}\t"
                     f"{it.autocontinue}")
    return "\n".join(lines) + "\n"


def write_waypoints(path: str | os.PathLike, items: Sequence[MissionItem]) -> None:
    Path(path).write_text(format_waypoints(items))


# ---------------------------------------------------------------------------------------------- QGC .plan
def _plan_item(path, index: int, entry: Mapping) -> MissionItem:
    where = f"{path}: mission item {index + 1}"
    if entry.get("type") != "SimpleItem":
        raise PlanFileError(f"{where}: unsupported item type {entry.get('type')!r} (only SimpleItem; "
                            f"convert surveys and other complex items to waypoints in QGroundControl first)")
    try:
        params = [math.nan if v is None else float(v) for v in entry["params"]]
        frame, command = int(entry["frame"]), int(entry["command"])
        autocontinue = int(bool(entry.get("autoContinue", True)))
    except (KeyError, TypeError, ValueError) as exc:
        raise PlanFileError(f"{where}: {type(exc).__name__}: {exc}") from None
    if len(params) != 7:
        raise PlanFileError(f"{where}: expected 7 params, got {len(params)}")
    x, y = params[4], params[5]
    if frame in GLOBAL_FRAMES:
        x, y = x * DEG_E7, y * DEG_E7
    if not (math.isfinite(x) and math.isfinite(y)):
        raise PlanFileError(f"{where}: latitude and longitude must be numbers")
    return MissionItem(index + 1, frame, command, *params[:4], x=round(x), y=round(y), z=params[6],
                       autocontinue=autocontinue)


def _latlon(path, what: str, point) -> tuple[float, float]:
    try:
        lat, lon = float(point[0]), float(point[1])
    except (TypeError, ValueError, IndexError, KeyError):
        raise PlanFileError(f"{path}: {what}: expected [lat, lon, ...], got {point!r}") from None
    return lat, lon


def read_plan(path: str | os.PathLike) -> dict[MissionType, list[MissionItem]]:
    """Mission (with home, from ``plannedHomePosition``, at 0), fence and rally lists of a QGC ``.plan``.
    Only ``SimpleItem`` mission entries are read; complex items (surveys, …) are an error."""
    try:
        plan = json.loads(Path(path).read_text())
    except json.JSONDecodeError as exc:
        raise PlanFileError(f"{path}: not JSON ({exc})") from None
    if not isinstance(plan, dict) or plan.get("fileType") != "Plan":
        raise PlanFileError(f"{path}: not a QGroundControl plan (no \"fileType\": \"Plan\")")
    try:
        return _plan_lists(path, plan)
    except PlanFileError:
        raise
    except (AttributeError, KeyError, TypeError, ValueError) as exc:      # a list where a dict belongs, …
        raise PlanFileError(f"{path}: malformed plan ({type(exc).__name__}: {exc})") from None


def _plan_lists(path, plan: dict) -> dict[MissionType, list[MissionItem]]:
    mission = plan.get("mission", {})
    try:
        lat, lon, alt = (float(v) for v in mission["plannedHomePosition"])
    except (KeyError, TypeError, ValueError):
        raise PlanFileError(f"{path}: mission.plannedHomePosition must be [lat, lon, alt_amsl_m]") from None
    items = [home_item(lat, lon, alt)] + [_plan_item(path, i, e) for i, e in enumerate(mission.get("items", []))]
    fence: list[MissionItem] = []
    geofence = plan.get("geoFence", {})
    for poly in geofence.get("polygons", []):
        cmd = Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION if poly.get("inclusion", True) \
            else Cmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION
        vertices = [_latlon(path, "geoFence polygon vertex", p) for p in poly.get("polygon", [])]
        fence += [waypoint(0, la, lo, 0.0, cmd, Frame.GLOBAL, (len(vertices), 0.0, 0.0, 0.0)) for la, lo in vertices]
    for circle in geofence.get("circles", []):
        c = circle.get("circle", {})
        la, lo = _latlon(path, "geoFence circle center", c.get("center"))
        cmd = Cmd.NAV_FENCE_CIRCLE_INCLUSION if circle.get("inclusion", True) else Cmd.NAV_FENCE_CIRCLE_EXCLUSION
        fence.append(waypoint(0, la, lo, 0.0, cmd, Frame.GLOBAL, (float(c.get("radius", math.nan)), 0.0, 0.0, 0.0)))
    rally = []
    for p in plan.get("rallyPoints", {}).get("points", []):
        la, lo = _latlon(path, "rally point", p)
        if len(p) != 3:
            raise PlanFileError(f"{path}: rally point: expected [lat, lon, alt_m], got {p!r}")
        rally.append(waypoint(0, la, lo, float(p[2]), Cmd.NAV_RALLY_POINT, Frame.GLOBAL_RELATIVE_ALT,
                              (0.0, 0.0, 0.0, 0.0)))
    return {MissionType.MISSION: _renumber(items, MissionType.MISSION),
            MissionType.FENCE: _renumber(fence, MissionType.FENCE),
            MissionType.RALLY: _renumber(rally, MissionType.RALLY)}


def _json_number(value: float) -> float | int | None:
    """A float32-carried value as QGC writes numbers: whole ones without a fraction, NaN as null."""
    if math.isnan(value):
        return None
    return _plain(_f32(value))


def _plain(value: float) -> float | int:
    return int(value) if value.is_integer() and abs(value) < 2 ** 53 else value


def _json_item(it: MissionItem) -> dict:
    positional = it.frame in GLOBAL_FRAMES
    lat, lon = (_plain(_deg(it.x)), _plain(_deg(it.y))) if positional else (it.x, it.y)
    entry = {"type": "SimpleItem", "doJumpId": it.seq, "command": it.command, "frame": it.frame,
             "autoContinue": bool(it.autocontinue),
             "params": [*(_json_number(p) for p in (it.param1, it.param2, it.param3, it.param4)), lat, lon,
                        _json_number(it.z)]}
    if positional:
        entry |= {"AMSLAltAboveTerrain": None, "Altitude": _json_number(it.z),
                  "AltitudeMode": 1 if it.frame in RELATIVE_FRAMES else 2}     # QGC: relative, AMSL
    return entry


def _fence_json(fence: Sequence[MissionItem]) -> dict:
    polygons, circles, i = [], [], 0
    while i < len(fence):
        it = fence[i]
        if it.command in _CIRCLE:
            circles.append({"circle": {"center": [_plain(_deg(it.x)), _plain(_deg(it.y))],
                                       "radius": _json_number(it.param1)},
                            "inclusion": _CIRCLE[it.command], "version": 1})
            i += 1
        elif it.command in _POLYGON:
            n = int(it.param1)
            vertices = fence[i:i + n]
            if n < 3 or len(vertices) < n or any(v.command != it.command for v in vertices):
                raise PlanFileError(f"fence item {i}: a polygon of {n} vertices is not followed by {n - 1} more")
            polygons.append({"inclusion": _POLYGON[it.command], "version": 1,
                             "polygon": [[_plain(_deg(v.x)), _plain(_deg(v.y))] for v in vertices]})
            i += n
        else:
            raise PlanFileError(f"fence item {i}: command {it.command} has no place in a .plan geoFence")
    return {"circles": circles, "polygons": polygons, "version": 2}


def format_plan(lists: Mapping[int, Sequence[MissionItem]], cruise_speed_mps: float = 15.0,
                hover_speed_mps: float = 5.0, firmware_type: int = QGC_FIRMWARE_ARDUPILOT,
                vehicle_type: int = QGC_VEHICLE_QUADROTOR) -> str:
    """The ``.plan`` JSON of a mission (item 0 home, AMSL) and optional fence and rally lists: QGC's keys
    and 4-space indentation, keys sorted (as QGC's QJsonObject writes them)."""
    mission = list(lists.get(MissionType.MISSION, ()))
    if not mission:
        raise PlanFileError("a .plan needs a mission with at least its home item")
    home = mission[0]
    for it in lists.get(MissionType.RALLY, ()):
        if it.command != Cmd.NAV_RALLY_POINT or it.frame not in RELATIVE_FRAMES:
            raise PlanFileError(f"rally item {it.seq}: a .plan holds rally points above home only")
    plan = {
        "fileType": "Plan", "groundStation": "QGroundControl", "version": 1,
        "mission": {"cruiseSpeed": _plain(float(cruise_speed_mps)), "firmwareType": firmware_type,
                    "hoverSpeed": _plain(float(hover_speed_mps)), "vehicleType": vehicle_type, "version": 2,
                    "plannedHomePosition": [_plain(_deg(home.x)), _plain(_deg(home.y)), _json_number(home.z)],
                    "items": [_json_item(it) for it in mission[1:]]},
        "geoFence": _fence_json(list(lists.get(MissionType.FENCE, ()))),
        "rallyPoints": {"points": [[_plain(_deg(it.x)), _plain(_deg(it.y)), _json_number(it.z)]
                                   for it in lists.get(MissionType.RALLY, ())], "version": 2},
    }
    return json.dumps(plan, indent=4, sort_keys=True, allow_nan=False) + "\n"


def write_plan(path: str | os.PathLike, lists: Mapping[int, Sequence[MissionItem]], **options) -> None:
    Path(path).write_text(format_plan(lists, **options))


# ---------------------------------------------------------------------------------------------- either
def read_mission_file(path: str | os.PathLike) -> dict[MissionType, list[MissionItem]]:
    """The lists in a ``.plan`` or ``QGC WPL 110`` file (by its first bytes: ``{`` is a plan)."""
    try:
        head = Path(path).read_text()[:64].lstrip()
    except (OSError, UnicodeDecodeError) as exc:
        raise PlanFileError(f"{path}: {exc}") from None
    if head.startswith("{"):
        return read_plan(path)
    return {MissionType.MISSION: read_waypoints(path)}
