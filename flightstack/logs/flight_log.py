"""The flight log: every control step and every event of a run, as Arrow IPC streams in a folder.

A log folder holds ``flight.arrow`` (one row per control step, columns named by the caller, each stored
as float64, float32 or a small integer by the rule in :mod:`flightstack.logs.column_types`, its buffers
LZ4-compressed by Arrow IPC's own buffer compression) and ``events.arrow`` (``t_us`` int64, ``severity``
int8 in MAV_SEVERITY numbering, ``text`` string). Both carry the run's metadata (seed, parameters,
vehicle, ...) as JSON in their schema metadata. The format is described in ``flightstack/logs/README.md``;
any Arrow reader (pyarrow, polars, DuckDB) opens it.

The writer keeps one second of rows in a preallocated block and writes it as one record batch, compressed
and flushed to the OS at once, so a ``kill -9`` loses at most ``flush_rows`` rows and no events (power
loss is not covered: nothing is fsynced). The reader loads every complete batch of a cut or killed file
and flags it ``truncated``.

Arrow IPC has no checksums, so a flipped byte in a value would read back as another value. Each record
batch therefore carries a CRC-32 of its values (as stored, before compression) in its message's custom
metadata, and the schema one of its column names, types and metadata (other Arrow readers ignore both);
the reader stops at the first batch that fails its CRC or its decompression, as at a cut, and refuses a
schema that fails its own.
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

from flightstack.logs.column_types import STEP_TYPES, step_column_type

FORMAT_VERSION = "3"                    # 3: typed step columns, compressed; 2: float64, uncompressed, with CRCs
READ_VERSIONS = ("2", "3")              # what read_flight_log opens
STEP_COMPRESSION = "lz4"                # Arrow IPC buffer codec of flight.arrow (LZ4_FRAME; README: why)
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


def _open_stream(path: Path, schema: pa.Schema, batch_bytes: int, compression: str | pa.Codec | None = None
                 ) -> tuple[pa.NativeFile, pa.ipc.RecordBatchStreamWriter]:
    """A file sink and a stream writer whose schema is already on disk; flush the sink after each batch.

    The IPC writer issues one small write per column buffer; a buffer large enough for a whole batch
    turns those into one system call per batch (about 2x faster at 120 columns). pyarrow writes the schema
    lazily with the first batch; an empty batch puts it (and so the run metadata) on disk at once, so
    even a run killed in its first second leaves a readable log.
    """
    raw = pa.OSFile(str(path), "wb")
    sink = pa.BufferedOutputStream(raw, batch_bytes + 65536)
    # one thread: handing a second's buffers to Arrow's pool cost more than compressing them (3x for LZ4)
    options = pa.ipc.IpcWriteOptions(compression=compression, use_threads=False)
    writer = pa.ipc.new_stream(sink, schema, options=options)
    _write_batch(writer, pa.RecordBatch.from_pylist([], schema=schema))
    sink.flush()
    return sink, writer


_open_writers: weakref.WeakSet[FlightLogWriter] = weakref.WeakSet()


@atexit.register
def _close_open_writers() -> None:
    for log_writer in list(_open_writers):
        log_writer.close()


class _TypeGroup:
    """The step columns stored as one Arrow type: their positions in the row and a column-major block that
    the writer's record batch views (column ``k`` of the group is the contiguous slice ``block[k]``)."""

    def __init__(self, arrow_type: pa.DataType, positions: list[int], rows: int):
        self.type = arrow_type
        self.positions = np.array(positions)
        self.block = np.zeros((len(positions), rows), dtype=arrow_type.to_pandas_dtype())
        self.exact = pa.types.is_integer(arrow_type)       # values must be integers in range, checked
        self.limit = np.iinfo(self.block.dtype).max if self.exact else 0

    def views(self) -> list[pa.Array]:
        buffer, rows = pa.py_buffer(self.block), self.block.shape[1]
        return [pa.Array.from_buffers(self.type, rows, [None, buffer], offset=k * rows)
                for k in range(len(self.positions))]

    def fill(self, rows: np.ndarray, n: int, names: list[str]) -> None:
        """Store the first ``n`` float64 ``rows`` of this group's columns, rounded to its type."""
        values = rows[:n, self.positions].T
        if self.exact:
            bad = ~(np.abs(values) <= self.limit) | (values != np.trunc(values))    # NaN is bad too
            if bad.any():
                wrong = sorted({names[self.positions[k]] for k in np.flatnonzero(bad.any(axis=1))})
                raise ValueError(f"flight log columns {wrong} are stored as {self.type} but hold a "
                                 f"non-integer, NaN or out-of-range value")
        self.block[:, :n] = values


