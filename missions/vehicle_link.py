"""What the pymavlink scripts in this folder share: the command line, the connection (a GCS heartbeat each
wall second), commands, modes, arming, mission upload, positions and the wait for the landing.

Plain pymavlink: the scripts fly ArduCopter/ArduPlane SITL the same way. Every wait is in wall seconds
(``--timeout``), every flight figure in the vehicle's own time (``time_boot_ms``), so a script behaves the
same at any ``--speedup``. :class:`FlightFailed` ends a script with its reason and exit code 1.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Sequence

from pymavlink import mavutil

from flightstack.mavlink import mission_client
from flightstack.navigation.mission import MissionItem

#: where ``flightstack sitl`` (and ArduPilot SITL) send a ground station's traffic by default
DEFAULT_CONNECT = "udpin:127.0.0.1:14550"
EARTH_RADIUS_M = 6378137.0
MAV = mavutil.mavlink


class FlightFailed(RuntimeError):
    """The flight did not go as the script meant; the message says why."""


def parser(description: str, timeout_s: float = 300.0) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--connect", default=DEFAULT_CONNECT,
                    help=f"pymavlink connection string (default {DEFAULT_CONNECT}, the SITL's ground-station port)")
    ap.add_argument("--timeout", type=float, default=timeout_s, help="give up after this many wall seconds")
    return ap


def run(main: Callable[[argparse.Namespace], None], args: argparse.Namespace) -> int:
    """Exit code of ``main(args)``: 0, or 1 with the reason on stderr when the flight failed."""
    try:
        main(args)
    except (FlightFailed, mission_client.MissionClientError) as exc:
        print(f"FAILED: {exc}", file=sys.stderr, flush=True)
        return 1
    return 0


def ne_to_latlon(home_deg: tuple[float, float], north_m: float, east_m: float) -> tuple[float, float]:
    """Latitude and longitude, degrees, ``north_m``/``east_m`` from ``home_deg`` (flat earth, fine for a few km)."""
    lat, lon = home_deg
    return (lat + math.degrees(north_m / EARTH_RADIUS_M),
            lon + math.degrees(east_m / (EARTH_RADIUS_M * math.cos(math.radians(lat)))))


def latlon_to_ne(home_deg: tuple[float, float], lat_deg: float, lon_deg: float) -> tuple[float, float]:
    lat0, lon0 = home_deg
    return (math.radians(lat_deg - lat0) * EARTH_RADIUS_M,
            math.radians(lon_deg - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0)))


class Vehicle:
    """A connected vehicle; :meth:`recv` keeps the GCS heartbeat going while a script waits."""

    def __init__(self, url: str, timeout_s: float):
        self.deadline = time.monotonic() + timeout_s
        self.conn = mission_client.connect(url, min(timeout_s, 30.0))
        self._beat_s = time.monotonic()
        self.position = None            # the latest GLOBAL_POSITION_INT
        self.log = print                # what the script says it does

    def left_s(self) -> float:
        left = self.deadline - time.monotonic()
        if left <= 0:
            raise FlightFailed("timed out (--timeout wall seconds)")
        return left

    def recv(self, types: Sequence[str], timeout_s: float = 0.5):
        """The next message of ``types`` within ``timeout_s`` (or None); vehicle STATUSTEXTs are printed."""
        if time.monotonic() - self._beat_s >= mission_client.HEARTBEAT_PERIOD_S:
            mission_client.send_heartbeat(self.conn)
            self._beat_s = time.monotonic()
        msg = self.conn.recv_match(type=[*types, "STATUSTEXT", "GLOBAL_POSITION_INT"], blocking=True,
                                   timeout=min(timeout_s, 0.5))
        if msg is None or msg.get_srcSystem() != self.conn.target_system:
            return None
        kind = msg.get_type()
        if kind == "GLOBAL_POSITION_INT":
            self.position = msg
        elif kind == "STATUSTEXT":
            self.log(f"  vehicle: {msg.text}")
        return msg if kind in types else None

    def wait(self, types: Sequence[str], condition: Callable[[object], bool] = lambda m: True,
             timeout_s: float | None = None, what: str = ""):
        """The first message of ``types`` that ``condition`` accepts; FlightFailed after ``timeout_s``."""
        end = time.monotonic() + (self.left_s() if timeout_s is None else min(timeout_s, self.left_s()))
        while time.monotonic() < end:
            msg = self.recv(types, end - time.monotonic())
            if msg is not None and condition(msg):
                return msg
        raise FlightFailed(f"timed out waiting for {what or ' / '.join(types)}")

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

    def set_mode(self, name: str) -> int:
        return self.command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                            self.conn.mode_mapping()[name])

    def arm(self, mode: str | None = "GUIDED") -> None:
        """Switch to ``mode`` (None: stay) and arm, retrying until the estimator and pre-arm checks let it."""
        self.log(f"waiting for the vehicle to be ready, then {mode + ' and ' if mode else ''}arm")
        while (mode is not None and self.set_mode(mode) != 0) or \
                self.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) != 0:
            self.pause(1.0)
        self.log("armed")

    def take_off(self, alt_m: float, position_rate_hz: float) -> object:
        """LOCAL_POSITION_NED at ``position_rate_hz``, GUIDED, arm, NAV_TAKEOFF to ``alt_m`` above home; the
        first LOCAL_POSITION_NED once there."""
        self.command(MAV.MAV_CMD_SET_MESSAGE_INTERVAL, MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 1e6 / position_rate_hz)
        self.arm("GUIDED")
        if self.command(MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, 0, 0, alt_m) != 0:
            raise FlightFailed("takeoff refused")
        print(f"taking off to {alt_m:g} m", flush=True)
        self.wait(["GLOBAL_POSITION_INT"], lambda m: m.relative_alt / 1e3 >= alt_m - 0.3, what=f"{alt_m:g} m")
        return self.wait(["LOCAL_POSITION_NED"])

    def upload(self, items: Sequence[MissionItem]) -> None:
        mission_client.upload(self.conn, items)
        self.log(f"uploaded {len(items)} mission items (item 0: home)")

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

    def wait_disarmed(self, on_message: Callable[[object], None] = lambda m: None,
                      types: Sequence[str] = ()) -> None:
        """Until the vehicle reports disarmed (landed), handing every message of ``types`` to ``on_message``."""
        while True:
            msg = self.wait(["HEARTBEAT", *types])
            if msg.get_type() == "HEARTBEAT":
                if msg.get_srcComponent() == self.conn.target_component and \
                        not msg.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED:
                    self.log("landed and disarmed")
                    return
            else:
                on_message(msg)
