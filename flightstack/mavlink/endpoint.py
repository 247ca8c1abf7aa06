"""The MAVLink endpoint: links, dispatch to the microservices, telemetry streams, the tlog.

Call :meth:`MavlinkEndpoint.update` after every control cycle (the SITL does it from a step hook). It never
blocks: sockets are polled — non-blocking, bounded per poll — at most every ``POLL_INTERVAL_S`` of wall
time, so a fast simulation pays for a poll every few steps; and while a paced simulation waits for the
wall clock it waits in :meth:`MavlinkEndpoint.idle`, which answers the moment a request arrives.

Clocks:

* **Telemetry streams run on sim time** (as ArduPilot SITL's): at ``--speedup 10`` a 4 Hz stream arrives 40
  times per wall second, and the tlog of a run holds the same telemetry at the same sim times every time.
  A pass's messages are packed once (shared by every link) and written to each link in one go, several
  frames to a datagram (:meth:`Link.end_batch`).
* **Everything that waits on a ground station runs on wall time** — the link-loss failsafe, the offboard
  and joystick setpoint timeouts, the mission protocol's retries, the parameter download pace — because
  the ground station lives on wall time: a GCS sending heartbeats at 1 Hz of wall time at
  ``--speedup 10`` arrives every 10 s of sim time and must not look lost.

System id 1, component MAV_COMP_ID_AUTOPILOT1 by default. Messages addressed to another system or
component are ignored, as are, with signing on, unsigned or badly signed state-changing ones
(:mod:`flightstack.mavlink.signing`). A handler that fails on odd input is counted and reported, never
raised into the control loop.
"""

from __future__ import annotations

import itertools
import select
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Protocol

from pymavlink.dialects.v20 import ardupilotmega as m

from flightstack.autopilot import Autopilot
from flightstack.events import Event, Severity
from flightstack.mavlink.commands import Command, CommandService, command_name
from flightstack.mavlink.ftp import ftp_nak
from flightstack.mavlink.link import Link
from flightstack.mavlink.link_failsafe import GcsFailsafe
from flightstack.mavlink.messages import NN_COMPONENT_ID, Telemetry, TruthLike, statustext_chunks
from flightstack.mavlink.mission_service import MissionService
from flightstack.mavlink.offboard import Offboard
from flightstack.mavlink.params_service import ParamService
from flightstack.mavlink.signing import READ_ONLY_COMMANDS, needs_signature
from flightstack.mavlink.streams import DEFAULT_RATES_HZ, StreamSchedule, group_members, interval_us
from flightstack.mavlink.tlog import TlogWriter
from flightstack.mavlink.transport import open_transport, parse_url
from flightstack.sensor_sample import SensorSample

DEFAULT_URLS = ("udpout:127.0.0.1:14550", "udpout:127.0.0.1:14540")   # as PX4 SITL
POLL_INTERVAL_S = 0.002
SIGNING_CLOCK_EVERY_S = 1.0
WARN_REPEAT_S = 2.0              # the same warning text goes out at most this often
DUPLICATE_WINDOW_S = 3.0         # a COMMAND_LONG retransmission (confirmation > 0) within it is not re-run
CONTROLLER_HEARTBEAT = "controller heartbeat"   # its key among a stream pass's built messages
ACK_FOR_SET_MODE = m.MAVLINK_MSG_ID_SET_MODE   # ArduPilot answers SET_MODE with COMMAND_ACK(command=11)


class Wire(Protocol):
    """What stands between the endpoint and its sockets, where one is set (a simulator's link faults: loss
    and latency): every datagram received passes through :meth:`inbound` before ``deliver``, every one sent
    through :meth:`outbound` before ``write`` (True: gone on the air, as a socket's write says)."""

    def inbound(self, link: Link, data: bytes, deliver: Callable[[Link, bytes], None]) -> None: ...

    def outbound(self, link: Link, data: bytes, write: Callable[[bytes], bool]) -> bool: ...


