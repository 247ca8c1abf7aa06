"""PX4 ULog files (``.ulg``) as flight-log columns, for :mod:`flightstack.learning.dataset`, read with
pyulog.

The topics and fields are :mod:`flightstack.logs.ulog_topics`' (PX4's uORB names). One row per
``vehicle_attitude`` sample; every other column is its topic's latest sample at or before that row's
timestamp (zero-order hold), NaN before the first. Quaternions come scalar-first and leave scalar-last,
``arming_state`` becomes ``armed`` (1/0), ``actuator_motors.control[0..3]`` (normalised thrust) the four
motor commands as fractions of top rotor speed, ``√thrust`` (PX4's motor numbering). A topic a log lacks
leaves its columns out; the parameters at start are the flight's ``params``. A log cut mid-message (a power
loss, a killed logger) or one pyulog finds damaged gives its intact messages and is flagged ``truncated``; a
file that is not a ULog, or has no ``vehicle_attitude``, raises :class:`UlogError`.
"""

from __future__ import annotations

import os
import struct
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa

from flightstack.learning.resample import advancing, hold_latest, median_rate_hz
from flightstack.logs.ulog_topics import ARMING_STATE_ARMED, TOPICS, motor_from_thrust

BASE_TOPIC = "vehicle_attitude"
HEADER_BYTES = 16


class UlogError(ValueError):
    """A ULog with nothing to read; the message names the file."""


@dataclass(frozen=True, slots=True)
class UlogFlight:
    table: pa.Table              # float64 columns, t_s first
    rate_hz: float               # vehicle_attitude rate (median)
    truncated: bool
    params: dict


def ends_mid_message(raw: bytes) -> bool:
    """Whether the file's last message runs past its end (pyulog stops there without saying so): a walk
    over the message headers (``uint16`` size, ``uint8`` type) that follow the 16-byte file header."""
    offset, end = HEADER_BYTES, len(raw)
    while offset + 3 <= end:
        offset += 3 + struct.unpack_from("<H", raw, offset)[0]
    return offset != end


def read_ulog(path: str | os.PathLike) -> UlogFlight:
    """The log's estimator, sensor, actuator, setpoint and arming columns (see the module docstring)."""
    from pyulog import ULog
    path = Path(path)
    try:
        ulog = ULog(str(path), [t.name for t in TOPICS])
    except OSError as exc:
        raise UlogError(f"{path}: cannot read ({exc.strerror or exc})") from None
    except Exception as exc:                    # pyulog's ULogException, struct or decode errors: not a ULog
        raise UlogError(f"{path}: not a readable ULog file: {exc}") from None
    data = {(d.name, d.multi_id): d.data for d in ulog.data_list}
    base = data.get((BASE_TOPIC, 0))
    if base is None or len(base["timestamp"]) == 0:
        raise UlogError(f"{path}: no {BASE_TOPIC} samples in it")
    stamps = base["timestamp"].astype(np.int64)
    stamps = stamps[advancing(stamps)]
    columns: dict[str, np.ndarray] = {"t_s": stamps * 1e-6}
    for topic in TOPICS:
        samples = data.get((topic.name, 0))
        if samples is None or len(samples["timestamp"]) == 0:
            continue
        names, values = [], []
        for field in topic.fields:
            for i, column in enumerate(field.columns):
                key = f"{field.name}[{i}]" if field.size else field.name
                if column and key in samples:
                    names.append(column)
                    values.append(samples[key].astype(np.float64))
        if not names:
            continue
        held = hold_latest(samples["timestamp"].astype(np.int64), np.stack(values, axis=1), stamps)
        if topic.name == "vehicle_status":
            held = np.where(np.isnan(held), np.nan, (held == ARMING_STATE_ARMED).astype(np.float64))
        elif topic.name == "actuator_motors":
            held = motor_from_thrust(held)
        columns.update(zip(names, held.T))
    table = pa.table({name: pa.array(values, pa.float64()) for name, values in columns.items()})
    params = {k: (int(v) if isinstance(v, (int, np.integer)) else float(v)) for k, v in ulog.initial_parameters.items()}
    truncated = bool(ulog.file_corruption) or ends_mid_message(path.read_bytes())
    return UlogFlight(table, median_rate_hz(columns["t_s"]), truncated, params)
