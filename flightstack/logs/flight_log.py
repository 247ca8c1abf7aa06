"""The flight log: every control step and every event of a run, as Arrow IPC streams in a folder.

A log folder holds ``flight.arrow`` (one float64 row per control step, columns named by the caller) and
``events.arrow`` (``t_us`` int64, ``severity`` int8 in MAV_SEVERITY numbering, ``text`` string). Both
carry the run's metadata (seed, parameters, vehicle, ...) as JSON in their schema metadata. The format is
described in ``flightstack/logs/README.md``; any Arrow reader (pyarrow, polars, DuckDB) opens it.

The writer keeps one second of rows in a preallocated block and writes it as one record batch, flushed
to the OS at once, so a ``kill -9`` loses at most ``flush_rows`` rows and no events (power loss is not
covered: nothing is fsynced). The reader loads every complete batch of a cut or killed file and flags it
``truncated``.

Arrow IPC has no checksums, so a flipped byte in a value would read back as another value. Each record
batch therefore carries a CRC-32 of its values in its message's custom metadata, and the schema one of its
column names, types and metadata (other Arrow readers ignore both); the reader stops at the first batch
that fails its CRC, as at a cut, and refuses a schema that fails its own.
"""

from __future__ import annotations

import atexit
import json
import os
import weakref
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

FORMAT_VERSION = "2"                    # 2: CRC-32 on the schema and on every record batch
FLIGHT_FILE = "flight.arrow"
EVENTS_FILE = "events.arrow"

KEY_FORMAT = b"flightstack.format"
KEY_STREAM = b"flightstack.stream"      # "steps" or "events": catches swapped or foreign files
KEY_RUN = b"flightstack.run"
KEY_CRC = b"flightstack.crc32"          # schema metadata and every batch's custom metadata: decimal CRC-32

EVENT_FIELDS = [("t_us", pa.int64()), ("severity", pa.int8()), ("text", pa.string())]
SEVERITY_MAX = 7                        # MAV_SEVERITY_DEBUG; 0 is MAV_SEVERITY_EMERGENCY

# The Arrow IPC end-of-stream marker: continuation token 0xFFFFFFFF then a zero metadata length.
_EOS = b"\xff\xff\xff\xff\x00\x00\x00\x00"


class FlightLogError(ValueError):
    """A log file that is missing, is not an Arrow stream, or is not a flightstack log."""


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, os.PathLike):
        return os.fspath(obj)
    raise TypeError(f"run metadata value of type {type(obj).__name__} is not JSON serialisable")


def _schema_crc(schema: pa.Schema) -> bytes:
    """CRC-32 of the column names and types and of the schema metadata other than the CRC itself."""
    meta = schema.metadata or {}
    parts = [json.dumps([[f.name, str(f.type)] for f in schema]).encode()]
    parts += [key + b"=" + meta[key] for key in sorted(meta) if key != KEY_CRC]
    return str(zlib.crc32(b"\0".join(parts))).encode()


def _batch_crc(batch: pa.RecordBatch) -> bytes:
    """CRC-32 of a batch's values, column after column: fixed-width values as their bytes, strings as
    their length (4 bytes) and UTF-8 bytes. The batch must have no nulls (the writer writes none)."""
    crc = 0
    for column in batch.columns:
        if pa.types.is_string(column.type):
            for text in column.to_pylist():
                data = text.encode()
                crc = zlib.crc32(data, zlib.crc32(len(data).to_bytes(4, "little"), crc))
        else:
            crc = zlib.crc32(column.to_numpy(), crc)
    return str(crc).encode()


def _write_batch(writer: pa.ipc.RecordBatchStreamWriter, batch: pa.RecordBatch) -> None:
    """Write ``batch`` with its CRC in its message's custom metadata."""
    writer.write_batch(batch, custom_metadata={KEY_CRC: _batch_crc(batch)})


def _stream_schema(fields: list[tuple[str, pa.DataType]], stream: str, run_metadata: dict) -> pa.Schema:
    schema = pa.schema(fields, metadata={
        KEY_FORMAT: FORMAT_VERSION.encode(), KEY_STREAM: stream.encode(),
        KEY_RUN: json.dumps(run_metadata, sort_keys=True, default=_json_default).encode()})
    return schema.with_metadata({**schema.metadata, KEY_CRC: _schema_crc(schema)})


