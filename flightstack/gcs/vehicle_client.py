"""A ground station's hold on one MAVLink vehicle over pymavlink: the connection (a GCS heartbeat each wall
second), commands, modes, arming, parameters, missions, and waits for altitude, mode and the landing.

What the scripts in ``missions/`` and the ``sitl_vehicle`` pytest fixture fly with; it speaks plain MAVLink,
so it flies ArduCopter/ArduPlane SITL the same way. Every wait is in wall seconds, bounded by the wait's own
``timeout_s`` and by the client's overall deadline; every flight figure is in the vehicle's own time, so a
scenario behaves the same at any ``--speedup``. A wait that runs out raises :class:`FlightFailed` (an
AssertionError: in a test it reads as the failed check it is) saying what it waited for and what it last saw.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence

import numpy as np
from pymavlink import mavutil

from flightstack.frames import geodetic_to_ned, ned_to_geodetic
from flightstack.mavlink import mission_client
from flightstack.navigation.mission import MissionItem, MissionType
from flightstack.navigation.plan_files import read_mission_file

MAV = mavutil.mavlink


class FlightFailed(AssertionError):
    """The flight did not go as the script or test meant; the message says why."""


def ne_to_latlon(home_deg: tuple[float, float], north_m: float, east_m: float) -> tuple[float, float]:
    """Latitude and longitude, degrees, ``north_m``/``east_m`` from ``home_deg``: the autopilot's own
    local-tangent-plane conversion (:func:`flightstack.frames.ned_to_geodetic`, at sea level)."""
    lat, lon, _ = ned_to_geodetic(np.array([north_m, east_m, 0.0]), (*home_deg, 0.0))
    return lat, lon


def latlon_to_ne(home_deg: tuple[float, float], lat_deg: float, lon_deg: float) -> tuple[float, float]:
    """North and east metres of a point from ``home_deg`` (:func:`flightstack.frames.geodetic_to_ned`)."""
    north, east, _ = geodetic_to_ned(lat_deg, lon_deg, 0.0, (*home_deg, 0.0))
    return float(north), float(east)


class Vehicle:
    """A connected vehicle; :meth:`recv` keeps the GCS heartbeat going while a caller waits.

    ``link`` is a pymavlink URL, or a connection already open (e.g. ``udpin:127.0.0.1:0``, whose port was
    handed to the SITL) on which the vehicle's first heartbeat is awaited, for ``connect_timeout_s`` or while
    ``alive()``. ``timeout_s`` bounds everything this client does, in wall seconds."""

    def __init__(self, link: str | mavutil.mavfile, timeout_s: float, connect_timeout_s: float = 30.0,
                 alive: Callable[[], bool] = lambda: True):
        self.timeout_s = timeout_s
        self.deadline = time.monotonic() + timeout_s
        connect_s = min(timeout_s, connect_timeout_s)
        if isinstance(link, str):
            self.conn = mission_client.connect(link, connect_s)
        else:
            self.conn = mission_client.await_vehicle(link, connect_s, alive)
        self._beat_s = time.monotonic()
        self.position = None            # the latest GLOBAL_POSITION_INT
        self.heartbeat = None           # the vehicle's latest HEARTBEAT
        self.log: Callable[[str], None] = lambda text: print(text, flush=True)   # what the client says it does

    def close(self) -> None:
        self.conn.close()

    def left_s(self) -> float:
        left = self.deadline - time.monotonic()
        if left <= 0:
            raise FlightFailed(f"timed out: the client's {self.timeout_s:g} s wall-clock limit ran out")
        return left

    def recv(self, types: Sequence[str], timeout_s: float = 0.5):
        """The next message of ``types`` within ``timeout_s`` (or None); vehicle STATUSTEXTs are logged."""
        if time.monotonic() - self._beat_s >= mission_client.HEARTBEAT_PERIOD_S:
            mission_client.send_heartbeat(self.conn)
            self._beat_s = time.monotonic()
        msg = self.conn.recv_match(type=[*types, "STATUSTEXT", "GLOBAL_POSITION_INT", "HEARTBEAT"], blocking=True,
                                   timeout=min(timeout_s, 0.5))
        if msg is None or msg.get_srcSystem() != self.conn.target_system:
            return None
        kind = msg.get_type()
        if kind == "GLOBAL_POSITION_INT":
            self.position = msg
        elif kind == "HEARTBEAT" and self._own(msg):
            self.heartbeat = msg
        elif kind == "STATUSTEXT":
            self.log(f"  vehicle: {msg.text}")
        return msg if kind in types else None

    def wait(self, types: Sequence[str], condition: Callable[[object], bool] = lambda m: True,
             timeout_s: float | None = None, what: str = "", last: Callable[[], str] = lambda: ""):
        """The first message of ``types`` that ``condition`` accepts; FlightFailed after ``timeout_s`` naming
        ``what`` was awaited and, if given, ``last()`` (what was last seen)."""
        wait_s = self.left_s() if timeout_s is None else min(timeout_s, self.left_s())
        end = time.monotonic() + wait_s
        while time.monotonic() < end:
            msg = self.recv(types, end - time.monotonic())
            if msg is not None and condition(msg):
                return msg
        seen = last()
        raise FlightFailed(f"timed out after {wait_s:.0f} s waiting for {what or ' / '.join(types)}"
                           + (f" (last: {seen})" if seen else ""))

    def pause(self, seconds: float) -> None:
        """Wait ``seconds`` (wall), still heartbeating."""
        end = time.monotonic() + seconds
        while (left := end - time.monotonic()) > 0:
            self.left_s()
            self.recv((), left)

    def command(self, cmd: int, *params: float, timeout_s: float = 3.0) -> int:
        """COMMAND_LONG; the COMMAND_ACK result (-1: no answer)."""
        self.conn.mav.command_long_send(self.conn.target_system, self.conn.target_component, cmd, 0,
                                        *(list(params) + [0.0] * 7)[:7])
        try:
            return self.wait(["COMMAND_ACK"], lambda m: m.command == cmd, timeout_s).result
        except FlightFailed:
            if self.left_s() <= 0:
                raise
            return -1

    # ------------------------------------------------------------------ modes, arming, parameters
    def _own(self, heartbeat) -> bool:
        """Whether ``heartbeat`` is the autopilot's (not another component's of the same system)."""
        return heartbeat.get_srcComponent() == self.conn.target_component

    def mode(self) -> str:
        """The flight mode of the latest heartbeat ("" before one)."""
        return "" if self.heartbeat is None else mavutil.mode_string_v10(self.heartbeat)

    def armed(self) -> bool:
        return self.heartbeat is not None and bool(self.heartbeat.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED)

    def set_mode(self, name: str) -> int:
        return self.command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                            self.conn.mode_mapping()[name])

    def wait_mode(self, name: str, timeout_s: float = 30.0) -> None:
        """Until the vehicle's heartbeat reports mode ``name`` (ArduPilot's names: GUIDED, AUTO, LAND, …)."""
        self.wait(["HEARTBEAT"], lambda m: self._own(m) and mavutil.mode_string_v10(m) == name, timeout_s,
                  f"mode {name}", self.mode)

    def arm(self, mode: str | None = "GUIDED", timeout_s: float | None = None) -> None:
        """Switch to ``mode`` (None: stay) and arm, retrying until the estimator and pre-arm checks let it."""
        self.log(f"waiting for the vehicle to be ready, then {mode + ' and ' if mode else ''}arm")
        limit_s = self.left_s() if timeout_s is None else timeout_s
        end = time.monotonic() + limit_s
        while (mode is not None and self.set_mode(mode) != 0) or \
                self.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) != 0:
            if time.monotonic() >= end:
                raise FlightFailed(f"not armable within {limit_s:.0f} s (mode {self.mode() or '?'})")
            self.pause(1.0)
        self.wait(["HEARTBEAT"], lambda m: self._own(m) and m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED, 5.0,
                  "a heartbeat saying armed")
        self.log("armed")

    def take_off(self, alt_m: float, position_rate_hz: float = 10.0, timeout_s: float | None = None) -> object:
        """LOCAL_POSITION_NED at ``position_rate_hz``, GUIDED, arm, NAV_TAKEOFF to ``alt_m`` above home; the
        first LOCAL_POSITION_NED once there."""
        self.command(MAV.MAV_CMD_SET_MESSAGE_INTERVAL, MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e6 / position_rate_hz)
        self.arm("GUIDED", timeout_s)
        if self.command(MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, alt_m) != 0:
            raise FlightFailed("takeoff refused")
        self.log(f"taking off to {alt_m:g} m")
        self.wait_altitude(alt_m - 0.3, timeout_s=timeout_s)
        return self.wait(["LOCAL_POSITION_NED"])

    def land(self) -> None:
        if self.set_mode("LAND") != 0:
            raise FlightFailed("LAND refused")

    def set_param(self, name: str, value: float, timeout_s: float = 5.0) -> float:
        """PARAM_SET ``name`` (resent each second) until the vehicle echoes it; the value it took."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.conn.mav.param_set_send(self.conn.target_system, self.conn.target_component, name.encode(),
                                         float(value), MAV.MAV_PARAM_TYPE_REAL32)
            try:
                return self.wait(["PARAM_VALUE"], lambda m: m.param_id == name, min(1.0, end - time.monotonic()),
                                 f"PARAM_VALUE {name}").param_value
            except FlightFailed:
                self.left_s()
        raise FlightFailed(f"no PARAM_VALUE echo for {name} within {timeout_s:g} s (unknown name?)")

    def get_param(self, name: str, timeout_s: float = 5.0) -> float:
        self.conn.mav.param_request_read_send(self.conn.target_system, self.conn.target_component, name.encode(), -1)
        return self.wait(["PARAM_VALUE"], lambda m: m.param_id == name, timeout_s, f"PARAM_VALUE {name}").param_value

    # ------------------------------------------------------------------ position and missions
    def home(self) -> tuple[float, float, float]:
        """The vehicle's home: latitude, longitude (degrees), altitude AMSL (m), once it has one."""
        while True:
            self.conn.mav.command_long_send(self.conn.target_system, self.conn.target_component,
                                            MAV.MAV_CMD_REQUEST_MESSAGE, 0, MAV.MAVLINK_MSG_ID_HOME_POSITION,
                                            0, 0, 0, 0, 0, 0)
            try:
                msg = self.wait(["HOME_POSITION"], timeout_s=1.0)
            except FlightFailed:
                self.left_s()
                continue
            return msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1e3

    def relative_alt_m(self) -> float:
        return -math.inf if self.position is None else self.position.relative_alt / 1e3

    def wait_altitude(self, min_m: float, max_m: float = math.inf, timeout_s: float | None = 60.0) -> float:
        """Until the height above home (GLOBAL_POSITION_INT.relative_alt) is within [``min_m``, ``max_m``];
        that height."""
        msg = self.wait(["GLOBAL_POSITION_INT"], lambda m: min_m <= m.relative_alt / 1e3 <= max_m, timeout_s,
                        f"a height of {min_m:g}..{max_m:g} m", lambda: f"{self.relative_alt_m():.2f} m")
        return msg.relative_alt / 1e3

    def upload(self, items: Sequence[MissionItem]) -> None:
        mission_client.upload(self.conn, items)
        self.log(f"uploaded {len(items)} mission items (item 0: home)")

    def upload_mission(self, mission: Sequence[MissionItem] | str | os.PathLike) -> list[MissionItem]:
        """Upload a mission (item 0: home), or every list (mission, fence, rally) of a ``.plan`` /
        ``.waypoints`` file; the mission's items."""
        if isinstance(mission, (str, os.PathLike)):
            lists = read_mission_file(mission)
            for mission_type, items in lists.items():
                mission_client.upload(self.conn, items, mission_type)
            mission = lists[MissionType.MISSION]
            self.log(f"uploaded {len(mission)} mission items from {mission}")
        else:
            self.upload(mission)
        return list(mission)

    def fly_mission(self, mission: Sequence[MissionItem] | str | os.PathLike | None = None,
                    arm_mode: str | None = "GUIDED", timeout_s: float | None = None) -> list[int]:
        """Upload ``mission`` (None: the one on board), arm (in ``arm_mode``; a plane: None), start it and wait
        for the landing; the sequence numbers of the items reached, in order."""
        if mission is not None:
            self.upload_mission(mission)
        self.arm(arm_mode, timeout_s)
        if self.command(MAV.MAV_CMD_MISSION_START, 0, 0) != 0:
            raise FlightFailed("mission start refused")
        reached: list[int] = []

        def on_reached(msg) -> None:
            reached.append(msg.seq)
            self.log(f"reached item {msg.seq}")
        self.wait_disarmed(on_reached, ["MISSION_ITEM_REACHED"], timeout_s)
        return reached

    def wait_disarmed(self, on_message: Callable[[object], None] = lambda m: None,
                      types: Sequence[str] = (), timeout_s: float | None = None) -> None:
        """Until the vehicle reports disarmed (landed), handing every message of ``types`` to ``on_message``."""
        def landed(msg) -> bool:
            if msg.get_type() != "HEARTBEAT":
                on_message(msg)
                return False
            return self._own(msg) and not msg.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED
        self.wait(["HEARTBEAT", *types], landed, timeout_s, "the disarm",
                  lambda: f"{self.mode() or '?'}, {'armed' if self.armed() else 'disarmed'}, "
                          f"{self.relative_alt_m():.1f} m")
        self.log("landed and disarmed")
