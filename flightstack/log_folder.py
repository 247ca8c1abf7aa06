"""Opening a flight log folder for the log tools (``flightstack plot``, ``flightstack log export``), with
errors that say what is wrong in a pilot's words."""

from __future__ import annotations

import os
from pathlib import Path

from flightstack.logs.flight_log import FLIGHT_FILE, FlightLog, FlightLogError, read_flight_log


def open_log_folder(path: str | os.PathLike) -> FlightLog:
    """The log in ``path`` (a folder as ``flightstack sitl`` writes); raises FlightLogError when it is
    missing, not a log, damaged beyond reading, or holds no step at all. A log cut short (a killed run)
    opens with ``truncated`` set."""
    folder = Path(path)
    if not folder.exists():
        raise FlightLogError(f"{folder}: no such log folder")
    if not folder.is_dir():
        raise FlightLogError(f"{folder}: not a folder (a flight log is a folder holding {FLIGHT_FILE})")
    log = read_flight_log(folder)
    if len(log) == 0:
        raise FlightLogError(f"{folder / FLIGHT_FILE}: holds no steps (the run stopped before its first "
                             f"second was written, or the file is damaged from its first batch on)")
    if "t_s" not in log.table.column_names:
        raise FlightLogError(f"{folder / FLIGHT_FILE}: no t_s column, not a SITL flight log")
    return log
