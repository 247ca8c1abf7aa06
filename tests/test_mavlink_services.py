"""The MAVLink microservices on the ground: identity, command results, stream rates, parameters, STATUSTEXT,
several clients on UDP and TCP, and the tlog. One SITL serves the whole module (disarmed throughout); each
test leaves it as it found it (mode, parameters, no TCP clients), so they pass alone and in any order."""

from __future__ import annotations

import math
import select
import socket
import threading
import time
from collections.abc import Callable

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as m

from flightstack.mavlink.endpoint import DEFAULT_URLS, MavlinkEndpoint
from flightstack.mavlink.tlog import TLOG_FILE
from flightstack.mavlink.transport import MAX_TCP_CLIENTS, parse_url
from mavlink_sitl import Gcs, SitlThread, listen_udp


@pytest.fixture(scope="module")
def sitl(tmp_path_factory):
    log_dir = tmp_path_factory.mktemp("mavlink_services")
    with SitlThread(["udpin:127.0.0.1:0", "tcpin:127.0.0.1:0"], speedup=4.0, log_dir=log_dir) as s:
        s.wait_armable()
        yield s


@pytest.fixture
def store(sitl):
    """The module SITL's parameters, put back as they were after the test."""
    store = sitl.sim.params
    before = store.as_dict()
    yield store
    for name, value in before.items():
        if store[name] != value:
            store.set(name, value)


def _udp(sitl) -> Gcs:
    gcs = Gcs(f"udpout:127.0.0.1:{sitl.endpoint.local_addresses[0][1]}")
    gcs.mav.heartbeat_send(m.MAV_TYPE_ONBOARD_CONTROLLER, m.MAV_AUTOPILOT_INVALID, 0, 0, 0)   # say hello, no GCS
    gcs.wait_heartbeat()
    return gcs


def _tcp(sitl) -> Gcs:
    gcs = Gcs(f"tcp:127.0.0.1:{sitl.endpoint.local_addresses[1][1]}")
    gcs.wait_heartbeat()
    return gcs


def test_default_links_and_url_parsing():
    assert [str(parse_url(u)) for u in DEFAULT_URLS] == ["udpout:127.0.0.1:14550", "udpout:127.0.0.1:14540"]
    for bad in ("udp:1.2.3.4", "serial:/dev/ttyS0:57600", "udpout:127.0.0.1:0", "tcpin:host:99999", "udpin::5"):
        with pytest.raises(ValueError):
            parse_url(bad)


