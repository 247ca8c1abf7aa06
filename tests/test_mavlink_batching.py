"""Telemetry goes out a stream pass at a time: several frames to a datagram (at most MAX_BATCH_BYTES, a frame
never split), one write per link per pass, and every frame reaches a pymavlink parser intact and in order."""

from __future__ import annotations

import socket

from pymavlink.dialects.v20 import ardupilotmega as m

from flightstack.mavlink.link import MAX_BATCH_BYTES, Link
from flightstack.mavlink.streams import DEFAULT_RATES_HZ
from sitl.simulation import SimConfig, Simulation


def _receiver() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.setblocking(False)
    return sock


def _datagrams(sock: socket.socket) -> list[bytes]:
    out = []
    while True:
        try:
            out.append(sock.recv(65536))
        except BlockingIOError:
            return out


def _parse(datagrams: list[bytes]) -> list:
    parser = m.MAVLink(None)
    msgs = []
    for d in datagrams:
        msgs += parser.parse_buffer(d) or []
    assert not any(isinstance(x, m.MAVLink_bad_data) for x in msgs)
    return msgs


def test_a_batch_is_written_in_few_datagrams_and_parses_back_in_order():
    rx = _receiver()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    addr = rx.getsockname()
    link = Link("test", lambda buf: tx.sendto(buf, addr) > 0, True, 1, 1)
    link.begin_batch()
    for i in range(60):                                  # 60 40-byte ATTITUDE frames (no zero to trim), a STATUSTEXT
        link.send(m.MAVLink_attitude_message(i + 1, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6))
        if i == 30:
            link.send(m.MAVLink_statustext_message(m.MAV_SEVERITY_INFO, b"x" * 50, 0, 0))
    assert link.tx_messages == 0                         # held until the batch ends
    link.end_batch()
    link.send(m.MAVLink_heartbeat_message(m.MAV_TYPE_FIXED_WING, m.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0, 3))
    datagrams = _datagrams(rx)
    assert len(datagrams) == 3                           # 2463 bytes: a full datagram and the rest; then the HB
    assert len(datagrams[0]) > MAX_BATCH_BYTES - 63 and all(len(d) <= MAX_BATCH_BYTES for d in datagrams)
    msgs = _parse(datagrams)
    assert [x.get_seq() for x in msgs] == list(range(62))
    assert [x.time_boot_ms for x in msgs if x.get_type() == "ATTITUDE"] == list(range(1, 61))
    assert link.tx_messages == 62 and link.tx_dropped == 0
    tx.close()
    rx.close()


def test_a_failed_write_drops_every_frame_it_held():
    link = Link("test", lambda buf: False, True, 1, 1)
    link.begin_batch()
    for i in range(5):
        link.send(m.MAVLink_attitude_message(i, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0))
    link.end_batch()
    assert (link.tx_messages, link.tx_dropped) == (0, 5)


def test_the_endpoint_sends_a_stream_pass_per_datagram():
    rx = _receiver()
    with Simulation(SimConfig(seed=1, speedup=0)) as sim:
        sim.attach_mavlink([f"udpout:127.0.0.1:{rx.getsockname()[1]}"])
        sim.run_for(4.0)
        link = sim.mavlink.links[0]
        datagrams = _datagrams(rx)
        msgs = _parse(datagrams)
        assert len(msgs) == link.tx_messages and link.tx_dropped == 0
    assert len(datagrams) < len(msgs) / 3                # ~12 passes per second for ~55 messages
    assert all(len(d) <= MAX_BATCH_BYTES for d in datagrams)
    attitude = [x for x in msgs if x.get_type() == "ATTITUDE"]
    assert abs(len(attitude) - 4 * DEFAULT_RATES_HZ[m.MAVLINK_MSG_ID_ATTITUDE]) <= 1   # each stream at its rate
    assert [x.get_seq() for x in msgs] == [i % 256 for i in range(len(msgs))]            # none lost, in order
    rx.close()
