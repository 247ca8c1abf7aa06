"""Hostile input: random bytes, truncated frames, bad CRCs, unknown message ids, oversized datagrams and a
5,000 msg/s flood on the link while hovering — the vehicle holds its hover and keeps answering."""

from __future__ import annotations

import socket
import statistics
import threading
import time

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as m

from flightstack.mavlink.link import Link
from mavlink_sitl import Gcs, SitlThread

HOVER_M = 5.0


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


def test_flood_while_hovering_keeps_the_hover_and_the_answers():
    with SitlThread(["udpin:127.0.0.1:0"], speedup=1.0) as sitl:
        port = sitl.endpoint.local_addresses[0][1]
        gcs = Gcs(f"udpout:127.0.0.1:{port}")
        gcs.mav.heartbeat_send(m.MAV_TYPE_ONBOARD_CONTROLLER, m.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        gcs.wait_heartbeat()
        sitl.wait_armable()
        assert gcs.set_mode("GUIDED").result == m.MAV_RESULT_ACCEPTED
        assert gcs.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == m.MAV_RESULT_ACCEPTED
        assert gcs.command(m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, HOVER_M).result == m.MAV_RESULT_ACCEPTED
        assert sitl.wait(lambda: abs(sitl.altitude_m - HOVER_M) < 0.1, 20)
        time.sleep(2.0)

        pool = hostile_pool(np.random.default_rng(3))
        stop = threading.Event()
        sent = [0]

        def flood() -> None:                     # 5,000 datagrams per second from another port, loopback only
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
                t0 = time.monotonic()
                while not stop.is_set():
                    due = int((time.monotonic() - t0) * 5000)
                    while sent[0] < due:
                        s.sendto(pool[sent[0] % len(pool)], ("127.0.0.1", port))
                        sent[0] += 1
                    time.sleep(0.002)

        flooder = threading.Thread(target=flood, daemon=True)
        alts, latencies, unanswered = [], [], 0
        sim0, wall0 = sitl.sim.t_us, time.monotonic()
        flooder.start()
        try:
            next_cmd = time.monotonic()
            while time.monotonic() - wall0 < 6.0:
                alts.append(sitl.altitude_m)
                if time.monotonic() >= next_cmd:
                    next_cmd += 0.25
                    t = time.monotonic()
                    ack = gcs.command(m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                      timeout_s=1.5, tries=3)          # the command protocol's retries
                    if ack is None or ack.result != m.MAV_RESULT_ACCEPTED:
                        unanswered += 1
                    else:
                        latencies.append(time.monotonic() - t)
                time.sleep(0.01)
        finally:
            stop.set()
            flooder.join()
        wall = time.monotonic() - wall0
        rate = sent[0] / wall
        links = sitl.endpoint.links
        assert rate > 4500, rate
        assert max(abs(a - alts[0]) for a in alts) < 0.3      # the hover is undisturbed (the height above
        assert abs(alts[0] - HOVER_M) < 0.6                   # home itself carries the estimate's error)
        assert unanswered == 0 and statistics.median(latencies) < 0.05, (unanswered, latencies)
        assert (sitl.sim.t_us - sim0) * 1e-6 > 0.8 * wall                 # the loop kept (near) wall-clock pace
        assert sum(lk.rx_bad for lk in links) > 1000 and sum(lk.rx_unknown for lk in links) > 500
        assert sitl.endpoint.handler_errors == 0 and sitl.ap.mode.name == "GUIDED" and sitl.ap.armed
        gcs.close()