def _open_stream(path: Path, schema: pa.Schema, batch_bytes: int
                 ) -> tuple[pa.NativeFile, pa.ipc.RecordBatchStreamWriter]:
    """A file sink and a stream writer whose schema is already on disk; flush the sink after each batch.

    The IPC writer issues one small write per column buffer; a buffer large enough for a whole batch
    turns those into one system call per batch (about 2x faster at 120 columns). pyarrow writes the schema
    lazily with the first batch; an empty batch puts it (and so the run metadata) on disk at once, so
    even a run killed in its first second leaves a readable log.
    """
    raw = pa.OSFile(str(path), "wb")
    sink = pa.BufferedOutputStream(raw, batch_bytes + 65536)
    writer = pa.ipc.new_stream(sink, schema)
    _write_batch(writer, pa.RecordBatch.from_pylist([], schema=schema))
    sink.flush()
    return sink, writer


_open_writers: weakref.WeakSet[FlightLogWriter] = weakref.WeakSet()


@atexit.register
def _close_open_writers() -> None:
    for log_writer in list(_open_writers):
        log_writer.close()


class FlightLogWriter:
    """Writes one run's log folder. Single-threaded; use as a context manager or call :meth:`close`.

    ``columns`` names the float64 step columns (fixed for the run); ``flush_rows`` rows (one second of
    steps) are written per record batch. Existing log files in ``folder`` are overwritten. Writers still
    open at interpreter exit are closed then.
    """

    def __init__(self, folder: str | os.PathLike, columns: list[str], run_metadata: dict,
                 flush_rows: int = 400):
        columns = list(columns)
        if not columns:
            raise ValueError("a flight log needs at least one column")
        if len(set(columns)) != len(columns):
            dupes = sorted({c for c in columns if columns.count(c) > 1})
            raise ValueError(f"duplicate flight log columns: {dupes}")
        if not all(isinstance(c, str) and c for c in columns):
            raise ValueError("flight log column names must be non-empty strings")
        if flush_rows < 1:
            raise ValueError("flush_rows must be at least 1")
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.columns = columns
        self.flush_rows = int(flush_rows)
        self._ncols = len(columns)
        self._n = 0
        self._closed = False

        step_schema = _stream_schema([(c, pa.float64()) for c in columns], "steps", run_metadata)
        event_schema = _stream_schema(EVENT_FIELDS, "events", run_metadata)
        # Column-major block: column j is the contiguous slice block[j]. The batch below views it
        # without copying and is written again after every refill: the writer copies the bytes to the
        # OS synchronously, so overwriting the block afterwards cannot change what was written.
        self._block = np.zeros((self._ncols, self.flush_rows))
        block_buffer, n = pa.py_buffer(self._block), self.flush_rows
        columns_view = [pa.Array.from_buffers(pa.float64(), n, [None, block_buffer], offset=j * n)
                        for j in range(self._ncols)]
        self._batch = pa.RecordBatch.from_arrays(columns_view, schema=step_schema)
        self._event_schema = event_schema
        self._flight_sink, self._flight = _open_stream(self.folder / FLIGHT_FILE, step_schema,
                                                       self._block.nbytes)
        try:
            self._events_sink, self._events = _open_stream(self.folder / EVENTS_FILE, event_schema, 0)
        except BaseException:
            self._flight.close()
            self._flight_sink.close()
            raise
        _open_writers.add(self)

    def append(self, row: np.ndarray) -> None:
        """Add one control step: ``row[j]`` is the value of ``columns[j]``. Copies ``row``."""
        if len(row) != self._ncols:
            raise ValueError(f"flight log row has {len(row)} values, expected {self._ncols}")
        if self._closed:
            raise ValueError("flight log is closed")
        self._block[:, self._n] = row
        self._n += 1
        if self._n == self.flush_rows:
            _write_batch(self._flight, self._batch)
            self._flight_sink.flush()
            self._n = 0

    def event(self, t_us: int, severity: int, text: str) -> None:
        """Record an event (arming, mode change, failsafe ...); written to disk immediately."""
        if self._closed:
            raise ValueError("flight log is closed")
        if not 0 <= severity <= SEVERITY_MAX:
            raise ValueError(f"severity {severity} outside MAV_SEVERITY 0..{SEVERITY_MAX}")
        _write_batch(self._events, pa.RecordBatch.from_arrays(
            [pa.array([t_us], pa.int64()), pa.array([severity], pa.int8()), pa.array([text], pa.string())],
            schema=self._event_schema))
        self._events_sink.flush()

    def close(self) -> None:
        """Write the remaining rows and the end-of-stream markers. Safe to call more than once."""
        if self._closed:
            return
        self._closed = True
        _open_writers.discard(self)
        try:
            if self._n:
                _write_batch(self._flight, self._batch.slice(0, self._n))
            self._flight.close()
            self._events.close()
        finally:
            self._flight_sink.close()
            self._events_sink.close()

    def __enter__(self) -> FlightLogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True, slots=True)
