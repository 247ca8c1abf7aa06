"""The ground-station side of the mission protocol, written to the spec (pymavlink framing over real UDP
sockets), and the SITL it talks to: shared by the mission-protocol and MAVProxy waypoint tests."""

from __future__ import annotations

import math
import select
import socket
import threading
import time
from contextlib import contextmanager

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as m

from flightstack.navigation.mission import MissionItem, MissionResult, MissionType
from mavlink_sitl import SitlThread

HOME = (47.397742, 8.545594, 488.0)
VEHICLE = (1, m.MAV_COMP_ID_AUTOPILOT1)


@contextmanager
def running_sitl(speedup: float = 5.0, seed: int = 1, state_source: str = "ekf"):
    """Yields (sim, port): the SITL, on its own estimate unless told otherwise, stepping in a thread
    (:class:`mavlink_sitl.SitlThread`: an error there is re-raised on leaving), with its MAVLink endpoint
    on an ephemeral loopback ``udpin`` port."""
    with SitlThread(["udpin:127.0.0.1:0"], speedup=speedup, seed=seed, state_source=state_source) as sitl:
        yield sitl.sim, sitl.endpoint.local_addresses[0][1]


class LossyProxy:
    """Loopback UDP forwarder between one client and ``target_port`` that drops each datagram with
    probability ``loss`` (seeded), in both directions; it stops itself after ``duration_s``. An error in
    its thread is re-raised on exit."""

    def __init__(self, target_port: int, loss: float, seed: int, duration_s: float):
        self.rng = np.random.default_rng(seed)
        self.loss = loss
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", 0))
        self.port = self.front.getsockname()[1]
        self.target = ("127.0.0.1", target_port)
        self.client: tuple[str, int] | None = None
        self.deadline = time.monotonic() + duration_s
        self.passed = [0, 0]        # to the vehicle, to the client
        self.dropped = [0, 0]
        self._stop = threading.Event()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._serve, daemon=True)

    def _serve(self) -> None:
        try:
            self._run()
        except BaseException as exc:       # noqa: BLE001 — handed to the test thread by __exit__
            self._error = exc

    def _run(self) -> None:
        while not self._stop.is_set() and time.monotonic() < self.deadline:
            ready, _, _ = select.select([self.front, self.back], [], [], 0.01)
            for sock in ready:
                data, addr = sock.recvfrom(4096)
                up = sock is self.front
                if up:
                    self.client = addr
                if self.rng.random() < self.loss:
                    self.dropped[not up] += 1
                    continue
                self.passed[not up] += 1
                if up:
                    self.back.sendto(data, self.target)
                elif self.client is not None:
                    self.front.sendto(data, self.client)

    def __enter__(self) -> "LossyProxy":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)
        self.front.close()
        self.back.close()
        if self._thread.is_alive():
            raise TimeoutError("LossyProxy thread did not stop within 5 s")
        if self._error is not None:
            raise self._error


