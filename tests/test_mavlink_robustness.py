"""Hostile input: random bytes, truncated frames, bad CRCs, unknown message ids, oversized datagrams and a
flood of them (up to 5,000 datagrams/s) on the link while hovering — the vehicle holds its hover, keeps
answering and counts every datagram."""

from __future__ import annotations

import socket
import statistics
import threading
import time
from collections.abc import Callable

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as m

from flightstack.mavlink.link import Link
from flightstack.mavlink.transport import MAX_DATAGRAM_BYTES, MAX_DATAGRAMS_PER_POLL
from mavlink_sitl import Gcs, SitlThread

HOVER_M = 5.0
FLOOD_DATAGRAMS = 20_000
FLOOD_RATE_HZ = 5000.0
IN_FLIGHT = 2 * MAX_DATAGRAMS_PER_POLL    # more than one poll takes, a fraction of the socket's buffer


def _encoder() -> m.MAVLink:
    return m.MAVLink(None, 255, 190)


def _unknown_id_frame(rng: np.random.Generator) -> bytes:
    """A well-formed MAVLink 2 frame with a message id no dialect defines."""
    payload = bytes(rng.integers(0, 256, 8, dtype=np.uint8))
    msg_id = 60000 + int(rng.integers(0, 5000))
    header = bytes([0xFD, len(payload), 0, 0, 0, 255, 190, msg_id & 0xFF, (msg_id >> 8) & 0xFF, msg_id >> 16])
    return header + payload + b"\x12\x34"


def hostile_pool(rng: np.random.Generator, n: int = 400) -> list[bytes]:
    enc = _encoder()
    good = [m.MAVLink_heartbeat_message(m.MAV_TYPE_ONBOARD_CONTROLLER, 8, 0, 0, 0, 3).pack(enc),
            m.MAVLink_param_request_read_message(1, 1, b"RTL_ALT", -1).pack(enc),
            m.MAVLink_command_long_message(1, 1, 31999, 0, 0, 0, 0, 0, 0, 0, 0).pack(enc)]
    pool = []
    for i in range(n):
        kind = i % 6
        frame = bytearray(good[i % len(good)])
        if kind == 0:
            pool.append(bytes(rng.integers(0, 256, int(rng.integers(1, 280)), dtype=np.uint8)))
        elif kind == 1:
            pool.append(bytes(frame[:int(rng.integers(1, len(frame)))]))           # truncated
        elif kind == 2:
            frame[10 + int(rng.integers(0, len(frame) - 12))] ^= 0x5A               # bad CRC
            pool.append(bytes(frame))
        elif kind == 3:
            pool.append(_unknown_id_frame(rng))
        elif kind == 4:
            pool.append(bytes(frame))                                               # valid, harmless
        else:
            pool.append(bytes([0xFD, 255]) + bytes(rng.integers(0, 256, 3000, dtype=np.uint8)))   # oversized
    return pool


def test_link_parser_survives_malformed_input_and_resyncs():
    rng = np.random.default_rng(7)
    enc = _encoder()
    heartbeat = m.MAVLink_heartbeat_message(m.MAV_TYPE_GCS, 8, 0, 0, 0, 3).pack(enc)
    for datagram in (True, False):
        link = Link("test", lambda b: True, datagram, 1, 1)
        for chunk in hostile_pool(rng):
            link.receive(chunk)
        assert link.rx_bad > 0 and link.rx_unknown > 0
        got = []
        for _ in range(3):                       # a stream parser may need a frame or two to find its feet
            got += link.receive(bytes(rng.integers(0, 256, 40, dtype=np.uint8)) + heartbeat + heartbeat)
        assert sum(msg.get_type() == "HEARTBEAT" for msg in got) >= (6 if datagram else 2)
    link = Link("test", lambda b: True, True, 1, 1)
    assert link.receive(heartbeat[:-5]) == []                 # truncated datagram: its leftovers are dropped ...
    assert [msg.get_type() for msg in link.receive(heartbeat)] == ["HEARTBEAT"]   # ... and the next one parses


def _expected_counts(datagrams: list[bytes]) -> np.ndarray:
    """(messages, bad, unknown) counters of a link after each of ``datagrams`` (row 0: none yet), from a
    Link of our own fed the same bytes the vehicle reads (cut at MAX_DATAGRAM_BYTES, as its recvfrom)."""
    ref = Link("reference", lambda b: True, True, 1, 1)
    rows = [(0, 0, 0)]
    for d in datagrams:
        ref.receive(d[:MAX_DATAGRAM_BYTES])
        rows.append((ref.rx_messages, ref.rx_bad, ref.rx_unknown))
    return np.array(rows)


