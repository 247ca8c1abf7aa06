"""The MAVLink mission microservice, vehicle side, for the mission, fence and rally plan types.

Upload (GCS → vehicle): MISSION_COUNT, then the vehicle requests every item with MISSION_REQUEST_INT and
answers the last one with MISSION_ACK. Each item is checked as it arrives; the first bad one ends the
upload with its MAV_MISSION_RESULT and the stored plan stays as it was (the new list replaces it whole,
only once complete). Download: MISSION_REQUEST_LIST → MISSION_COUNT, then items on request (a snapshot
taken at the list request, so an upload meanwhile cannot tear it). Also MISSION_CLEAR_ALL,
MISSION_SET_CURRENT, and, pushed to every link, MISSION_CURRENT on change, MISSION_ITEM_REACHED and
CAMERA_TRIGGER for each photo of the mission's distance trigger.
Legacy MISSION_REQUEST / MISSION_ITEM are accepted; a MISSION_REQUEST is answered with a MISSION_ITEM,
as ArduPilot does. Mission item 0 is home (see :mod:`flightstack.navigation.mission`).

Timing runs on the wall clock handed to :meth:`MissionService.poll` — the ground station's clock, not
sim time. The vehicle drives an upload, so it re-requests a missing item: after the spec's 250 ms item
timeout, or sooner once the link's round trip is measured (four smoothed round trips, at least 50 ms —
TCP's retransmission-timer idea). The spec recommends 5 retries; at 20 % loss each way a round trip
fails 36 % of the time, so 6 attempts lose an item 0.2 % of the time and a 500-item upload would fail
two times in three. Like PX4 (MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT), the vehicle instead keeps
re-requesting until an upload has made no progress for 5 s, and then cancels it
(MAV_MISSION_OPERATION_CANCELLED). A repeated last item after an upload ended gets its ACK again (until
the next upload), for a ground station whose copy of the ACK was lost.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from flightstack.command_result import CommandResult
from flightstack.events import Severity
from flightstack.frames import ned_to_geodetic
from flightstack.navigation.mission_runner import MissionRunner, MissionState
from flightstack.navigation.mission import (CAPACITY, DEG_E7, GLOBAL_FRAMES, MissionItem, MissionResult,
                                            MissionType, check_item, home_item)

ITEM_TIMEOUT_S = 0.25          # MAVLink spec: timeout for mission items
MIN_RETRY_S = 0.05             # floor of the round-trip-based re-request timer
RTT_FACTOR = 4.0
GIVE_UP_S = 5.0                # an upload without progress for this long is cancelled (PX4's value)
NO_MISSION_TOTAL = 65535       # MISSION_CURRENT.total when there is no mission (UINT16_MAX)
MISSION_MODE_AUTO, MISSION_MODE_SUSPENDED = 1, 2

Send = Callable[[object, object], None]


@dataclass
class TransferStats:
    """Counters for tests and diagnostics."""
    uploads: int = 0
    requests: int = 0
    retries: int = 0
    cancelled: int = 0
    rtt_s: float | None = None        # smoothed round trip request → item


@dataclass
class _Upload:
    mission_type: MissionType
    count: int
    link: object
    partner: tuple[int, int]
    items: list[MissionItem] = field(default_factory=list)
    sent_s: float | None = None        # last request (None: stamp at the next poll)
    progress_s: float | None = None    # last accepted item (or the count)
    retried: bool = False              # current request sent more than once (no RTT sample then)


@dataclass
class _Finished:
    mission_type: MissionType
    count: int
    link: object
    partner: tuple[int, int]
    result: MissionResult


def _partner(msg) -> tuple[int, int]:
    return msg.get_srcSystem(), msg.get_srcComponent()


def _mission_type(msg) -> MissionType | None:
    try:
        t = MissionType(getattr(msg, "mission_type", 0))
    except ValueError:
        return None
    return None if t is MissionType.ALL else t


def item_from_msg(msg, mission_type: MissionType) -> MissionItem:
    """MISSION_ITEM_INT as stored; a legacy MISSION_ITEM's float degrees become degrees × 1e7."""
    x, y = msg.x, msg.y
    if msg.get_type() == "MISSION_ITEM":
        if msg.frame in GLOBAL_FRAMES:
            x, y = x * DEG_E7, y * DEG_E7
        x, y = (round(v) if math.isfinite(v) else 0 for v in (x, y))
    return MissionItem(msg.seq, msg.frame, msg.command, msg.param1, msg.param2, msg.param3, msg.param4,
                       int(x), int(y), msg.z, msg.autocontinue, mission_type)