class Gcs:
    """The ground-station side of the mission protocol as the spec describes it: every message that needs
    an answer is sent again after its timeout (1.5 s; items on download 0.25 s), at most 5 times in a
    row. In an upload the vehicle asks for each item, so the GCS just answers requests."""

    DEFAULT_TIMEOUT_S = 1.5
    ITEM_TIMEOUT_S = 0.25
    RETRIES = 5

    def __init__(self, port: int, system_id: int = 255, component_id: int = m.MAV_COMP_ID_MISSIONPLANNER):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.addr = ("127.0.0.1", port)
        self.mav = m.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.parser = m.MAVLink(None)
        self.parser.robust_parsing = True
        self.log: list[tuple[float, object]] = []          # (wall time, message) of everything received
        self.requests: list[tuple[float, int]] = []        # (wall time, seq) of every item request

    def close(self) -> None:
        self.sock.close()

    def send(self, msg) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr)

    def recv(self, types: set[str], timeout_s: float):
        end = time.monotonic() + timeout_s
        while (left := end - time.monotonic()) > 0:
            if not select.select([self.sock], [], [], left)[0]:
                return None
            data, _ = self.sock.recvfrom(4096)
            for msg in self.parser.parse_buffer(data) or []:
                now = time.monotonic()
                self.log.append((now, msg))
                if msg.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                    self.requests.append((now, msg.seq))
                if msg.get_type() in types:
                    return msg
        return None

    def upload(self, items: list[MissionItem], mission_type: int = MissionType.MISSION, legacy: bool = False,
               count: int | None = None, deadline_s: float = 120.0):
        """MISSION_ACK.type of an upload, or None if the vehicle stopped answering."""
        end = time.monotonic() + deadline_s
        last = m.MAVLink_mission_count_message(*VEHICLE, len(items) if count is None else count, mission_type)
        self.send(last)
        retries = 0
        while time.monotonic() < end:
            msg = self.recv({"MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"}, self.DEFAULT_TIMEOUT_S)
            if msg is None:
                retries += 1
                if retries > self.RETRIES:
                    return None
                self.send(last)
                continue
            if msg.mission_type != mission_type:
                continue
            if msg.get_type() == "MISSION_ACK":
                return MissionResult(msg.type)
            retries = 0
            last = item_msg(items[msg.seq], mission_type, legacy)
            self.send(last)
        return None

    def download(self, mission_type: int = MissionType.MISSION, legacy: bool = False, deadline_s: float = 30.0):
        """The items of the vehicle's list (MISSION_ITEM_INT, or MISSION_ITEM when ``legacy``), or None."""
        end = time.monotonic() + deadline_s
        request = m.MAVLink_mission_request_list_message(*VEHICLE, mission_type)
        self.send(request)
        count, items = None, []
        kind = "MISSION_ITEM" if legacy else "MISSION_ITEM_INT"
        while time.monotonic() < end:
            msg = self.recv({"MISSION_COUNT", kind}, self.DEFAULT_TIMEOUT_S if count is None else self.ITEM_TIMEOUT_S)
            if msg is not None and msg.mission_type == mission_type:
                if msg.get_type() == "MISSION_COUNT" and count is None:
                    count = msg.count
                elif msg.get_type() == kind and count is not None and msg.seq == len(items):
                    items.append(msg)
                if count is not None and len(items) == count:
                    self.send(m.MAVLink_mission_ack_message(*VEHICLE, MissionResult.ACCEPTED, mission_type))
                    return items
                if count is not None:
                    cls = m.MAVLink_mission_request_message if legacy else m.MAVLink_mission_request_int_message
                    request = cls(*VEHICLE, len(items), mission_type)
            self.send(request)
        return None

    def command(self, command: int, *params: float, timeout_s: float = 3.0) -> int | None:
        p = (list(params) + [0.0] * 7)[:7]
        for _ in range(self.RETRIES):
            self.send(m.MAVLink_command_long_message(*VEHICLE, command, 0, *p))
            ack = self.recv({"COMMAND_ACK"}, timeout_s)
            if ack is not None and ack.command == command:
                return ack.result
        return None

    def received(self, kind: str) -> list:
        return [msg for _, msg in self.log if msg.get_type() == kind]


def item_msg(it: MissionItem, mission_type: int, legacy: bool = False):
    if legacy:
        x, y = (it.lat_deg, it.lon_deg) if it.frame in (0, 3, 5, 6) else (float(it.x), float(it.y))
        return m.MAVLink_mission_item_message(*VEHICLE, it.seq, it.frame, it.command, 0, it.autocontinue,
                                              it.param1, it.param2, it.param3, it.param4, x, y, it.z, mission_type)
    return m.MAVLink_mission_item_int_message(*VEHICLE, it.seq, it.frame, it.command, 0, it.autocontinue,
                                              it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z,
                                              mission_type)


def f32(v: float) -> float:
    return float(np.float32(v))


def same_item(a: MissionItem, msg) -> bool:
    """An item as uploaded vs. as downloaded (MAVLink floats are float32; NaN equals NaN)."""
    def eq(x, y):
        return (math.isnan(x) and math.isnan(y)) or f32(x) == f32(y)
    return (a.seq == msg.seq and a.frame == msg.frame and a.command == msg.command and a.x == msg.x
            and a.y == msg.y and all(eq(getattr(a, f), getattr(msg, f)) for f in
                                     ("param1", "param2", "param3", "param4", "z")))
