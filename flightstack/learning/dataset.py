"""Training data from flight logs: many flights in one Parquet file, one row per logged step.

``build_dataset(sources, out)`` reads flightstack log folders (``flightstack.logs.flight_log``), MAVLink
``.tlog`` files (:mod:`flightstack.learning.tlog_import`) and PX4 ULog ``.ulg`` files
(:mod:`flightstack.learning.ulog_import`) and writes ONE Parquet file (pyarrow) whose
columns are the flight-log column names (float64; the union over the sources, NaN where a source lacks
one), ``t_s`` and ``flight`` (int32, the index into the flights list). Rows of a flight are contiguous and
in time order; a flight-log source's values are copied bit for bit. The schema metadata key
``flightstack.dataset`` holds JSON::

    {"format": "flightstack-dataset/1",
     "flights": [{"source": str, "kind": "flightstack-log" | "tlog" | "ulog", "run": {...}, "rate_hz": float,
                  "rows": int, "truncated": bool, "events": [{"t_us": int, "severity": int, "text": str}]},
                 ...]}

``run`` is the log's run metadata (seed, vehicle parameters ``params``, physics_dt_us, wind, ...; ``{}``
for a tlog, ``{"params": ...}`` from a ULog's parameters). ``events`` is the log's events stream (mode
changes, arming, failsafes, and the ``Disturbance:`` events of :mod:`flightstack.logs.disturbances` that
``flightstack sysid`` leaves out), ``t_us`` on the same clock as ``t_s``; ``[]`` for a tlog or a ULog. A
killed or cut log contributes its intact rows and is reported as truncated; a source with no intact rows is
reported and left out. A source that cannot be read raises :class:`DatasetError` naming it, before anything
is written; the file is written to a temporary name and renamed, so ``out`` is either the whole new dataset
or untouched.

``load_dataset(path)`` gives a :class:`Dataset` with ``.table``, ``.flights``, ``.column(name)`` and
``.flight_slices()``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from flightstack.learning.resample import median_rate_hz
from flightstack.logs.flight_log import FLIGHT_FILE, FlightLogError, read_flight_log

FORMAT = "flightstack-dataset/1"
METADATA_KEY = b"flightstack.dataset"
FLIGHT_COLUMN = "flight"
TIME_COLUMN = "t_s"
TLOG_SUFFIX = ".tlog"
ULOG_SUFFIX = ".ulg"


class DatasetError(ValueError):
    """A source that cannot be read, or a file that is not a flightstack dataset; the message names it."""


@dataclass(frozen=True, slots=True)
class FlightData:
    """One source's steps before they are put together: float64 columns, ``t_s`` among them."""
    table: pa.Table
    source: str
    kind: str
    run: dict
    rate_hz: float
    truncated: bool
    events: list[dict]


@dataclass(frozen=True, slots=True)
class DatasetSummary:
    path: Path
    flights: int
    rows: int
    seconds: float                 # sum over flights of (last t_s − first t_s + one step)
    columns: list[str]             # the step columns, ``flight`` excluded
    truncated: list[str]           # sources cut short (killed writer, cut file): only their intact rows are in
    empty: list[str]               # sources with no intact row: left out

    def describe(self) -> str:
        lines = [f"wrote {self.path}: {self.flights} flights, {self.rows} rows, {self.seconds:.1f} s, "
                 f"{len(self.columns)} columns"]
        lines += [f"  truncated (intact rows kept): {s}" for s in self.truncated]
        lines += [f"  no intact rows (left out): {s}" for s in self.empty]
        return "\n".join(lines)


@dataclass(frozen=True, slots=True)
class Dataset:
    table: pa.Table
    flights: list[dict]

    def column(self, name: str) -> np.ndarray:
        """One column as a numpy array (float64; ``flight`` int32)."""
        if name not in self.table.column_names:
            raise KeyError(f"no dataset column {name!r}")
        return self.table.column(name).to_numpy()

    def flight_slices(self) -> list[slice]:
        """Rows of each flight, ``flights[i]`` ↔ ``slices[i]``: contiguous and time-ordered."""
        bounds = np.searchsorted(self.column(FLIGHT_COLUMN), np.arange(len(self.flights) + 1))
        return [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:])]

    def __len__(self) -> int:
        return self.table.num_rows


def expand_sources(sources: list[Path]) -> list[Path]:
    """Sources with each folder that is not itself a log but holds log folders (a corpus) replaced by those,
    in name order."""
    out = []
    for source in map(Path, sources):
        logs = []
        if source.is_dir() and not (source / FLIGHT_FILE).exists():
            logs = sorted(p for p in source.iterdir() if (p / FLIGHT_FILE).is_file())
        out += logs or [source]
    return out


def read_source(source: str | os.PathLike) -> FlightData:
    """One source: a flightstack log folder, a ``.tlog`` or a ``.ulg`` file. Raises :class:`DatasetError`."""
    path = Path(source)
    if path.is_dir():
        try:
            log = read_flight_log(path)
        except FlightLogError as exc:
            raise DatasetError(f"{path}: not a readable flightstack log: {exc}") from None
        if TIME_COLUMN not in log.table.column_names:
            raise DatasetError(f"{path}: flight log has no {TIME_COLUMN} column")
        return FlightData(log.table, str(path), "flightstack-log", log.run, _log_rate_hz(log.run, log.table),
                          log.truncated, log.events.to_pylist())
    if path.is_file() and path.suffix == TLOG_SUFFIX:
        from flightstack.learning.tlog_import import TlogError, read_tlog
        try:
            tlog = read_tlog(path)
        except TlogError as exc:
            raise DatasetError(str(exc)) from None
        return FlightData(tlog.table, str(path), "tlog", {}, tlog.rate_hz, tlog.truncated, [])
    if path.is_file() and path.suffix == ULOG_SUFFIX:
        from flightstack.learning.ulog_import import UlogError, read_ulog
        try:
            ulog = read_ulog(path)
        except UlogError as exc:
            raise DatasetError(str(exc)) from None
        return FlightData(ulog.table, str(path), "ulog", {"params": ulog.params}, ulog.rate_hz, ulog.truncated, [])
    if not path.exists():
        raise DatasetError(f"{path}: no such file or folder")
    raise DatasetError(f"{path}: not a flightstack log folder, a MAVLink {TLOG_SUFFIX} or a PX4 {ULOG_SUFFIX} file")