class FlightLogWriter:
    """Writes one run's log folder. Single-threaded; use as a context manager or call :meth:`close`.

    ``columns`` names the step columns (fixed for the run); :meth:`append` takes each row as float64 and
    the file stores column ``c`` as ``column_types[c]`` (default: :func:`step_column_type` of its name).
    ``flush_rows`` rows (one second of steps) are written per record batch, its buffers compressed with
    ``compression`` (an Arrow IPC codec: ``"lz4"``, ``"zstd"``, a ``pa.Codec``, or None). Existing log
    files in ``folder`` are overwritten. Writers still open at interpreter exit are closed then.
    """

    def __init__(self, folder: str | os.PathLike, columns: list[str], run_metadata: dict,
                 flush_rows: int = 400, compression: str | pa.Codec | None = STEP_COMPRESSION,
                 column_types: dict[str, pa.DataType] | None = None):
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
        types = [(column_types or {}).get(c) or step_column_type(c) for c in columns]
        if any(t not in STEP_TYPES for t in types):
            raise ValueError(f"flight log column types must be among {[str(t) for t in STEP_TYPES]}")
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.columns = columns
        self.flush_rows = int(flush_rows)
        self._ncols = len(columns)
        self._n = 0
        self._closed = False

        step_schema = _stream_schema(list(zip(columns, types)), "steps", run_metadata)
        event_schema = _stream_schema(EVENT_FIELDS, "events", run_metadata)
        # Rows are copied whole into a row-major float64 block (one memcpy a step); a full block is
        # rounded into one column-major block per type, which the batch below views without copying.
        # The batch is written again after every refill: the writer compresses and copies the bytes to
        # the OS synchronously, so overwriting the blocks afterwards cannot change what was written.
        self._rows = np.zeros((self.flush_rows, self._ncols))
        self._groups = [_TypeGroup(t, [j for j in range(self._ncols) if types[j] == t], self.flush_rows)
                        for t in STEP_TYPES if t in types]
        views: list[pa.Array | None] = [None] * self._ncols
        self._values: list[np.ndarray | None] = [None] * self._ncols     # column j's typed values
        for group in self._groups:
            for k, (j, view) in enumerate(zip(group.positions, group.views())):
                views[j], self._values[j] = view, group.block[k]
        self._batch = pa.RecordBatch.from_arrays(views, schema=step_schema)
        self._event_schema = event_schema
        self._flight_sink, self._flight = _open_stream(
            self.folder / FLIGHT_FILE, step_schema, sum(g.block.nbytes for g in self._groups), compression)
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
        self._rows[self._n] = row
        self._n += 1
        if self._n == self.flush_rows:
            self._n = 0
            self._write_rows(self._batch)
            self._flight_sink.flush()

    def _write_rows(self, batch: pa.RecordBatch) -> None:
        """Round the block's first ``batch.num_rows`` rows into the typed blocks and write ``batch`` with
        its CRC: :func:`_batch_crc`'s sum, taken from the typed blocks directly (its ``to_numpy`` per
        column would add 0.5 µs to every step's write cost, measured against 1.6)."""
        n = batch.num_rows
        for group in self._groups:
            group.fill(self._rows, n, self.columns)
        crc = 0
        for values in self._values:
            crc = zlib.crc32(values[:n], crc)
        self._flight.write_batch(batch, custom_metadata={KEY_CRC: str(crc).encode()})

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
                self._write_rows(self._batch.slice(0, self._n))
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
        """One step column as a float64 array (float32 and integer columns widen exactly)."""
        if name not in self.table.column_names:
            raise KeyError(f"no flight log column {name!r}")
        return self.table.column(name).to_numpy().astype(np.float64, copy=False)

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
    version = meta.get(KEY_FORMAT)
    if version not in [v.encode() for v in READ_VERSIONS]:
        raise FlightLogError(f"{path}: unsupported flight log format {version!r}, "
                             f"this reader reads {', '.join(READ_VERSIONS)}")
    if meta.get(KEY_CRC) != _schema_crc(schema):
        raise FlightLogError(f"{path}: schema or run metadata damaged (CRC-32 mismatch)")
    if stream == "steps":
        allowed = (pa.float64(),) if version == b"2" else STEP_TYPES
        wrong = [n for n, f in zip(names, schema) if f.type not in allowed]
        if wrong:
            raise FlightLogError(f"{path}: step columns of format {version.decode()} not "
                                 f"{' or '.join(map(str, allowed))}: {wrong}")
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
