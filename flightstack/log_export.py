"""``flightstack log export LOG --to csv|parquet|ulog [--out FILE]``: a flight log's every column in a file any
reader opens, or its estimator, sensor, motor, setpoint and arming columns as a PX4 ULog
(:mod:`flightstack.logs.ulog_writer`; no events file beside it).

The steps go to FILE (default ``LOG/flight.csv``, ``.parquet`` or ``.ulg``), the events beside it as
``<stem>_events<suffix>`` (CSV and Parquet). CSV holds the values only, each written as the shortest decimal
that reads back to the same number of its column's type (float64, float32 or integer; ``nan`` for a missing
reading); Parquet also keeps the schema metadata (``flightstack.run``: seed, params, home, …). Exit codes:
0 written; 2 a log that cannot be read or a file that cannot be written.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import pyarrow as pa

    from flightstack.logs.flight_log import FlightLog

FORMATS = ("csv", "parquet", "ulog")
SUFFIX = {"csv": "csv", "parquet": "parquet", "ulog": "ulg"}


def events_path(steps_path: Path) -> Path:
    return steps_path.with_name(f"{steps_path.stem}_events{steps_path.suffix}")


def write_table(table: pa.Table, path: Path, fmt: str) -> None:
    if fmt == "csv":
        import pyarrow.csv as pa_csv
        pa_csv.write_csv(table, path)
    elif fmt == "parquet":
        import pyarrow.parquet as pq
        pq.write_table(table, path)
    else:
        raise ValueError(f"unknown export format {fmt!r} ({', '.join(FORMATS)})")


def export_log(log: FlightLog, path: str | os.PathLike, fmt: str) -> tuple[Path, Path | None]:
    """Write the log's steps to ``path`` and its events beside it (not for a ULog); the two paths."""
    steps = Path(path)
    if fmt == "ulog":
        from flightstack.logs.ulog_writer import write_ulog
        return write_ulog(log.table, log.run, steps), None
    write_table(log.table, steps, fmt)
    write_table(log.events, events_path(steps), fmt)
    return steps, events_path(steps)


def add_parser(sub) -> None:
    g = sub.add_parser("log", help="flight log tools: export to CSV, Parquet or PX4 ULog")
    actions = g.add_subparsers(dest="log_command", required=True)
    e = actions.add_parser("export", help="write every column of a flight log as CSV or Parquet, or its "
                                          "estimate, IMU, motors, setpoints and arming as a PX4 ULog")
    e.add_argument("log", metavar="LOG", help="flight log folder (as flightstack sitl writes)")
    e.add_argument("--to", required=True, choices=FORMATS, help="file format")
    e.add_argument("--out", default=None, metavar="FILE",
                   help="the steps' file (default LOG/flight.csv, .parquet or .ulg); the events go "
                        "beside it as <stem>_events<suffix> (not for ulog)")


def run_log(args: argparse.Namespace) -> int:
    import pyarrow as pa

    from flightstack.log_folder import open_log_folder
    from flightstack.logs.flight_log import FlightLogError
    try:
        log = open_log_folder(args.log)
    except FlightLogError as exc:
        print(f"flightstack log export: {exc}", file=sys.stderr)
        return 2
    if log.truncated:
        print(f"flightstack log export: {args.log} was cut short; exporting the {len(log)} intact rows",
              file=sys.stderr)
    out = Path(args.out) if args.out is not None else Path(args.log) / f"flight.{SUFFIX[args.to]}"
    try:
        paths = export_log(log, out, args.to)
    except (OSError, pa.ArrowException) as exc:
        print(f"flightstack log export: cannot write {out}: {exc}", file=sys.stderr)
        return 2
    if paths[1] is None:
        print(f"wrote {paths[0]} ({len(log)} steps as PX4 ULog topics)")
    else:
        print(f"wrote {paths[0]} ({len(log)} rows × {log.table.num_columns} columns) and {paths[1]} "
              f"({log.events.num_rows} events)")
    return 0
