"""Mission items, their validation, and the on-board store of the three plan types (mission, fence, rally).

Items are kept exactly as MAVLink's MISSION_ITEM_INT carries them (``x``/``y`` integer degrees × 1e7 in
global frames), so a download returns what was uploaded. Enumerations use MAVLink's numbering so the
MAVLink edge maps 1:1, as :mod:`flightstack.command_result` does for MAV_RESULT.

As in ArduPilot, sequence 0 of the *mission* type is the home position: whatever a ground station uploads
there is kept only as a placeholder (ArduPilot ignores it too) and a download reports the current home
instead. Fence and rally lists have no such slot. A list is replaced only once every item of the new one
has been checked (:meth:`MissionStore.replace`); a rejected upload leaves the old list in place.

Mission files (``QGC WPL 110``, QGroundControl ``.plan``) are read and written by
:mod:`flightstack.navigation.plan_files`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from enum import IntEnum


class MissionType(IntEnum):
    """MAV_MISSION_TYPE."""
    MISSION = 0
    FENCE = 1
    RALLY = 2
    ALL = 255


class MissionResult(IntEnum):
    """MAV_MISSION_RESULT."""
    ACCEPTED = 0
    ERROR = 1
    UNSUPPORTED_FRAME = 2
    UNSUPPORTED = 3
    NO_SPACE = 4
    INVALID = 5
    INVALID_PARAM1 = 6
    INVALID_PARAM2 = 7
    INVALID_PARAM3 = 8
    INVALID_PARAM4 = 9
    INVALID_PARAM5_X = 10
    INVALID_PARAM6_Y = 11
    INVALID_PARAM7 = 12
    INVALID_SEQUENCE = 13
    DENIED = 14
    OPERATION_CANCELLED = 15


class Frame(IntEnum):
    """The MAV_FRAME values a mission item may use here."""
    GLOBAL = 0                    # altitude above mean sea level
    MISSION = 2                   # no position (DO_ commands)
    GLOBAL_RELATIVE_ALT = 3       # altitude above home
    GLOBAL_INT = 5
    GLOBAL_RELATIVE_ALT_INT = 6


class Cmd(IntEnum):
    """The MAV_CMD values supported in plans."""
    NAV_WAYPOINT = 16
    NAV_LOITER_UNLIM = 17
    NAV_LOITER_TURNS = 18
    NAV_LOITER_TIME = 19
    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    NAV_LOITER_TO_ALT = 31
    NAV_DELAY = 93
    DO_JUMP = 177
    DO_CHANGE_SPEED = 178
    DO_SET_HOME = 179
    DO_LAND_START = 189
    DO_SET_CAM_TRIGG_DIST = 206
    NAV_FENCE_RETURN_POINT = 5000
    NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
    NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5002
    NAV_FENCE_CIRCLE_INCLUSION = 5003
    NAV_FENCE_CIRCLE_EXCLUSION = 5004
    NAV_RALLY_POINT = 5100


GLOBAL_FRAMES = frozenset({Frame.GLOBAL, Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL_INT, Frame.GLOBAL_RELATIVE_ALT_INT})
RELATIVE_FRAMES = frozenset({Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL_RELATIVE_ALT_INT})
#: commands that move the vehicle (executed one at a time); the others act instantly when reached
NAV_COMMANDS = frozenset({Cmd.NAV_WAYPOINT, Cmd.NAV_LOITER_UNLIM, Cmd.NAV_LOITER_TURNS, Cmd.NAV_LOITER_TIME,
                          Cmd.NAV_RETURN_TO_LAUNCH, Cmd.NAV_LAND, Cmd.NAV_TAKEOFF, Cmd.NAV_LOITER_TO_ALT,
                          Cmd.NAV_DELAY})
DO_COMMANDS = frozenset({Cmd.DO_JUMP, Cmd.DO_CHANGE_SPEED, Cmd.DO_SET_HOME, Cmd.DO_LAND_START,
                         Cmd.DO_SET_CAM_TRIGG_DIST})
#: the mission commands a multicopter flies (a store for another vehicle is given its own set)
COPTER_MISSION_COMMANDS = (NAV_COMMANDS | DO_COMMANDS) - {Cmd.NAV_LOITER_TURNS, Cmd.NAV_LOITER_TO_ALT,
                                                          Cmd.DO_LAND_START}
#: commands without a position, accepted in any frame (QGC and MAVSDK send RTL in MAV_FRAME_MISSION)
POSITIONLESS = frozenset({Cmd.NAV_RETURN_TO_LAUNCH, Cmd.NAV_DELAY}) | DO_COMMANDS
COMMANDS: dict[MissionType, frozenset[Cmd]] = {
    MissionType.MISSION: COPTER_MISSION_COMMANDS,
    MissionType.FENCE: frozenset({Cmd.NAV_FENCE_RETURN_POINT, Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                                  Cmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION, Cmd.NAV_FENCE_CIRCLE_INCLUSION,
                                  Cmd.NAV_FENCE_CIRCLE_EXCLUSION}),
    MissionType.RALLY: frozenset({Cmd.NAV_RALLY_POINT}),
}
#: storage limits, home included for the mission type
CAPACITY: dict[MissionType, int] = {MissionType.MISSION: 1000, MissionType.FENCE: 200, MissionType.RALLY: 50}
MAX_SPEED_MPS = 30.0
DEG_E7 = 1e7


@dataclass(frozen=True, slots=True)
class MissionItem:
    """One MISSION_ITEM_INT: for global frames ``x``/``y`` are latitude/longitude in degrees × 1e7 and
    ``z`` the altitude in metres (above home in the relative frames, above mean sea level otherwise)."""
    seq: int
    frame: int
    command: int
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    autocontinue: int = 1
    mission_type: int = MissionType.MISSION

    @property
    def lat_deg(self) -> float:
        return self.x / DEG_E7

    @property
    def lon_deg(self) -> float:
        return self.y / DEG_E7

    @property
    def has_latlon(self) -> bool:
        """False where lat = lon = 0, which ArduPilot reads as "here" (the current or previous position)."""
        return self.x != 0 or self.y != 0


def waypoint(seq: int, lat_deg: float, lon_deg: float, alt_m: float, command: int = Cmd.NAV_WAYPOINT,
             frame: int = Frame.GLOBAL_RELATIVE_ALT_INT, params: Sequence[float] = (0.0, 0.0, 0.0, math.nan),
             mission_type: int = MissionType.MISSION) -> MissionItem:
    """A positional item from degrees (``params`` are param1…param4)."""
    return MissionItem(seq, frame, command, *params, x=round(lat_deg * DEG_E7), y=round(lon_deg * DEG_E7),
                       z=alt_m, mission_type=mission_type)


def command_item(seq: int, command: int, params: Sequence[float] = (0.0, 0.0, 0.0, 0.0)) -> MissionItem:
    """A DO_ item (frame MISSION, no position)."""
    return MissionItem(seq, Frame.MISSION, command, *params)


def home_item(lat_deg: float, lon_deg: float, alt_amsl_m: float) -> MissionItem:
    """Mission item 0 as ArduPilot reports it: a waypoint at home, altitude above mean sea level."""
    return waypoint(0, lat_deg, lon_deg, alt_amsl_m, frame=Frame.GLOBAL, params=(0.0, 0.0, 0.0, 0.0))


# ---------------------------------------------------------------------------------------------- checks
def _is_int(value: float) -> bool:
    return math.isfinite(value) and value == round(value)


def check_item(item: MissionItem, mission_type: int, count: int,
               mission_commands: frozenset[Cmd] = COPTER_MISSION_COMMANDS) -> MissionResult:
    """Why ``item`` (of a list of ``count`` items of ``mission_type``) cannot be stored, or ACCEPTED;
    ``mission_commands``: what the vehicle flies in a mission."""
    try:
        cmd = Cmd(item.command)
    except ValueError:
        return MissionResult.UNSUPPORTED
    mission_type = MissionType(mission_type)
    allowed = mission_commands if mission_type is MissionType.MISSION else COMMANDS.get(mission_type, ())
    if cmd not in allowed:
        return MissionResult.UNSUPPORTED
    if cmd not in POSITIONLESS:
        result = _check_position(item)
        if result is not MissionResult.ACCEPTED:
            return result
    elif item.frame not in GLOBAL_FRAMES | {Frame.MISSION}:
        return MissionResult.UNSUPPORTED_FRAME
    return _check_params(cmd, item, count)


def _check_position(item: MissionItem) -> MissionResult:
    if item.frame not in GLOBAL_FRAMES:
        return MissionResult.UNSUPPORTED_FRAME
    if abs(item.x) > 90 * DEG_E7:
        return MissionResult.INVALID_PARAM5_X
    if abs(item.y) > 180 * DEG_E7:
        return MissionResult.INVALID_PARAM6_Y
    if not math.isfinite(item.z):
        return MissionResult.INVALID_PARAM7
    return MissionResult.ACCEPTED


def _check_params(cmd: Cmd, item: MissionItem, count: int) -> MissionResult:
    p1, p2, p4 = item.param1, item.param2, item.param4
    if cmd in (Cmd.NAV_WAYPOINT, Cmd.NAV_LOITER_TIME, Cmd.NAV_DELAY):
        if not (math.isfinite(p1) and p1 >= 0):
            return MissionResult.INVALID_PARAM1          # hold / loiter / delay time, s
    if cmd is Cmd.NAV_WAYPOINT and not (math.isfinite(p2) and p2 >= 0):
        return MissionResult.INVALID_PARAM2              # acceptance radius, m
    if cmd in (Cmd.NAV_WAYPOINT, Cmd.NAV_LOITER_UNLIM, Cmd.NAV_LOITER_TIME, Cmd.NAV_LAND, Cmd.NAV_TAKEOFF):
        if math.isinf(p4):
            return MissionResult.INVALID_PARAM4          # yaw, deg (NaN: keep heading)
    if cmd is Cmd.DO_JUMP:
        if not (_is_int(p1) and 1 <= p1 < count and p1 != item.seq):
            return MissionResult.INVALID_PARAM1          # target: an existing item other than home and itself
        if not (_is_int(p2) and p2 >= -1):
            return MissionResult.INVALID_PARAM2          # repeat count, -1 for ever
    if cmd is Cmd.DO_CHANGE_SPEED:
        if not (_is_int(p1) and 0 <= p1 <= 3):
            return MissionResult.INVALID_PARAM1          # speed type: air, ground, climb, descent
        if not (p2 == -1 or (math.isfinite(p2) and 0 < p2 <= MAX_SPEED_MPS)):
            return MissionResult.INVALID_PARAM2          # m/s, -1 no change
    if cmd is Cmd.DO_SET_HOME:
        if p1 not in (0.0, 1.0):
            return MissionResult.INVALID_PARAM1          # 1: here, 0: the given location
        if p1 == 0.0:
            return _check_position(item)
    if cmd is Cmd.DO_SET_CAM_TRIGG_DIST:
        if not (math.isfinite(p1) and p1 >= 0):
            return MissionResult.INVALID_PARAM1          # distance between photos, m (0 stops)
        if item.param3 not in (0.0, 1.0):
            return MissionResult.INVALID_PARAM3          # 1: take one photo at once
    if cmd in (Cmd.NAV_FENCE_CIRCLE_INCLUSION, Cmd.NAV_FENCE_CIRCLE_EXCLUSION):
        if not (math.isfinite(p1) and p1 > 0):
            return MissionResult.INVALID_PARAM1          # radius, m
    if cmd in (Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION, Cmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION):
        if not (_is_int(p1) and p1 >= 3):
            return MissionResult.INVALID_PARAM1          # vertex count of the polygon
    return MissionResult.ACCEPTED


def check_list(items: Sequence[MissionItem], mission_type: int,
               mission_commands: frozenset[Cmd] = COPTER_MISSION_COMMANDS) -> tuple[MissionResult, int]:
    """(result, index of the first bad item or -1) for a whole list about to replace the stored one."""
    mission_type = MissionType(mission_type)
    if len(items) > CAPACITY[mission_type]:
        return MissionResult.NO_SPACE, -1
    first = 1 if mission_type is MissionType.MISSION else 0     # item 0 of a mission is the home slot
    for i, item in enumerate(items):
        if item.seq != i:
            return MissionResult.INVALID_SEQUENCE, i
        if item.mission_type != mission_type:
            return MissionResult.ERROR, i
        if i >= first:
            result = check_item(item, mission_type, len(items), mission_commands)
            if result is not MissionResult.ACCEPTED:
                return result, i
    return MissionResult.ACCEPTED, -1


# ---------------------------------------------------------------------------------------------- store
class MissionStore:
    """The vehicle's three plan lists. Each list is an immutable tuple swapped whole, so a reader on
    another thread always sees a complete list; :meth:`version` changes with every replacement."""

    def __init__(self, mission_commands: frozenset[Cmd] = COPTER_MISSION_COMMANDS) -> None:
        self.mission_commands = mission_commands
        self._lists: dict[MissionType, tuple[MissionItem, ...]] = {t: () for t in CAPACITY}
        self._versions: dict[MissionType, int] = {t: 0 for t in CAPACITY}

    def items(self, mission_type: int = MissionType.MISSION) -> tuple[MissionItem, ...]:
        return self._lists[MissionType(mission_type)]

    def count(self, mission_type: int = MissionType.MISSION) -> int:
        return len(self._lists[MissionType(mission_type)])

    def version(self, mission_type: int = MissionType.MISSION) -> int:
        return self._versions[MissionType(mission_type)]

    def replace(self, mission_type: int, items: Sequence[MissionItem]) -> tuple[MissionResult, int]:
        """Store ``items`` if every one passes :func:`check_list`; otherwise keep the old list.
        Returns (result, index of the offending item or -1)."""
        result, index = check_list(items, mission_type, self.mission_commands)
        if result is MissionResult.ACCEPTED:
            self._set(MissionType(mission_type), tuple(items))
        return result, index

    def clear(self, mission_type: int = MissionType.MISSION) -> None:
        types = CAPACITY if mission_type == MissionType.ALL else (MissionType(mission_type),)
        for t in types:
            self._set(t, ())

    def _set(self, mission_type: MissionType, items: tuple[MissionItem, ...]) -> None:
        self._lists[mission_type] = items
        self._versions[mission_type] += 1
