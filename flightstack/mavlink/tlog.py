"""The telemetry log: every MAVLink message sent and received, in pymavlink's ``.tlog`` format.

Each record is an 8-byte big-endian timestamp in microseconds since the Unix epoch followed by the raw
frame, which ``mavlogdump.py``, MAVExplorer and ``mavutil.mavlink_connection(path)`` read. Timestamps are
the run's start (wall clock, taken once) plus *sim* time, so a replay shows the flight on the simulated
time axis and two runs with the same seed and inputs give the same telemetry timeline. The file is
flushed about once a second (wall), so it survives a killed process.
"""

from __future__ import annotations

import os
import struct
import time
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

TLOG_FILE = "flight.tlog"
FLUSH_EVERY_S = 1.0
_STAMP = struct.Struct(">Q")


class _Sink:
    """File-like target of the tlog's own encoder (so logged frames carry their own sequence numbers)."""

    def __init__(self) -> None:
        self.last = b""

    def write(self, buf: bytes) -> None:
        self.last = buf


class TlogWriter:
    def __init__(self, path: str | os.PathLike, system_id: int, component_id: int, epoch_us: int | None = None):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "ab")
        self.epoch_us = int(time.time() * 1e6) if epoch_us is None else epoch_us
        self._sink = _Sink()
        self._system_id = system_id
        self._mav = mavlink2.MAVLink(self._sink, system_id, component_id)
        self._component_mavs: dict[int, mavlink2.MAVLink] = {}
        self._next_flush_s = time.monotonic() + FLUSH_EVERY_S

    def write_raw(self, t_us: int, frame: bytes) -> None:
        self._file.write(_STAMP.pack(self.epoch_us + t_us))
        self._file.write(frame)

    def write_message(self, t_us: int, msg: mavlink2.MAVLink_message, component_id: int | None = None) -> None:
        """Log ``msg`` as sent by the autopilot, or by another onboard ``component_id``."""
        mav = self._mav
        if component_id is not None and component_id != mav.srcComponent:
            mav = self._component_mavs.get(component_id) or self._component_mavs.setdefault(
                component_id, mavlink2.MAVLink(self._sink, self._system_id, component_id))
        mav.send(msg)
        self.write_raw(t_us, self._sink.last)

    def maybe_flush(self, wall_s: float) -> None:
        if wall_s >= self._next_flush_s:
            self._next_flush_s = wall_s + FLUSH_EVERY_S
            self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._file.close()