def _log_rate_hz(run: dict, table: pa.Table) -> float:
    """Step rate of a flightstack log: from the run's physics step, else from its time column."""
    if run.get("physics_dt_us"):
        return 1e6 / float(run["physics_dt_us"])
    if run.get("rate_hz"):
        return float(run["rate_hz"])
    return median_rate_hz(table.column(TIME_COLUMN).to_numpy())


def _union_columns(flights: list[FlightData]) -> list[str]:
    """Column names in first-seen order, ``t_s`` first."""
    names = {TIME_COLUMN: None}
    for f in flights:
        names.update(dict.fromkeys(f.table.column_names))
    return list(names)


def _conform(table: pa.Table, columns: list[str], flight: int) -> pa.Table:
    """``table`` with exactly ``columns`` (missing ones NaN; a log's float32 and integer columns widened to
    float64, exactly) and the ``flight`` index."""
    n = table.num_rows
    arrays = [table.column(c).combine_chunks().cast(pa.float64()) if c in table.column_names
              else pa.array(np.full(n, np.nan)) for c in columns]
    arrays.append(pa.array(np.full(n, flight, dtype=np.int32)))
    return pa.Table.from_arrays(arrays, names=[*columns, FLIGHT_COLUMN])


def _seconds(t_s: np.ndarray, rate_hz: float) -> float:
    step = 1.0 / rate_hz if np.isfinite(rate_hz) and rate_hz > 0 else 0.0
    return float(t_s[-1] - t_s[0] + step) if len(t_s) else 0.0


def build_dataset(sources: list[Path], out: Path) -> DatasetSummary:
    """Read every source (a folder of log folders, such as a corpus, stands for its logs), then write the
    dataset to ``out`` (atomically). Raises :class:`DatasetError`."""
    if not sources:
        raise DatasetError("no sources given")
    read = [read_source(s) for s in expand_sources(sources)]
    for f in read:
        t_s = f.table.column(TIME_COLUMN).to_numpy()
        if np.any(np.diff(t_s) <= 0):
            raise DatasetError(f"{f.source}: {TIME_COLUMN} is not strictly increasing")
    kept = [f for f in read if f.table.num_rows]
    if not kept:
        raise DatasetError("no source has any intact row")
    columns = _union_columns(kept)
    tables = [_conform(f.table, columns, i) for i, f in enumerate(kept)]
    meta = {"format": FORMAT, "flights": [
        {"source": f.source, "kind": f.kind, "run": f.run, "rate_hz": f.rate_hz, "rows": f.table.num_rows,
         "truncated": f.truncated, "events": f.events} for f in kept]}
    schema = tables[0].schema.with_metadata({METADATA_KEY: json.dumps(meta).encode()})
    _write_atomic(out, schema, tables)
    return DatasetSummary(
        path=Path(out), flights=len(kept), rows=sum(t.num_rows for t in tables),
        seconds=sum(_seconds(f.table.column(TIME_COLUMN).to_numpy(), f.rate_hz) for f in kept),
        columns=columns, truncated=[f.source for f in read if f.truncated and f.table.num_rows],
        empty=[f.source for f in read if not f.table.num_rows])


def _write_atomic(out: Path, schema: pa.Schema, tables: list[pa.Table]) -> None:
    """One row group per flight into a temporary file beside ``out``, then renamed over it."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.{os.getpid()}.tmp"     # not mkstemp: it would leave the file mode 0600
    try:
        with pq.ParquetWriter(tmp, schema) as writer:
            for table in tables:
                writer.write_table(table.replace_schema_metadata(schema.metadata))
        os.replace(tmp, out)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def load_dataset(path: str | os.PathLike) -> Dataset:
    """Open a dataset written by :func:`build_dataset`. Raises :class:`DatasetError`."""
    path = Path(path)
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise DatasetError(f"{path}: not a readable Parquet file ({exc})") from None
    raw = (table.schema.metadata or {}).get(METADATA_KEY)
    try:
        meta = json.loads(raw) if raw is not None else None
    except ValueError:
        meta = None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT or not isinstance(meta.get("flights"), list):
        raise DatasetError(f"{path}: not a {FORMAT} file (schema metadata {METADATA_KEY.decode()} missing or wrong)")
    if FLIGHT_COLUMN not in table.column_names:
        raise DatasetError(f"{path}: no {FLIGHT_COLUMN} column")
    flight = table.column(FLIGHT_COLUMN).to_numpy()
    if len(flight) and (np.any(np.diff(flight) < 0) or flight[0] < 0 or flight[-1] >= len(meta["flights"])):
        raise DatasetError(f"{path}: {FLIGHT_COLUMN} column is not contiguous indices into the flights list")
    return Dataset(table, meta["flights"])


# ------------------------------------------------------------------------------------------------ CLI
def run_dataset(args: argparse.Namespace) -> int:
    try:
        summary = build_dataset(args.logs, args.out)
    except DatasetError as exc:
        print(f"flightstack dataset: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"flightstack dataset: cannot write {args.out}: {exc.strerror or exc}", file=sys.stderr)
        return 1
    print(summary.describe())
    return 0
