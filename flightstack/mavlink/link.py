"""One MAVLink conversation partner: its encoder (sequence numbers, signing), its parser, its counters.

Malformed input never raises out of :meth:`Link.receive`: garbage, bad CRCs, bad lengths and truncated
frames are counted as bad, unknown message ids as unknown, and a datagram that ends inside a frame has
its leftover bytes dropped, so one truncated datagram cannot swallow the next.

Between :meth:`Link.begin_batch` and :meth:`Link.end_batch` (one telemetry pass) frames are collected and
written together, whole frames, several to a datagram of at most ``MAX_BATCH_BYTES`` (as ArduPilot's
packetised UDP ports send them; MAVLink parsers read every frame of a datagram): one system call and one
wake-up of the ground station per pass, not per message.
"""

from __future__ import annotations

from collections.abc import Callable

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from flightstack.mavlink.signing import SigningMAVLink, signing_timestamp_now

STREAM_MSGS_PER_S = 5000.0      # per link, wall time: ~200 kB/s, far above default telemetry at speedup 50
STREAM_BURST = 500
MAX_FRAME_BYTES = 280           # longest MAVLink 2 frame (signed, 255-byte payload)
MAX_BATCH_BYTES = 1400          # frames coalesced into one write: a datagram under an Ethernet MTU


def _next_marker(data: bytes, pos: int) -> int:
    """Index of the next MAVLink start byte (0xFD v2, 0xFE v1) from ``pos``, -1 if none."""
    v2, v1 = data.find(b"\xfd", pos), data.find(b"\xfe", pos)
    return v1 if v2 < 0 else v2 if v1 < 0 else min(v1, v2)


def _frame_size(data: bytes, start: int) -> int | None:
    """Length of the frame starting at ``start`` from its header; None if the header is incomplete, 0 if
    it cannot be one (MAVLink 2 defines only the signed bit of ``incompat_flags``)."""
    if start + 3 > len(data):
        return None
    if data[start] == mavlink2.PROTOCOL_MARKER_V2:
        flags = data[start + 2]
        if flags & ~mavlink2.MAVLINK_IFLAG_SIGNED:
            return 0
        signed = flags & mavlink2.MAVLINK_IFLAG_SIGNED
        return mavlink2.HEADER_LEN_V2 + data[start + 1] + 2 + (mavlink2.MAVLINK_SIGNATURE_BLOCK_LEN if signed else 0)
    return mavlink2.HEADER_LEN_V1 + data[start + 1] + 2


