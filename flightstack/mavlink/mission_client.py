"""The ground-station side of the MAVLink mission protocol on a pymavlink connection: upload, download and
clear the mission, fence and rally lists of any MAVLink vehicle (this stack's, ArduPilot's, PX4's).

GCS-side code for ``flightstack mission`` and the scripts in ``missions/``; the autopilot never imports it.
As the spec asks, a message that needs an answer is sent again after its timeout (1.5 s; an item request
on download 0.25 s), at most :data:`RETRIES` times in a row; the vehicle drives an upload, so there only
its requests are answered, and a repeated MISSION_COUNT restarts one the vehicle never began.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence

os.environ.setdefault("MAVLINK20", "1")          # fence and rally need MAVLink 2's mission_type field
from pymavlink import mavutil  # noqa: E402

from flightstack.navigation.mission import (MissionItem, MissionResult, MissionType)  # noqa: E402

DEFAULT_TIMEOUT_S = 1.5
ITEM_TIMEOUT_S = 0.25
RETRIES = 5
HEARTBEAT_PERIOD_S = 1.0


class MissionClientError(RuntimeError):
    """A transfer that did not complete."""


class NoVehicle(MissionClientError):
    """Nothing answered (no heartbeat, or the vehicle went silent in a transfer)."""


class Refused(MissionClientError):
    """The vehicle answered with a MAV_MISSION_RESULT other than ACCEPTED."""

    def __init__(self, mission_type: int, result: int, what: str = "upload"):
        self.result = result
        name = MissionResult(result).name if result in MissionResult._value2member_map_ else str(result)
        super().__init__(f"{what} of the {MissionType(mission_type).name.lower()} list refused: "
                         f"MAV_MISSION_{name}")


def connect(url: str, timeout_s: float = 10.0, source_system: int = 255,
            source_component: int = mavutil.mavlink.MAV_COMP_ID_MISSIONPLANNER):
    """A pymavlink connection to the first autopilot heard on ``url`` (``udpin:``/``udpout:``/``tcp:``…),
    its target set to that autopilot (see :func:`await_vehicle`). Raises :class:`NoVehicle` after ``timeout_s``."""
    try:
        conn = mavutil.mavlink_connection(url, source_system=source_system, source_component=source_component,
                                          dialect="ardupilotmega", autoreconnect=False)
    except (OSError, ValueError) as exc:
        raise MissionClientError(f"cannot open {url}: {exc}") from None
    return await_vehicle(conn, timeout_s, where=url)


def await_vehicle(conn, timeout_s: float = 10.0, alive: Callable[[], bool] = lambda: True, where: str = ""):
    """``conn`` once an autopilot's HEARTBEAT came in, its target set to that autopilot; a GCS HEARTBEAT goes
    out each second meanwhile, so that a vehicle listening (``udpin`` on its side) learns where to send.
    Closes ``conn`` and raises :class:`NoVehicle` after ``timeout_s``, or as soon as ``alive()`` is false
    (e.g. the simulator process ended); ``where`` names the link in the message (default its address)."""
    end = time.monotonic() + timeout_s
    beat = 0.0
    while time.monotonic() < end and alive():
        if time.monotonic() - beat >= HEARTBEAT_PERIOD_S:
            send_heartbeat(conn)
            beat = time.monotonic()
        msg = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
        if msg is not None and msg.type != mavutil.mavlink.MAV_TYPE_GCS and \
                msg.autopilot != mavutil.mavlink.MAV_AUTOPILOT_INVALID:
            conn.target_system, conn.target_component = msg.get_srcSystem(), msg.get_srcComponent()
            return conn
    conn.close()
    raise NoVehicle(f"no vehicle heartbeat on {where or conn.address} within {timeout_s:g} s")


def send_heartbeat(conn) -> None:
    conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)


def _recv(conn, types: Sequence[str], mission_type: int, timeout_s: float):
    """The next message of ``types`` for us and ``mission_type`` from the target, or None."""
    end = time.monotonic() + timeout_s
    while (left := end - time.monotonic()) > 0:
        msg = conn.recv_match(type=list(types), blocking=True, timeout=left)
        if msg is None:
            return None
        if msg.get_srcSystem() != conn.target_system or msg.target_system not in (0, conn.source_system):
            continue
        if getattr(msg, "mission_type", 0) == mission_type:
            return msg
    return None


def upload(conn, items: Sequence[MissionItem], mission_type: int = MissionType.MISSION) -> None:
    """Replace the vehicle's ``mission_type`` list by ``items`` (none: clear it). Raises :class:`Refused`
    with the vehicle's MAV_MISSION_RESULT, or :class:`NoVehicle` if it stops answering."""
    ts, tc = conn.target_system, conn.target_component
    conn.mav.mission_count_send(ts, tc, len(items), mission_type)
    silent = 0
    started = False
    while True:
        msg = _recv(conn, ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"), mission_type,
                    DEFAULT_TIMEOUT_S)
        if msg is None:
            silent += 1
            if silent > RETRIES:
                raise NoVehicle(f"the vehicle stopped answering the {MissionType(mission_type).name.lower()} "
                                f"upload")
            if not started:
                conn.mav.mission_count_send(ts, tc, len(items), mission_type)
            continue
        silent = 0
        if msg.get_type() == "MISSION_ACK":
            if msg.type != mavutil.mavlink.MAV_MISSION_ACCEPTED:
                raise Refused(mission_type, msg.type)
            if started or not items:
                return
            continue                               # an ACK left over from before this upload
        started = True
        if not 0 <= msg.seq < len(items):
            raise Refused(mission_type, MissionResult.INVALID_SEQUENCE, "upload (vehicle asked for item "
                                                                        f"{msg.seq} of {len(items)})")
        it = items[msg.seq]
        conn.mav.mission_item_int_send(ts, tc, msg.seq, it.frame, it.command, int(msg.seq == 0 and
                                       mission_type == MissionType.MISSION), it.autocontinue, it.param1,
                                       it.param2, it.param3, it.param4, it.x, it.y, it.z, mission_type)