class Flood:
    """``datagrams`` sent from a thread of their own at up to FLOOD_RATE_HZ (wall), never more than
    IN_FLIGHT ahead of what the vehicle's link for the flooding socket has counted — so the vehicle always
    has a backlog when it can't keep up, but the kernel never drops one and every datagram can be
    accounted for. It gives up (``stalled``) when the count stops growing for STALL_S with datagrams out."""

    STALL_S = 5.0

    def __init__(self, sitl: SitlThread, datagrams: list[bytes]):
        self.sitl, self.datagrams = sitl, datagrams
        self.expected = _expected_counts(datagrams)
        self._expected_total = self.expected.sum(axis=1)
        self.sent = 0
        self.stalled = False
        self.error: BaseException | None = None
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self._name = f"<-127.0.0.1:{self.sock.getsockname()[1]}"
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def link(self) -> Link | None:
        return next((lk for lk in self.sitl.endpoint.links if lk.name.endswith(self._name)), None)

    def counted(self) -> int:
        """Datagrams the vehicle has fully counted (the counters only grow, by at least one per datagram)."""
        link = self.link()
        if link is None:
            return 0
        total = link.rx_messages + link.rx_bad + link.rx_unknown
        return int(np.searchsorted(self._expected_total, total, side="right")) - 1

    def _run(self) -> None:
        try:
            target = ("127.0.0.1", self.sitl.endpoint.local_addresses[0][1])
            t0 = progress_s = time.monotonic()
            last = 0
            while not self.stalled and not self._stop.is_set():
                counted = self.counted()
                if counted == len(self.datagrams):
                    break
                if counted != last:
                    last, progress_s = counted, time.monotonic()
                self.stalled = time.monotonic() - progress_s > self.STALL_S
                due = min(len(self.datagrams), int((time.monotonic() - t0) * FLOOD_RATE_HZ), counted + IN_FLIGHT)
                while self.sent < due:
                    self.sock.sendto(self.datagrams[self.sent], target)
                    self.sent += 1
                time.sleep(0.002)
        except BaseException as exc:        # noqa: BLE001 — re-raised on leaving the with block
            self.error = exc

    def __enter__(self) -> "Flood":
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(5.0)
        self.sock.close()
        assert not self._thread.is_alive(), "flood thread did not stop"
        if self.error is not None:
            raise self.error

    def finished(self) -> bool:
        """All counted, stalled or failed: the thread has ended."""
        return not self._thread.is_alive()


def _serve(sitl: SitlThread, gcs: Gcs, until: Callable[[], bool], timeout_s: float) -> dict:
    """Until ``until()`` (at most ``timeout_s`` of wall time): a REQUEST_MESSAGE every 0.25 s with the
    command protocol's retries, the truth height sampled every 10 ms, and the loop's pace (sim s / wall s)."""
    alts, latencies, unanswered = [], [], 0
    sim0, wall0 = sitl.sim.t_us, time.monotonic()
    next_cmd = wall0
    while not until() and time.monotonic() - wall0 < timeout_s:
        sitl.check()
        alts.append(sitl.altitude_m)
        if time.monotonic() >= next_cmd:
            next_cmd += 0.25
            t = time.monotonic()
            ack = gcs.command(m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION, timeout_s=1.5, tries=3)
            if ack is None or ack.result != m.MAV_RESULT_ACCEPTED:
                unanswered += 1
            else:
                latencies.append(time.monotonic() - t)
        time.sleep(0.01)
    wall_s = time.monotonic() - wall0
    return dict(alts=alts, latencies=latencies, unanswered=unanswered, wall_s=wall_s,
                pace=(sitl.sim.t_us - sim0) * 1e-6 / wall_s)


def test_flood_while_hovering_keeps_the_hover_and_the_answers():
    """FLOOD_DATAGRAMS hostile datagrams from another port while hovering at --speedup 1. Judged against the
    same hover without the flood, measured just before in the same run: the hover and the mode hold, every
    command is answered and about as fast, the loop keeps its pace, and the vehicle's counters account
    for every datagram."""
    with SitlThread(["udpin:127.0.0.1:0"], speedup=1.0) as sitl, \
            Gcs(f"udpout:127.0.0.1:{sitl.endpoint.local_addresses[0][1]}") as gcs:
        gcs.mav.heartbeat_send(m.MAV_TYPE_ONBOARD_CONTROLLER, m.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        gcs.wait_heartbeat()
        sitl.wait_armable()
        assert gcs.set_mode("GUIDED").result == m.MAV_RESULT_ACCEPTED
        assert gcs.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == m.MAV_RESULT_ACCEPTED
        assert gcs.command(m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, HOVER_M).result == m.MAV_RESULT_ACCEPTED
        assert sitl.wait(lambda: abs(sitl.altitude_m - HOVER_M) < 0.1, 20)

        pool = hostile_pool(np.random.default_rng(3))
        flood = Flood(sitl, [pool[i % len(pool)] for i in range(FLOOD_DATAGRAMS)])
        calm = _serve(sitl, gcs, lambda: False, 3.0)
        with flood:
            stormy = _serve(sitl, gcs, flood.finished, 120.0)
        assert calm["unanswered"] == stormy["unanswered"] == 0, (calm, stormy)
        assert len(calm["latencies"]) >= 8 and len(stormy["latencies"]) >= 8   # both spans long enough
        calm_s, stormy_s = statistics.median(calm["latencies"]), statistics.median(stormy["latencies"])
        print(f"\nflood: {FLOOD_DATAGRAMS} datagrams in {stormy['wall_s']:.1f} s, pace {stormy['pace']:.3f} "
              f"(calm {calm['pace']:.3f}), median answer {1e3 * stormy_s:.1f} ms (calm {1e3 * calm_s:.1f} ms)")
        assert flood.counted() == FLOOD_DATAGRAMS and not flood.stalled, (flood.sent, flood.counted())
        link = flood.link()
        np.testing.assert_array_equal((link.rx_messages, link.rx_bad, link.rx_unknown), flood.expected[-1])
        alts = calm["alts"] + stormy["alts"]
        assert max(abs(a - alts[0]) for a in alts) < 0.3      # the hover is undisturbed (the height above
        assert abs(alts[0] - HOVER_M) < 0.6                   # home itself carries the estimate's error)
        assert stormy_s < calm_s + 0.05, (stormy_s, calm_s)
        # the pacer keeps sim time on wall time since the run began, so a calm span right after a stall runs
        # faster than --speedup while it catches up; the pace the loop is held to is at most the speedup
        held_pace = min(calm["pace"], 1.0)
        assert stormy["pace"] > 0.8 * held_pace, (stormy["pace"], calm["pace"])
        assert sitl.endpoint.handler_errors == 0 and sitl.ap.mode.name == "GUIDED" and sitl.ap.armed