def test_default_link_sends_to_14550_like_px4_sitl():
    with listen_udp(14550) as gcs, SitlThread(list(DEFAULT_URLS), speedup=2.0) as sitl:
        hb = gcs.wait_heartbeat(5)
        assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == m.MAV_COMP_ID_AUTOPILOT1
        assert [t.url.kind for t in sitl.endpoint.transports] == ["udpout", "udpout"]
        assert gcs.command(m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == 0


def test_identity_and_capabilities(sitl):
    with _udp(sitl) as gcs:
        ack = gcs.command(m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack.result == m.MAV_RESULT_ACCEPTED
        version = gcs.recv("AUTOPILOT_VERSION", 3)
        caps = version.capabilities
        for bit in (m.MAV_PROTOCOL_CAPABILITY_MAVLINK2, m.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                    m.MAV_PROTOCOL_CAPABILITY_MISSION_INT, m.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST,
                    m.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
                    m.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT,
                    m.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET):
            assert caps & bit
        for bit in (m.MAV_PROTOCOL_CAPABILITY_FTP, m.MAV_PROTOCOL_CAPABILITY_TERRAIN,
                    m.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE, m.MAV_PROTOCOL_CAPABILITY_COMPASS_CALIBRATION):
            assert not caps & bit
        assert version.flight_sw_version >> 8 == 0x000100          # 0.1.0
        gcs.drain()
        assert gcs.command(m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1).result == m.MAV_RESULT_ACCEPTED
        assert gcs.recv("AUTOPILOT_VERSION", 3).uid == version.uid != 0
        assert gcs.command(m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_HOME_POSITION).result == 0
        home = gcs.recv("HOME_POSITION", 3)
        assert abs(home.latitude * 1e-7 - sitl.ap.estimator.origin[0]) < 1e-5
        assert gcs.command(m.MAV_CMD_REQUEST_MESSAGE, 60000).result == m.MAV_RESULT_UNSUPPORTED
        hb = gcs.recv("HEARTBEAT", 3, lambda h: h.get_srcComponent() == 1)
        assert hb.system_status == m.MAV_STATE_STANDBY and not hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED
        status = gcs.recv("SYS_STATUS", 3)
        for bit in (m.MAV_SYS_STATUS_SENSOR_3D_GYRO, m.MAV_SYS_STATUS_SENSOR_3D_ACCEL, m.MAV_SYS_STATUS_SENSOR_3D_MAG,
                    m.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE, m.MAV_SYS_STATUS_SENSOR_GPS, m.MAV_SYS_STATUS_AHRS,
                    m.MAV_SYS_STATUS_PREARM_CHECK):
            assert status.onboard_control_sensors_present & bit and status.onboard_control_sensors_health & bit
        assert abs(status.voltage_battery / 1000 - sitl.ap.health.battery_voltage_v) < 0.05
        ekf = gcs.recv("EKF_STATUS_REPORT", 3)
        assert ekf.flags & m.EKF_POS_HORIZ_ABS and not ekf.flags & m.EKF_UNINITIALIZED
        truth = gcs.recv("SIM_STATE", 3)
        assert abs(truth.lat - sitl.sim.config.home[0]) < 1e-4


def test_command_results(sitl):
    with _udp(sitl) as gcs:
        assert gcs.set_mode("STABILIZE").result == m.MAV_RESULT_ACCEPTED                            # from any state
        assert gcs.command(m.MAV_CMD_DO_SET_SERVO, 1, 1500).result == m.MAV_RESULT_UNSUPPORTED
        assert gcs.command(m.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5).result == m.MAV_RESULT_DENIED   # STABILIZE
        text = gcs.recv("STATUSTEXT", 3, lambda t: "NAV_TAKEOFF" in t.text)
        assert text is not None and "GUIDED" in text.text
        assert gcs.command(m.MAV_CMD_DO_SET_MODE, 0, 4).result == m.MAV_RESULT_UNSUPPORTED           # no custom flag
        assert gcs.command(m.MAV_CMD_DO_SET_MODE, 1, 42).result == m.MAV_RESULT_UNSUPPORTED          # no such mode
        assert gcs.command(m.MAV_CMD_DO_SET_MODE, 1, 9).result == m.MAV_RESULT_ACCEPTED              # LAND
        assert gcs.command(m.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == m.MAV_RESULT_DENIED          # LAND: no arm
        assert gcs.recv("STATUSTEXT", 3, lambda t: t.text.startswith("PreArm: Mode LAND")) is not None
        assert gcs.command(m.MAV_CMD_DO_CHANGE_SPEED, 1, 500).result == m.MAV_RESULT_DENIED
        assert gcs.command(m.MAV_CMD_DO_SET_HOME, 1).result == m.MAV_RESULT_ACCEPTED
        gcs.mav.set_mode_send(1, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0)              # the SET_MODE message
        ack = gcs.recv("COMMAND_ACK", 3, lambda a: a.command == m.MAVLINK_MSG_ID_SET_MODE)
        assert ack.result == m.MAV_RESULT_ACCEPTED and gcs.wait_mode("STABILIZE") is not None
        gcs.drain()
        gcs.mav.command_long_send(7, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)   # other system
        gcs.mav.command_long_send(1, 100, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)  # a camera
        assert gcs.recv("COMMAND_ACK", 1.0) is None
        gcs.mav.timesync_send(0, 123456789)
        reply = gcs.recv("TIMESYNC", 3, lambda t: t.ts1 == 123456789)
        assert reply is not None and reply.tc1 > 0


def _attitude_spacing_ms(gcs: Gcs, n: int = 6) -> float:
    gcs.drain()
    times = []
    while len(times) < n:
        msg = gcs.recv("ATTITUDE", 3)
        if msg is None:
            return math.inf
        times.append(msg.time_boot_ms)
    gaps = [b - a for a, b in zip(times, times[1:])]
    return sorted(gaps)[len(gaps) // 2]


def test_stream_rates_follow_set_message_interval_and_request_data_stream(sitl):
    with _udp(sitl) as gcs, _tcp(sitl) as other:
        assert _attitude_spacing_ms(gcs) == 100                                    # default 10 Hz, sim time
        assert gcs.command(m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_ATTITUDE, 20000).result == 0
        assert _attitude_spacing_ms(gcs) == 20
        assert _attitude_spacing_ms(other) == 100                                  # per link
        gcs.mav.command_long_send(1, 1, m.MAV_CMD_GET_MESSAGE_INTERVAL, 0, m.MAVLINK_MSG_ID_ATTITUDE, 0, 0, 0, 0, 0, 0)
        assert gcs.recv("MESSAGE_INTERVAL", 3).interval_us == 20000
        assert gcs.command(m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_ATTITUDE, -1).result == 0
        gcs.drain()
        assert gcs.recv("ATTITUDE", 1.0) is None
        assert gcs.command(m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_ATTITUDE, 0).result == 0
        assert _attitude_spacing_ms(gcs) == 100
        gcs.mav.request_data_stream_send(1, 1, m.MAV_DATA_STREAM_EXTRA1, 4, 1)
        assert _attitude_spacing_ms(gcs, 4) == 250
        gcs.mav.request_data_stream_send(1, 1, m.MAV_DATA_STREAM_ALL, 0, 0)
        gcs.drain()
        assert gcs.recv(["ATTITUDE", "VFR_HUD", "SYS_STATUS", "GLOBAL_POSITION_INT"], 1.0) is None
        assert gcs.recv("HEARTBEAT", 3) is not None                                # heartbeats never stop
        assert gcs.command(m.MAV_CMD_SET_MESSAGE_INTERVAL, 60000, 1000).result == m.MAV_RESULT_UNSUPPORTED
        gcs.mav.request_data_stream_send(1, 1, m.MAV_DATA_STREAM_ALL, 10, 1)
        assert _attitude_spacing_ms(gcs) == 100


def test_parameter_set_refusals_and_broadcast(sitl, store):
    with _udp(sitl) as gcs, _tcp(sitl) as other:
        gcs.mav.param_set_send(1, 1, b"RTL_ALT", 22.5, m.MAV_PARAM_TYPE_REAL32)
        for client in (gcs, other):
            value = client.recv("PARAM_VALUE", 3, lambda p: p.param_id == "RTL_ALT")
            assert value.param_value == 22.5 and value.param_index == store.index("RTL_ALT")
        assert store["RTL_ALT"] == 22.5
        gcs.mav.param_set_send(1, 1, b"RTL_ALT", 5000.0, m.MAV_PARAM_TYPE_REAL32)
        echo = gcs.recv("PARAM_VALUE", 3, lambda p: p.param_id == "RTL_ALT")
        assert echo.param_value == 22.5 and store["RTL_ALT"] == 22.5
        assert "outside range" in gcs.recv("STATUSTEXT", 3, lambda t: "RTL_ALT" in t.text).text
        gcs.mav.param_set_send(1, 1, b"RTL_ALT", math.nan, m.MAV_PARAM_TYPE_REAL32)
        assert gcs.recv("PARAM_VALUE", 3, lambda p: p.param_id == "RTL_ALT").param_value == 22.5
        gcs.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, m.MAV_PARAM_TYPE_REAL32)
        assert gcs.recv("STATUSTEXT", 3, lambda t: "NO_SUCH_PARAM" in t.text) is not None
        gcs.mav.param_set_send(1, 1, b"FS_GCS_ENABLE", 5.0, m.MAV_PARAM_TYPE_INT32)
        value = gcs.recv("PARAM_VALUE", 3, lambda p: p.param_id == "FS_GCS_ENABLE")
        assert value.param_type == m.MAV_PARAM_TYPE_INT32 and value.param_value == 5.0   # C-cast encoding
        store.set("FS_GCS_ENABLE", 1)                                     # a change made outside MAVLink ...
        assert gcs.recv("PARAM_VALUE", 3, lambda p: p.param_id == "FS_GCS_ENABLE").param_value == 1.0  # ... too


def test_parameters_persist_across_a_restart(tmp_path):
    path = tmp_path / "vehicle.parm"
    with Gcs("udpin:127.0.0.1:0") as gcs, SitlThread([f"udpout:127.0.0.1:{gcs.port}"], speedup=2.0,
                                                      params_path=path):
        gcs.wait_heartbeat()
        gcs.mav.param_set_send(1, 1, b"WPNAV_SPEED", 7.25, m.MAV_PARAM_TYPE_REAL32)
        assert gcs.recv("PARAM_VALUE", 3, lambda p: p.param_id == "WPNAV_SPEED").param_value == 7.25
    assert "WPNAV_SPEED 7.25" in path.read_text()
    with Gcs("udpin:127.0.0.1:0") as gcs, SitlThread([f"udpout:127.0.0.1:{gcs.port}"], speedup=2.0,
                                                      params_path=path):
        gcs.wait_heartbeat()
        gcs.mav.param_request_read_send(1, 1, b"WPNAV_SPEED", -1)
        assert gcs.recv("PARAM_VALUE", 3, lambda p: p.param_id == "WPNAV_SPEED").param_value == 7.25


def test_long_statustext_is_chunked(sitl):
    text = "Failsafe: " + "a long explanation of what happened and why, " * 3 + "end"
    with _udp(sitl) as gcs:
        sitl.ap.events.emit(sitl.ap.t_us, 2, text)
        chunks = []
        while not chunks or len(chunks[-1].text) >= 50:        # a full chunk: more follow
            assert len(chunks) < 10, [c.text for c in chunks]
            msg = gcs.recv("STATUSTEXT", 3, lambda t: t.id != 0)
            assert msg is not None and msg.severity == 2
            chunks.append(msg)
        assert [c.chunk_seq for c in chunks] == list(range(len(chunks))) and len({c.id for c in chunks}) == 1
        assert "".join(c.text for c in chunks) == text


def _fates(socks: list[socket.socket], timeout_s: float) -> list[str | None]:
    """What the vehicle did with each TCP client: "served" once it sends the client data, "closed" if it
    closes the connection first (EOF or reset); None where neither happened within ``timeout_s``."""
    fates: list[str | None] = [None] * len(socks)
    deadline = time.monotonic() + timeout_s
    while None in fates and (left := deadline - time.monotonic()) > 0:
        ready, _, _ = select.select([s for s, f in zip(socks, fates) if f is None], [], [], left)
        for sock in ready:
            try:
                data = sock.recv(65536)
            except ConnectionResetError:
                data = b""
            fates[socks.index(sock)] = "served" if data else "closed"
    return fates


def _sim_rate(sitl: SitlThread, condition: Callable[[], bool], min_wall_s: float, timeout_s: float) -> float:
    """Sim seconds per wall second while waiting (at least ``min_wall_s``) until ``condition()`` holds."""
    sim0, wall0 = sitl.sim.t_us, time.monotonic()
    assert sitl.wait(lambda: time.monotonic() - wall0 >= min_wall_s and condition(), timeout_s)
    return (sitl.sim.t_us - sim0) * 1e-6 / (time.monotonic() - wall0)


def _tcp_links(sitl: SitlThread) -> list:
    return [lk for lk in sitl.endpoint.links if not lk.datagram]


def test_many_clients_and_a_stalled_one(sitl):
    """At most MAX_TCP_CLIENTS TCP clients are served; every connection beyond them is closed at once, none
    is left hanging. A client that never reads has its telemetry dropped and thinned, not queued, and the
    loop keeps the pace it had before (measured in the same run, the vehicle serving the same clients)."""
    tcp_port = sitl.endpoint.local_addresses[1][1]
    clients = [_udp(sitl), _udp(sitl), _tcp(sitl)]
    stalled = socket.socket()
    extra: list[socket.socket] = []
    try:
        free_rate = _sim_rate(sitl, lambda: True, 1.0, 5.0)
        stalled.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
        stalled.settimeout(10.0)
        stalled.connect(("127.0.0.1", tcp_port))                        # connects, never reads ...
        stalled.sendall(m.MAVLink_request_data_stream_message(1, 1, m.MAV_DATA_STREAM_ALL, 100, 1)
                        .pack(m.MAVLink(None, 255, 190)))                # ... but asks for everything at 100 Hz
        name = f"<-127.0.0.1:{stalled.getsockname()[1]}"
        assert sitl.wait(lambda: any(lk.name.endswith(name) for lk in sitl.endpoint.links), 5)
        stalled_link = next(lk for lk in sitl.endpoint.links if lk.name.endswith(name))
        stalled_rate = _sim_rate(sitl, lambda: stalled_link.tx_dropped > 0 and stalled_link.stream_skipped > 0,
                                 2.0, 20.0)                              # dropped and thinned, not queued
        assert stalled_rate > 0.5 * free_rate, (stalled_rate, free_rate)   # the loop never waits on it

        extra = [socket.create_connection(("127.0.0.1", tcp_port), timeout=10.0) for _ in range(MAX_TCP_CLIENTS)]
        fates = _fates(extra, 15.0)
        assert None not in fates, fates                                  # nobody left hanging
        assert fates.count("closed") == 2 + len(extra) - MAX_TCP_CLIENTS, fates   # 1 + 1 + 6 served, 2 closed
        assert len(_tcp_links(sitl)) == MAX_TCP_CLIENTS
        for i, gcs in enumerate(clients):                                # the first clients are still served
            gcs.drain()
            gcs.mav.param_request_read_send(1, 1, b"", i)
            assert gcs.recv("PARAM_VALUE", 3, lambda p, i=i: p.param_index == i) is not None
    finally:
        for c in clients:
            c.close()
        for s in [stalled, *extra]:
            s.close()
    assert sitl.wait(lambda: not _tcp_links(sitl), 5), _tcp_links(sitl)   # closed clients are let go


def test_tlog_holds_both_directions_and_reads_back(sitl, tmp_path):
    with _udp(sitl) as gcs:                           # traffic of its own in both directions
        assert gcs.command(m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == 0
        gcs.mav.param_request_read_send(1, 1, b"RTL_ALT", -1)
        assert gcs.recv("PARAM_VALUE", 3, lambda p: p.param_id == "RTL_ALT") is not None
    path = sitl.sim.config.log_dir / TLOG_FILE
    # The simulation thread keeps appending. Flushed from that thread between two steps, the file ends on a
    # whole record; read a copy of it up to there (flushed from this thread, it could end inside a record).
    snap, flushed = [], threading.Event()             # (file size, sim time) at the flush

    def flush_between_records(sim) -> None:
        if not flushed.is_set():
            sitl.endpoint.tlog.maybe_flush(math.inf)
            snap.append((path.stat().st_size, sim.time_s))
            flushed.set()

    sitl.sim.step_hooks.append(flush_between_records)
    assert sitl.wait(flushed.is_set, 5.0)
    sitl.sim.step_hooks.remove(flush_between_records)
    snapshot = tmp_path / TLOG_FILE
    snapshot.write_bytes(path.read_bytes()[:snap[0][0]])
    log = mavutil.mavlink_connection(str(snapshot))
    seen, stamps, heartbeats = {}, [], []
    while (msg := log.recv_match()) is not None:
        seen.setdefault((msg.get_type(), msg.get_srcSystem()), 0)
        seen[(msg.get_type(), msg.get_srcSystem())] += 1
        stamps.append(msg._timestamp)
        if msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() == 1:
            heartbeats.append(msg._timestamp)
    for key in [("HEARTBEAT", 1), ("ATTITUDE", 1), ("COMMAND_LONG", 255), ("COMMAND_ACK", 1),
                ("AUTOPILOT_VERSION", 1), ("PARAM_VALUE", 1)]:
        assert seen.get(key, 0) > 0, key
    assert stamps == sorted(stamps)
    span_s = stamps[-1] - stamps[0]
    assert abs(span_s - snap[0][1]) < 1.5                      # the tlog runs on sim time
    seconds = {int(t - stamps[0]) for t in heartbeats}           # 1 Hz of sim time, every second present
    assert seconds >= set(range(int(span_s)))


def test_endpoint_refuses_bad_configuration(sitl):
    with pytest.raises(ValueError):
        MavlinkEndpoint(sitl.ap, ["udpin:127.0.0.1:0"], signing_key=b"short")
    taken = sitl.endpoint.local_addresses[0][1]
    with pytest.raises(OSError):
        MavlinkEndpoint(sitl.ap, [f"udpin:127.0.0.1:{taken}"])
    assert sitl.endpoint.handler_errors == sitl.endpoint.build_errors == 0