class MavlinkEndpoint:
    def __init__(self, autopilot: Autopilot, urls: Sequence[str] = DEFAULT_URLS, *,
                 signing_key: bytes | None = None, tlog_path: str | Path | None = None,
                 truth: Callable[[], TruthLike] | None = None,
                 truth_origin: tuple[float, float, float] | None = None,
                 system_id: int = 1, component_id: int = m.MAV_COMP_ID_AUTOPILOT1):
        if signing_key is not None and len(signing_key) != 32:
            raise ValueError("a MAVLink signing key is 32 bytes")
        self.autopilot = autopilot
        self.system_id, self.component_id = system_id, component_id
        self.signing_key = signing_key
        self.links: list[Link] = []
        self.wire: Wire | None = None
        self._link_ids = itertools.count()
        epoch_us = int(time.time() * 1e6) - autopilot.t_us
        self.tlog = TlogWriter(tlog_path, system_id, component_id, epoch_us) if tlog_path is not None else None
        self.failsafe = GcsFailsafe(autopilot)
        self.offboard = Offboard(autopilot, self.warn)
        self.mission = MissionService(autopilot, self._service_send)
        self.telemetry = Telemetry(autopilot, system_id, epoch_us, truth, truth_origin, self.mission,
                                   self._link_errors, lambda: self.failsafe.lost)
        self.params = ParamService(autopilot.params, self.reply, self.broadcast, self.warn)
        self.commands = CommandService(self)
        self._available = frozenset(self.telemetry.builders)
        self._defaults_us = {k: interval_us(hz) for k, hz in DEFAULT_RATES_HZ.items() if k in self._available}
        self._tlog_schedule = StreamSchedule(self._defaults_us, self._available) if self.tlog else None
        self._handlers: dict[int, Callable[[object, Link], None]] = {
            m.MAVLINK_MSG_ID_HEARTBEAT: self._on_heartbeat,
            m.MAVLINK_MSG_ID_COMMAND_LONG: self._on_command,
            m.MAVLINK_MSG_ID_COMMAND_INT: self._on_command,
            m.MAVLINK_MSG_ID_SET_MODE: self._on_set_mode,
            m.MAVLINK_MSG_ID_PARAM_REQUEST_LIST: self.params.request_list,
            m.MAVLINK_MSG_ID_PARAM_REQUEST_READ: self.params.request_read,
            m.MAVLINK_MSG_ID_PARAM_SET: self.params.set,
            m.MAVLINK_MSG_ID_REQUEST_DATA_STREAM: self._on_request_data_stream,
            m.MAVLINK_MSG_ID_TIMESYNC: self._on_timesync,
            m.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL: lambda msg, link: self.reply(link, ftp_nak(msg)),
            m.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
                lambda msg, link: self.offboard.position_target_local(msg, self._wall_s),
            m.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT:
                lambda msg, link: self.offboard.position_target_global(msg, self._wall_s),
            m.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET: lambda msg, link: self.offboard.attitude_target(msg, self._wall_s),
            m.MAVLINK_MSG_ID_MANUAL_CONTROL: lambda msg, link: self.offboard.manual_control(msg, self._wall_s),
            m.MAVLINK_MSG_ID_RC_CHANNELS_OVERRIDE: lambda msg, link: self.offboard.rc_override(msg, self._wall_s),
        }
        self._events: list[Event] = []
        self._after_ack: list[tuple[Link, m.MAVLink_message]] = []
        self._recent_commands: dict[tuple[Link, int, int], tuple[Command, object, float]] = {}
        self._warned: dict[str, float] = {}
        self._statustext_id = 0
        self._home_sent: tuple[float, float, float] | None = None
        self._wall_s = time.monotonic()
        self._next_poll_s = 0.0
        self._next_signing_s = 0.0
        self._next_stream_us = 0
        self.handler_errors = 0
        self.build_errors = 0
        self.last_error = ""
        self.transports = []
        try:
            for url in urls:
                self.transports.append(open_transport(parse_url(url), self._make_link, self._drop_link))
        except (OSError, ValueError):
            self.close()
            raise
        autopilot.events.subscribe(self._events.append)

    # ------------------------------------------------------------------ links
    def _make_link(self, name: str, write: Callable[[bytes], bool], datagram: bool) -> Link:
        def send(data: bytes) -> bool:
            wire = self.wire
            return write(data) if wire is None else wire.outbound(link, data, write)

        link = Link(name, send, datagram, self.system_id, self.component_id, self.signing_key,
                    next(self._link_ids))
        link.schedule = StreamSchedule(self._defaults_us, self._available)
        self.links.append(link)
        self._next_stream_us = 0
        return link

    def _drop_link(self, link: Link) -> None:
        if link in self.links:
            self.links.remove(link)
        self.params.forget(link)
        for key in [k for k in self._recent_commands if k[0] is link]:
            del self._recent_commands[key]

    def _link_errors(self) -> tuple[int, int]:
        bad = sum(link.rx_bad for link in self.links)
        return bad, bad + sum(link.rx_messages + link.rx_unknown for link in self.links)

    @property
    def local_addresses(self) -> list[tuple[str, int]]:
        """Bound (host, port) of every transport — the real port where a URL asked for port 0."""
        return [t.local_address for t in self.transports]

    # ------------------------------------------------------------------ sending
    def reply(self, link: Link, msg: m.MAVLink_message) -> None:
        link.send(msg)
        if self.tlog is not None:
            self.tlog.write_message(self.autopilot.t_us, msg)

    def broadcast(self, msg: m.MAVLink_message) -> None:
        for link in self.links:
            link.send(msg)
        if self.tlog is not None:
            self.tlog.write_message(self.autopilot.t_us, msg)

    def reply_after_ack(self, link: Link, msg: m.MAVLink_message) -> None:
        """A message a command asked for, sent right after the command's COMMAND_ACK."""
        self._after_ack.append((link, msg))

    def _service_send(self, msg: m.MAVLink_message, link: Link | None) -> None:
        if link is None:
            self.broadcast(msg)
        else:
            self.reply(link, msg)

    def statustext(self, severity: int, text: str) -> None:
        self._statustext_id = self._statustext_id % 65535 + 1
        for chunk in statustext_chunks(severity, text, self._statustext_id):
            self.broadcast(chunk)

    def warn(self, text: str) -> None:
        """A rate-limited STATUSTEXT warning (for input problems that may repeat at the input's rate)."""
        last = self._warned.get(text)
        if last is not None and self._wall_s - last < WARN_REPEAT_S:
            return
        if len(self._warned) > 256:
            self._warned.clear()
        self._warned[text] = self._wall_s
        self.statustext(m.MAV_SEVERITY_WARNING, text)

    # ------------------------------------------------------------------ the per-cycle hook
    def update(self, sample: SensorSample) -> None:
        """Call once per control cycle, after ``autopilot.step(sample)``."""
        self.telemetry.observe(sample)
        now = time.monotonic()
        if now >= self._next_poll_s:
            self._poll(now)
        if self._events:
            self._flush_events()
        if sample.t_us >= self._next_stream_us:
            self._stream(sample.t_us, now)

    def idle(self, seconds: float) -> None:
        """Wait ``seconds`` of wall time, serving the links whenever data arrives (the SITL pacer's sleep:
        at ``--speedup 1`` a request is answered at once rather than at the next burst of steps)."""
        deadline = time.monotonic() + seconds
        while (left := deadline - time.monotonic()) > 0:
            ready, _, _ = select.select([s for t in self.transports for s in t.sockets()], [], [], left)
            if ready:
                self._poll(time.monotonic())
                if self._events:
                    self._flush_events()

    def _poll(self, now: float) -> None:
        self._wall_s = now
        self._next_poll_s = now + POLL_INTERVAL_S
        for transport in self.transports:
            transport.poll(now, self._receive)
        self.failsafe.poll(now)
        self.offboard.poll(now)
        self.params.poll(now)
        self.mission.poll(now)
        self._announce_home()
        if now >= self._next_signing_s and self.signing_key is not None:
            self._next_signing_s = now + SIGNING_CLOCK_EVERY_S
            for link in self.links:
                link.refresh_signing_clock()
        for transport in self.transports:
            transport.flush()
        if self.tlog is not None:
            self.tlog.maybe_flush(now)

    def _flush_events(self) -> None:
        while self._events:                       # pop one by one: events may arrive from other threads
            e = self._events.pop(0)
            self.statustext(int(e.severity), e.text)

    def _announce_home(self) -> None:
        home = tuple(self.autopilot.home_ned_m.tolist())      # floats: cheaper than numpy scalars
        if home != self._home_sent and self.autopilot.estimator.origin is not None:
            self._home_sent = home
            msg = self._build(m.MAVLINK_MSG_ID_HOME_POSITION)
            if msg is not None:
                self.broadcast(msg)

    def _build(self, msg_id: int) -> m.MAVLink_message | None:
        try:
            return self.telemetry.builders[msg_id]()
        except Exception as exc:                  # noqa: BLE001 — a telemetry bug must not stop the vehicle
            self.build_errors += 1
            self.last_error = f"building message {msg_id}: {exc!r}"
            return None

    def _stream(self, t_us: int, wall_s: float) -> None:
        built: dict[int, m.MAVLink_message | None] = {}
        for link in self.links:
            due = link.schedule.due(t_us)
            if due and not link.stream_allowance(len(due), wall_s):
                link.stream_skipped += len(due)
                due = [m.MAVLINK_MSG_ID_HEARTBEAT] if m.MAVLINK_MSG_ID_HEARTBEAT in due else []
            if not due:
                continue
            link.begin_batch()                    # the pass's frames go out together (Link.end_batch)
            try:
                for msg_id in due:
                    if msg_id not in built:
                        built[msg_id] = self._build(msg_id)
                    msg = built[msg_id]
                    if msg is not None:
                        link.send(msg)
                if m.MAVLINK_MSG_ID_HEARTBEAT in due:
                    self._send_controller_heartbeat(link.send, built)
            finally:
                link.end_batch()
        if self.tlog is not None:
            for msg_id in self._tlog_schedule.due(t_us):
                if msg_id not in built:
                    built[msg_id] = self._build(msg_id)
            for msg in built.values():
                if msg is not None:
                    self.tlog.write_message(t_us, msg)
            if m.MAVLINK_MSG_ID_HEARTBEAT in built:
                self._send_controller_heartbeat(lambda msg, c: self.tlog.write_message(t_us, msg, c), built)
        schedules = [link.schedule for link in self.links]
        if self._tlog_schedule is not None:
            schedules.append(self._tlog_schedule)
        self._next_stream_us = min((s.next_due_us for s in schedules), default=t_us + 1_000_000)

    def _send_controller_heartbeat(self, send: Callable, built: dict) -> None:
        """The neural controller's own HEARTBEAT (from its component) beside the autopilot's."""
        if CONTROLLER_HEARTBEAT not in built:
            try:
                built[CONTROLLER_HEARTBEAT] = self.telemetry.controller_heartbeat()
            except Exception as exc:              # noqa: BLE001 — a telemetry bug must not stop the vehicle
                self.build_errors += 1
                self.last_error = f"building the controller heartbeat: {exc!r}"
                built[CONTROLLER_HEARTBEAT] = None
        msg = built[CONTROLLER_HEARTBEAT]
        if msg is not None:
            send(msg, NN_COMPONENT_ID)

    # ------------------------------------------------------------------ receiving
    def _receive(self, link: Link, data: bytes) -> None:
        wire = self.wire
        if wire is None:
            self._deliver(link, data)
        else:
            wire.inbound(link, data, self._deliver)

    def _deliver(self, link: Link, data: bytes) -> None:
        for msg in link.receive(data):
            try:
                self._dispatch(msg, link)
            except Exception as exc:              # noqa: BLE001 — odd input must never reach the control loop
                self.handler_errors += 1
                self.last_error = f"{msg.get_type()}: {exc!r}"
                self.warn(f"MAVLink: could not handle {msg.get_type()}")

    def _addressed_to_us(self, msg) -> bool:
        target = getattr(msg, "target_system", getattr(msg, "target", 0))
        if target not in (0, self.system_id):
            return False
        return getattr(msg, "target_component", 0) in (0, self.component_id)

    def _dispatch(self, msg, link: Link) -> None:
        if self.tlog is not None:
            self.tlog.write_raw(self.autopilot.t_us, bytes(msg.get_msgbuf()))
        if msg.get_srcSystem() == self.system_id and msg.get_srcComponent() == self.component_id:
            return                                # our own traffic looped back
        if not self._addressed_to_us(msg):
            return
        if self.signing_key is not None and not msg.get_signed() and needs_signature(msg):
            link.rx_unsigned_rejected += 1
            return
        if self.mission.handle(msg, link):
            return
        handler = self._handlers.get(msg.get_msgId())
        if handler is not None:
            handler(msg, link)

    def _on_heartbeat(self, msg, link: Link) -> None:
        if msg.type == m.MAV_TYPE_GCS:
            self.failsafe.heartbeat(self._wall_s)

    def _on_command(self, msg, link: Link) -> None:
        cmd = Command.from_msg(msg)
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        key = (link, *src)
        recent = self._recent_commands.get(key)
        if (msg.get_type() == "COMMAND_LONG" and msg.confirmation > 0 and recent is not None
                and recent[0] == cmd and self._wall_s - recent[2] < DUPLICATE_WINDOW_S):
            result = recent[1]                    # a retransmission of a command already executed
        else:
            events_before = len(self.autopilot.events.history)
            result = self.commands.execute(cmd, link)
            self._recent_commands[key] = (cmd, result, self._wall_s)
            if (not result.ok and result.reason and cmd.command not in READ_ONLY_COMMANDS
                    and len(self.autopilot.events.history) == events_before):
                self.autopilot.events.emit(self.autopilot.t_us, Severity.WARNING,
                                           f"{command_name(cmd.command)}: {result.reason}")
        self.reply(link, m.MAVLink_command_ack_message(cmd.command, int(result.result), 0, 0, *src))
        self._send_after_ack()
        self._next_stream_us = 0                  # SET_MESSAGE_INTERVAL may have moved a due time

    def _send_after_ack(self) -> None:
        while self._after_ack:
            self.reply(*self._after_ack.pop(0))

    def _on_set_mode(self, msg, link: Link) -> None:
        result = self.commands.set_mode(msg.base_mode, msg.custom_mode)
        self.reply(link, m.MAVLink_command_ack_message(ACK_FOR_SET_MODE, int(result.result), 0, 0,
                                                       msg.get_srcSystem(), msg.get_srcComponent()))

    def _on_request_data_stream(self, msg, link: Link) -> None:
        rate = msg.req_message_rate if msg.start_stop else 0
        for msg_id in group_members(msg.req_stream_id):
            link.schedule.set_interval(msg_id, 1e6 / rate if rate > 0 else -1, self.autopilot.t_us)
        self._next_stream_us = 0

    def _on_timesync(self, msg, link: Link) -> None:
        if msg.tc1 == 0:
            self.reply(link, m.MAVLink_timesync_message(self.autopilot.t_us * 1000, msg.ts1))

    # ------------------------------------------------------------------ shutdown
    def close(self) -> None:
        for transport in self.transports:
            transport.close()
        self.transports = []
        if self.tlog is not None:
            self.tlog.close()