class MissionService:
    """Plugged into the MAVLink endpoint: it routes mission messages to :meth:`handle`, calls :meth:`poll`
    every few milliseconds, and gives ``send(msg, link)`` to send a message on one link (None: all)."""

    supports_mission_float = True   # legacy MISSION_ITEM / MISSION_REQUEST too
    supports_fence = True           # the fence and rally *protocols*: lists are stored and served, not flown
    supports_rally = True

    def __init__(self, autopilot, send: Send):
        self.autopilot = autopilot
        self.store = autopilot.missions
        self.auto: MissionRunner = autopilot.auto
        self._send = send
        self.stats = TransferStats()
        self._now_s: float | None = None
        self._upload: _Upload | None = None
        self._finished: _Finished | None = None
        self._snapshots: dict[tuple[tuple[int, int], MissionType], tuple[MissionItem, ...]] = {}
        self._announced: tuple[int, int, int, int] | None = None     # last MISSION_CURRENT pushed
        self._handlers = {
            "MISSION_COUNT": self._on_count, "MISSION_ITEM_INT": self._on_item, "MISSION_ITEM": self._on_item,
            "MISSION_REQUEST_INT": self._on_request, "MISSION_REQUEST": self._on_request,
            "MISSION_REQUEST_LIST": self._on_request_list, "MISSION_ACK": self._on_ack,
            "MISSION_CLEAR_ALL": self._on_clear_all, "MISSION_SET_CURRENT": self._on_set_current}

    # ---------------------------------------------------------------- endpoint interface
    def handle(self, msg, link) -> bool:
        """Consume a mission-protocol message; False for any other message."""
        handler = self._handlers.get(msg.get_type())
        if handler is None:
            return False
        handler(msg, link)
        return True

    def poll(self, wall_time_s: float) -> None:
        """Timeouts and re-requests; MISSION_ITEM_REACHED and MISSION_CURRENT as the mission moves on."""
        self._now_s = now = wall_time_s
        up = self._upload
        if up is not None:
            if up.sent_s is None:
                up.sent_s = now
            if up.progress_s is None:
                up.progress_s = now
            if now - up.progress_s >= GIVE_UP_S:
                self._upload = None
                self.stats.cancelled += 1
                self._ack(up.link, up.partner, up.mission_type, MissionResult.OPERATION_CANCELLED)
            elif now - up.sent_s >= self.retry_timeout_s:
                up.retried = True
                self.stats.retries += 1
                self._request(up)
        while self.auto.reached:
            self._send(mavlink2.MAVLink_mission_item_reached_message(self.auto.reached.popleft()), None)
        shots = self.auto.camera.shots
        while shots:
            shot = shots.popleft()
            self._send(mavlink2.MAVLink_camera_trigger_message(shot.t_us, shot.index), None)
        key = self._current_key()
        if key != self._announced:
            self._announced = key
            self._send(self._current_msg(key), None)

    @property
    def retry_timeout_s(self) -> float:
        rtt = self.stats.rtt_s
        return ITEM_TIMEOUT_S if rtt is None else min(ITEM_TIMEOUT_S, max(MIN_RETRY_S, RTT_FACTOR * rtt))

    def start(self, first: int, last: int) -> CommandResult:
        """MAV_CMD_MISSION_START."""
        return self.autopilot.mission_start(int(first), int(last))

    def set_current(self, seq: int) -> CommandResult:
        """MAV_CMD_DO_SET_MISSION_CURRENT / MISSION_SET_CURRENT; MISSION_CURRENT goes out on success."""
        result = self.autopilot.mission_set_current(int(seq))
        if result.ok:
            self._announced = None
        return result

    @property
    def current_seq(self) -> int:
        return self.auto.current_seq

    def mission_current_msg(self):
        """MISSION_CURRENT now (also the endpoint's stream builder)."""
        return self._current_msg(self._current_key())

    def _current_key(self) -> tuple[int, int, int, int]:
        count = self.store.count()
        seq, state = self.auto.current_seq, self.auto.state
        in_auto = self.autopilot.mode == self.autopilot.mode_table.modes.AUTO
        if self.auto.mission_changed and not in_auto and count > 1:
            seq, state = 1, MissionState.NOT_STARTED           # what entering AUTO will do
        elif state is MissionState.ACTIVE and not in_auto:
            state = MissionState.PAUSED
        return (seq, count - 1 if count > 1 else NO_MISSION_TOTAL, int(state),
                MISSION_MODE_AUTO if in_auto else MISSION_MODE_SUSPENDED)

    @staticmethod
    def _current_msg(key: tuple[int, int, int, int]):
        return mavlink2.MAVLink_mission_current_message(*key)

    # ---------------------------------------------------------------- upload
    def _on_count(self, msg, link) -> None:
        partner = _partner(msg)
        mission_type = _mission_type(msg)
        if mission_type is None:
            self._ack(link, partner, getattr(msg, "mission_type", 0), MissionResult.UNSUPPORTED)
            return
        up = self._upload
        if up is not None and (up.link != link or up.partner != partner):
            self._ack(link, partner, mission_type, MissionResult.DENIED)     # busy with another GCS
            return
        if (up is not None and up.mission_type == mission_type and up.count == msg.count
                and not up.items):
            self._request(up)                                                 # a repeated count
            return
        self._upload = None
        if msg.count == 0:
            self._ack(link, partner, mission_type, self._clear(mission_type))
            return
        if msg.count > CAPACITY[mission_type]:
            self._ack(link, partner, mission_type, MissionResult.NO_SPACE)
            return
        self._finished = None
        self._upload = up = _Upload(mission_type, msg.count, link, partner, progress_s=self._now_s)
        self._request(up)

    def _on_item(self, msg, link) -> None:
        partner = _partner(msg)
        mission_type = _mission_type(msg)
        up = self._upload
        if up is None or up.link != link or up.partner != partner or up.mission_type != mission_type:
            fin = self._finished
            if (fin is not None and fin.link == link and fin.partner == partner
                    and fin.mission_type == mission_type and msg.seq == fin.count - 1):
                self._ack(link, partner, mission_type, fin.result)            # our ACK was lost
            elif up is None:
                self._ack(link, partner, getattr(msg, "mission_type", 0), MissionResult.ERROR)
            return
        expected = len(up.items)
        if msg.seq != expected:
            if msg.seq > expected:
                self._request(up)            # a gap: ask again for the one we need
            return                           # a duplicate: the re-request timer deals with losses
        if not up.retried and up.sent_s is not None and self._now_s is not None:
            sample = self._now_s - up.sent_s
            rtt = self.stats.rtt_s
            self.stats.rtt_s = sample if rtt is None else 0.875 * rtt + 0.125 * sample
        item = item_from_msg(msg, up.mission_type)
        if msg.seq > 0 or up.mission_type is not MissionType.MISSION:      # mission item 0 is home
            result = check_item(item, up.mission_type, up.count, self.store.mission_commands)
            if result is not MissionResult.ACCEPTED:
                self._end_upload(up, result)
                return
        up.items.append(item)
        up.progress_s = self._now_s
        if len(up.items) < up.count:
            up.retried = False
            self._request(up)
            return
        result, _ = self.store.replace(up.mission_type, up.items)
        if result is MissionResult.ACCEPTED:
            self.stats.uploads += 1
        self._end_upload(up, result)

    def _end_upload(self, up: _Upload, result: MissionResult) -> None:
        self._upload = None
        self._finished = _Finished(up.mission_type, up.count, up.link, up.partner, result)
        self._ack(up.link, up.partner, up.mission_type, result)

    def _request(self, up: _Upload) -> None:
        up.sent_s = self._now_s
        self.stats.requests += 1
        self._send(mavlink2.MAVLink_mission_request_int_message(
            up.partner[0], up.partner[1], len(up.items), up.mission_type), up.link)

    # ---------------------------------------------------------------- download
    def _download_items(self, mission_type: MissionType) -> tuple[MissionItem, ...]:
        items = self.store.items(mission_type)
        if mission_type is not MissionType.MISSION:
            return items
        origin = self.autopilot.estimator.origin
        home = (home_item(*ned_to_geodetic(self.autopilot.home_ned_m, origin)) if origin is not None
                else home_item(0.0, 0.0, 0.0))
        return (home,) + items[1:]

    def _on_request_list(self, msg, link) -> None:
        partner = _partner(msg)
        mission_type = _mission_type(msg)
        if mission_type is None:
            self._ack(link, partner, getattr(msg, "mission_type", 0), MissionResult.UNSUPPORTED)
            return
        items = self._download_items(mission_type)
        self._snapshots[(partner, mission_type)] = items
        self._send(mavlink2.MAVLink_mission_count_message(partner[0], partner[1], len(items), mission_type), link)

    def _on_request(self, msg, link) -> None:
        partner = _partner(msg)
        mission_type = _mission_type(msg)
        if mission_type is None:
            self._ack(link, partner, getattr(msg, "mission_type", 0), MissionResult.UNSUPPORTED)
            return
        items = self._snapshots.get((partner, mission_type)) or self._download_items(mission_type)
        if not 0 <= msg.seq < len(items):
            self._ack(link, partner, mission_type, MissionResult.INVALID_SEQUENCE)
            return
        it = items[msg.seq]
        current = int(mission_type is MissionType.MISSION and it.seq == self.auto.current_seq)
        if msg.get_type() == "MISSION_REQUEST":
            x, y = (it.lat_deg, it.lon_deg) if it.frame in GLOBAL_FRAMES else (float(it.x), float(it.y))
            reply = mavlink2.MAVLink_mission_item_message(
                partner[0], partner[1], it.seq, it.frame, it.command, current, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, x, y, it.z, mission_type)
        else:
            reply = mavlink2.MAVLink_mission_item_int_message(
                partner[0], partner[1], it.seq, it.frame, it.command, current, it.autocontinue,
                it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z, mission_type)
        self._send(reply, link)

    def _on_ack(self, msg, link) -> None:
        partner = _partner(msg)
        mission_type = _mission_type(msg)
        up = self._upload
        if (up is not None and up.link == link and up.partner == partner and up.mission_type == mission_type
                and msg.type != MissionResult.ACCEPTED):
            self._upload = None                                    # the GCS gave the upload up
            return
        self._snapshots.pop((partner, mission_type), None)   # a download is over

    # ---------------------------------------------------------------- clear, current
    def _clear(self, mission_type: MissionType | int) -> MissionResult:
        ap = self.autopilot
        if (mission_type in (MissionType.MISSION, MissionType.ALL) and ap.mode == ap.mode_table.modes.AUTO
                and ap.armed and not ap.landed):
            return MissionResult.DENIED             # not while flying it (ArduPilot)
        self.store.clear(mission_type)
        return MissionResult.ACCEPTED

    def _on_clear_all(self, msg, link) -> None:
        partner = _partner(msg)
        raw = getattr(msg, "mission_type", 0)
        if raw != MissionType.ALL and _mission_type(msg) is None:
            self._ack(link, partner, raw, MissionResult.UNSUPPORTED)
            return
        self._ack(link, partner, raw, self._clear(raw))

    def _on_set_current(self, msg, link) -> None:
        result = self.set_current(msg.seq)
        if not result.ok:                           # the spec: a STATUSTEXT, and MISSION_CURRENT unchanged
            ap = self.autopilot
            ap.events.emit(ap.t_us, Severity.WARNING, f"Mission: {result.reason}")
            self._send(self.mission_current_msg(), None)

    def _ack(self, link, partner: tuple[int, int], mission_type: int, result: MissionResult) -> None:
        self._send(mavlink2.MAVLink_mission_ack_message(partner[0], partner[1], int(result), int(mission_type)),
                   link)