class Link:
    def __init__(self, name: str, write: Callable[[bytes], bool], datagram: bool, system_id: int,
                 component_id: int, signing_key: bytes | None = None, link_id: int = 0):
        self.name = name
        self.datagram = datagram
        self._write = write
        self._system_id, self._signing_key, self._link_id = system_id, signing_key, link_id
        self.mav = self._make_mav(component_id)
        self._component_mavs: dict[int, SigningMAVLink] = {}     # other onboard components sending here
        self.schedule = None                      # StreamSchedule, set by the endpoint
        self.rx_messages = 0
        self.rx_bad = 0
        self.rx_unknown = 0
        self.rx_unsigned_rejected = 0
        self.tx_messages = 0
        self.tx_dropped = 0
        self.tx_errors = 0
        self.stream_skipped = 0
        self.last_error = ""
        self._pending = b""                       # a stream's incomplete trailing frame
        self._batch: list[bytes] | None = None    # frames held for one write, between begin/end_batch
        self._tokens = float(STREAM_BURST)
        self._tokens_s: float | None = None

    def _make_mav(self, component_id: int) -> SigningMAVLink:
        mav = SigningMAVLink(self, self._system_id, component_id)
        mav.robust_parsing = True
        if self._signing_key is not None:
            s = mav.signing
            s.secret_key = self._signing_key
            s.sign_outgoing = True
            s.link_id = self._link_id & 0xFF
            s.timestamp = signing_timestamp_now()
            s.allow_unsigned_callback = lambda _mav, _msg_id: True     # policy is applied per message later
        return mav

    def write(self, buf: bytes) -> None:
        """pymavlink's ``MAVLink.send`` writes the packed frame here."""
        if self._batch is not None:
            self._batch.append(buf)
        elif self._write(buf):
            self.tx_messages += 1
        else:
            self.tx_dropped += 1

    def begin_batch(self) -> None:
        """Hold the frames sent from now on until :meth:`end_batch`."""
        if self._batch is None:
            self._batch = []

    def end_batch(self) -> None:
        """Write the held frames, as few writes of at most ``MAX_BATCH_BYTES`` as fit them (a frame is
        never split); a write that fails counts all its frames as dropped."""
        frames, self._batch = self._batch, None
        if not frames:
            return
        start, size = 0, 0
        for i, frame in enumerate(frames):
            if size + len(frame) > MAX_BATCH_BYTES and i > start:
                self._write_frames(frames, start, i)
                start, size = i, 0
            size += len(frame)
        self._write_frames(frames, start, len(frames))

    def _write_frames(self, frames: list[bytes], start: int, end: int) -> None:
        buf = frames[start] if end == start + 1 else b"".join(frames[start:end])
        if self._write(buf):
            self.tx_messages += end - start
        else:
            self.tx_dropped += end - start

    def send(self, msg: mavlink2.MAVLink_message, component_id: int | None = None) -> None:
        """Send ``msg`` from the autopilot, or from another onboard ``component_id`` (its own sequence
        numbers and signing stream, as a separate component has)."""
        mav = self.mav
        if component_id is not None and component_id != mav.srcComponent:
            mav = self._component_mavs.get(component_id) or self._component_mavs.setdefault(
                component_id, self._make_mav(component_id))
        try:
            mav.send(msg)
        except Exception as exc:                  # noqa: BLE001 — a field out of range is a bug, not a crash
            self.tx_errors += 1
            self.last_error = f"sending {msg.get_type()}: {exc!r}"

    def stream_allowance(self, n: int, wall_s: float) -> bool:
        """Token bucket on streamed telemetry (wall time): True if ``n`` more messages fit the link's cap.
        Replies are never limited; streams at high rates × a high speedup are thinned instead."""
        if self._tokens_s is not None:
            self._tokens = min(STREAM_BURST, self._tokens + (wall_s - self._tokens_s) * STREAM_MSGS_PER_S)
        self._tokens_s = wall_s
        if self._tokens < n:
            return False
        self._tokens -= n
        return True

    def refresh_signing_clock(self) -> None:
        """Keep the signing timestamp at wall time so a newly connecting GCS accepts our stream."""
        for mav in (self.mav, *self._component_mavs.values()):
            s = mav.signing
            if s.secret_key is not None:
                s.timestamp = max(s.timestamp, signing_timestamp_now())

    def receive(self, data: bytes) -> list[mavlink2.MAVLink_message]:
        """Parse bytes from the peer; returns the good, known messages (bad and unknown ones are counted).

        Frames are cut out here, by their start byte and declared length (bytes.find runs in C), and each
        candidate is decoded by pymavlink on its own. pymavlink's own resynchronisation walks garbage one
        byte per Python loop turn, which lets a hostile sender buy ~0.15 µs of our loop time per byte.
        A candidate that fails to decode is skipped by one byte, so a real frame behind a false start
        byte is still found."""
        buf = self._pending + data if self._pending else data
        good: list[mavlink2.MAVLink_message] = []
        pos, n = 0, len(buf)
        while pos < n:
            start = _next_marker(buf, pos)
            if start != pos:
                self.rx_bad += 1                  # a run of bytes that is no frame
                if start < 0:
                    pos = n
                    break
            size = _frame_size(buf, start)
            if size == 0:                         # impossible header: not a frame start after all
                self.rx_bad += 1
                pos = start + 1
                continue
            if size is None or start + size > n:
                pos = start                       # incomplete: the rest may follow (streams only)
                break
            msg = self._decode(buf[start:start + size])
            if msg is None:
                pos = start + 1
            else:
                pos = start + size
                if isinstance(msg, mavlink2.MAVLink_unknown):
                    self.rx_unknown += 1
                else:
                    self.rx_messages += 1
                    good.append(msg)
        rest = buf[pos:]
        if rest and self.datagram:
            self.rx_bad += 1                      # a datagram ending inside a frame
            rest = b""
        self._pending = bytes(rest[-MAX_FRAME_BYTES:])
        return good

    def _decode(self, frame: bytes) -> mavlink2.MAVLink_message | None:
        mav = self.mav
        try:
            msgs = mav.parse_buffer(frame) or []
        except Exception:                         # noqa: BLE001 — hostile input must never escape
            msgs = []
        if mav.buf_len():
            mav.buf, mav.buf_index = bytearray(), 0  # pymavlink has no public reset; its parser's start state
            mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        if len(msgs) != 1 or isinstance(msgs[0], mavlink2.MAVLink_bad_data):
            self.rx_bad += 1
            return None
        return msgs[0]