def download(conn, mission_type: int = MissionType.MISSION) -> list[MissionItem]:
    """The vehicle's ``mission_type`` list, as MISSION_ITEM_INT carries it."""
    ts, tc = conn.target_system, conn.target_component
    what = MissionType(mission_type).name.lower()
    for _ in range(RETRIES + 1):
        conn.mav.mission_request_list_send(ts, tc, mission_type)
        msg = _recv(conn, ("MISSION_COUNT", "MISSION_ACK"), mission_type, DEFAULT_TIMEOUT_S)
        if msg is not None:
            break
    else:
        raise NoVehicle(f"no answer to the {what} download request")
    if msg.get_type() == "MISSION_ACK":
        raise Refused(mission_type, msg.type, "download")
    items: list[MissionItem] = []
    while len(items) < msg.count:
        seq = len(items)
        for _ in range(RETRIES + 1):
            conn.mav.mission_request_int_send(ts, tc, seq, mission_type)
            got = _recv(conn, ("MISSION_ITEM_INT", "MISSION_ACK"), mission_type, ITEM_TIMEOUT_S)
            if got is not None and (got.get_type() == "MISSION_ACK" or got.seq == seq):
                break
        else:
            raise NoVehicle(f"the vehicle stopped answering the {what} download at item {seq}")
        if got.get_type() == "MISSION_ACK":
            raise Refused(mission_type, got.type, "download")
        items.append(MissionItem(seq, got.frame, got.command, got.param1, got.param2, got.param3, got.param4,
                                 got.x, got.y, got.z, got.autocontinue, mission_type))
    conn.mav.mission_ack_send(ts, tc, mavutil.mavlink.MAV_MISSION_ACCEPTED, mission_type)
    return items
