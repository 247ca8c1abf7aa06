"""A flight log as a PX4 ULog file (``flightstack log export LOG --to ulog``): the topics of
:mod:`flightstack.logs.ulog_topics`, one sample per control step, and the run's parameters, so that
PX4's tools (Flight Review, PlotJuggler, pyulog) open a flightstack flight as they open a PX4 one.

Written by hand from the ULog file format (PX4 "ULog File Format" documentation): pyulog parses ULog but
writes only a log it has parsed (``ULog.write_ulog`` re-serialises a loaded file), so it cannot start one
from other data. Each step's messages are one packed numpy record, so a flight is written in one pass.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path

import numpy as np
import pyarrow as pa

from flightstack.logs.ulog_topics import (ARMING_STATE_ARMED, ARMING_STATE_DISARMED, TOPICS, Topic,
                                         thrust_from_motor)

MAGIC = b"ULog\x01\x12\x35"
VERSION = 1
_NUMPY = {"float": "<f4", "double": "<f8", "uint8_t": "u1", "int32_t": "<i4", "uint64_t": "<u8"}


def _message(kind: bytes, payload: bytes) -> bytes:
    return struct.pack("<HB", len(payload), kind[0]) + payload


def _key_value(type_name: str, key: str, value: bytes) -> bytes:
    key_bytes = f"{type_name} {key}".encode()
    return struct.pack("<B", len(key_bytes)) + key_bytes + value


def _format(topic: Topic) -> bytes:
    fields = ["uint64_t timestamp"] + [f"{f.type}[{f.size}] {f.name}" if f.size else f"{f.type} {f.name}"
                                       for f in topic.fields]
    return _message(b"F", f"{topic.name}:{';'.join(fields)};".encode())


def _data_dtype(topic: Topic) -> np.dtype:
    """One packed 'D' message of the topic: header, msg_id, timestamp, fields."""
    fields = [("size", "<u2"), ("kind", "u1"), ("msg_id", "<u2"), ("timestamp", "<u8")]
    fields += [(f.name, _NUMPY[f.type], (f.size,)) if f.size else (f.name, _NUMPY[f.type]) for f in topic.fields]
    return np.dtype(fields)


def _column(table: pa.Table, name: str, n: int) -> np.ndarray:
    if not name or name not in table.column_names:
        return np.full(n, np.nan)
    return table.column(name).to_numpy(zero_copy_only=False).astype(np.float64)


def _parameter(name: str, value) -> bytes | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    if isinstance(value, int) and -2**31 <= value < 2**31:
        return _message(b"P", _key_value("int32_t", name, struct.pack("<i", value)))
    return _message(b"P", _key_value("float", name, struct.pack("<f", float(value))))


def write_ulog(table: pa.Table, run: dict, path: str | os.PathLike) -> Path:
    """Write the steps ``table`` (``t_s`` and the columns the topics name; missing ones as NaN / disarmed)
    and ``run["params"]`` to ``path``."""
    path = Path(path)
    n = table.num_rows
    t_us = np.round(_column(table, "t_s", n) * 1e6).astype(np.uint64)
    dtypes = [_data_dtype(t) for t in TOPICS]
    rows = np.zeros(n, np.dtype([(t.name, d) for t, d in zip(TOPICS, dtypes)]))
    for msg_id, (topic, dtype) in enumerate(zip(TOPICS, dtypes)):
        out = rows[topic.name]
        out["size"] = dtype.itemsize - 3
        out["kind"] = ord("D")
        out["msg_id"] = msg_id
        out["timestamp"] = t_us
        for field in topic.fields:
            values = np.stack([_column(table, c, n) for c in field.columns], axis=1)
            if topic.name == "vehicle_status":
                values = np.where(values > 0.5, ARMING_STATE_ARMED, ARMING_STATE_DISARMED)
            elif topic.name == "actuator_motors":
                values = thrust_from_motor(values)
            out[field.name] = values if field.size else values[:, 0]
    header = MAGIC + struct.pack("<BQ", VERSION, int(t_us[0]) if n else 0)
    flags = _message(b"B", bytes(16) + struct.pack("<3Q", 0, 0, 0))
    info = _message(b"I", _key_value(f"char[{len('flightstack')}]", "sys_name", b"flightstack"))
    params = [p for p in (_parameter(k, v) for k, v in sorted(run.get("params", {}).items())) if p]
    subscribe = [_message(b"A", struct.pack("<BH", 0, msg_id) + t.name.encode()) for msg_id, t in enumerate(TOPICS)]
    with open(path, "wb") as f:
        f.write(header + flags)
        f.write(b"".join(_format(t) for t in TOPICS))
        f.write(info + b"".join(params) + b"".join(subscribe))
        f.write(rows.tobytes())
    return path