class FlightLog:
    """A loaded log. ``truncated``: a stream ended without its end marker or with an incomplete,
    unreadable or damaged (CRC mismatch) message; ``unread_bytes`` counts what was skipped from there (under
    one batch after a kill)."""
    table: pa.Table
    events: pa.Table
    run: dict
    truncated: bool
    unread_bytes: int

    def column(self, name: str) -> np.ndarray:
        """One step column as a float64 array."""
        if name not in self.table.column_names:
            raise KeyError(f"no flight log column {name!r}")
        return self.table.column(name).to_numpy()

    def __len__(self) -> int:
        return self.table.num_rows


@dataclass(frozen=True, slots=True)
class _Stream:
    table: pa.Table
    run: dict
    truncated: bool
    unread_bytes: int


def _read_stream(path: Path, stream: str) -> _Stream:
    try:
        data = path.read_bytes()
    except OSError as e:
        raise FlightLogError(f"{path}: cannot read ({e.strerror or e})") from None
    source = pa.BufferReader(pa.py_buffer(data))
    try:
        reader = pa.ipc.open_stream(source)
    except (pa.ArrowException, OSError) as e:
        raise FlightLogError(f"{path}: not an Arrow IPC stream or its schema is unreadable ({e})") from None
    schema = reader.schema
    run = _check_schema(path, schema, stream)

    batches = []
    end = source.tell()
    truncated = True
    while True:
        try:
            batch, custom = reader.read_next_batch_with_custom_metadata()
            batch.validate(full=True)
        except StopIteration:
            # The reader also stops quietly at a clean end of file without the marker (a killed writer).
            truncated = data[end:end + len(_EOS)] != _EOS
            break
        except (pa.ArrowException, OSError):
            break
        if (custom is None or any(c.null_count for c in batch.columns)
                or custom.get(KEY_CRC) != _batch_crc(batch)):
            break                                    # damaged: what it and the rest of the file hold is unread
        end = source.tell()
        if batch.num_rows:
            batches.append(batch)
    unread = len(data) - end - (0 if truncated else len(_EOS))
    return _Stream(pa.Table.from_batches(batches, schema=schema), run, truncated, unread)


def _check_schema(path: Path, schema: pa.Schema, stream: str) -> dict:
    try:
        names = schema.names
    except UnicodeDecodeError:
        raise FlightLogError(f"{path}: column names are not UTF-8 (corrupt schema)") from None
    meta = schema.metadata or {}
    if meta.get(KEY_STREAM) != stream.encode():
        raise FlightLogError(f"{path}: not a flightstack {stream} log (schema metadata lacks "
                             f"{KEY_STREAM.decode()}={stream})")
    if meta.get(KEY_FORMAT) != FORMAT_VERSION.encode():
        raise FlightLogError(f"{path}: unsupported flight log format {meta.get(KEY_FORMAT)!r}, "
                             f"this reader reads {FORMAT_VERSION}")
    if meta.get(KEY_CRC) != _schema_crc(schema):
        raise FlightLogError(f"{path}: schema or run metadata damaged (CRC-32 mismatch)")
    if stream == "steps":
        wrong = [n for n, f in zip(names, schema) if f.type != pa.float64()]
        if wrong:
            raise FlightLogError(f"{path}: step columns not float64: {wrong}")
    elif list(zip(names, schema.types)) != EVENT_FIELDS:
        raise FlightLogError(f"{path}: event schema is {names}, expected t_us, severity, text")
    try:
        run = json.loads(meta.get(KEY_RUN, b"{}"))
    except ValueError as e:
        raise FlightLogError(f"{path}: run metadata is not JSON ({e})") from None
    if not isinstance(run, dict):
        raise FlightLogError(f"{path}: run metadata is not a JSON object")
    return run


def read_flight_log(folder: str | os.PathLike) -> FlightLog:
    """Load a log folder written by :class:`FlightLogWriter`, including one whose writer was killed or
    whose files were cut short. Raises :class:`FlightLogError` for anything it cannot read."""
    folder = Path(folder)
    steps = _read_stream(folder / FLIGHT_FILE, "steps")
    events = _read_stream(folder / EVENTS_FILE, "events")
    return FlightLog(table=steps.table, events=events.table, run=steps.run,
                     truncated=steps.truncated or events.truncated,
                     unread_bytes=steps.unread_bytes + events.unread_bytes)
