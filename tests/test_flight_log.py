"""Flight log: round trip, survival of kill -9 and cut files, clear errors for garbage."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pytest

from flightstack.logs.flight_log import (EVENTS_FILE, FLIGHT_FILE, FlightLog, FlightLogError, FlightLogWriter,
                                         read_flight_log)

REPO = Path(__file__).resolve().parents[1]
COLUMNS = ["t_s", "est_pos_n_m", "motor_0"]
RUN = {"seed": 42, "vehicle": "quad", "params": {"ATC_RAT_RLL_P": 0.135}, "argv": ["flightstack", "sitl"]}
EVENTS = [{"t_us": 0, "severity": 6, "text": "armed"},
          {"t_us": 1000, "severity": 4, "text": "failsafe: \u00e9 battery low"},
          {"t_us": 2000, "severity": 6, "text": "mode LAND"}]


def _rows(n: int) -> np.ndarray:
    i = np.arange(n, dtype=float)
    return np.column_stack([i * 0.0025, np.sin(i), i + 0.5])


def _write(folder: Path, n_rows: int, flush_rows: int) -> np.ndarray:
    rows = _rows(n_rows)
    with FlightLogWriter(folder, COLUMNS, RUN, flush_rows=flush_rows) as log:
        log.event(**EVENTS[0])
        for r in rows:
            log.append(r)
        for event in EVENTS[1:]:
            log.event(**event)
    return rows


def _run_child(code: str, *args: str) -> subprocess.Popen:
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.Popen([sys.executable, "-c", textwrap.dedent(code), *args], env=env)


def test_round_trip(tmp_path):
    rows = _write(tmp_path, 14, flush_rows=4)
    log = read_flight_log(tmp_path)
    assert log.table.column_names == COLUMNS
    assert len(log) == 14
    np.testing.assert_array_equal(np.column_stack([log.column(c) for c in COLUMNS]), rows)
    assert log.run == RUN
    assert log.events.to_pylist() == EVENTS
    assert not log.truncated and log.unread_bytes == 0
    with pytest.raises(KeyError):
        log.column("nope")


def test_plain_pyarrow_reads_both_streams_and_metadata(tmp_path):
    rows = _write(tmp_path, 9, flush_rows=4)
    steps = pa.ipc.open_stream(tmp_path / FLIGHT_FILE).read_all()
    events = pa.ipc.open_stream(tmp_path / EVENTS_FILE).read_all()
    np.testing.assert_array_equal(steps.column("motor_0").to_numpy(), rows[:, 2])
    assert events.num_rows == 3
    assert steps.schema.metadata[b"flightstack.run"] == events.schema.metadata[b"flightstack.run"]


def test_readable_while_open_up_to_last_flush(tmp_path):
    rows = _rows(10)
    with FlightLogWriter(tmp_path, COLUMNS, RUN, flush_rows=4) as log:
        for r in rows:
            log.append(r)
        live = read_flight_log(tmp_path)
    assert len(live) == 8 and live.truncated and live.run == RUN
    np.testing.assert_array_equal(live.column("t_s"), rows[:8, 0])


def test_metadata_is_on_disk_before_the_first_flush(tmp_path):
    log = FlightLogWriter(tmp_path, COLUMNS, RUN, flush_rows=400)
    log.append(np.zeros(3))
    early = read_flight_log(tmp_path)
    log.close()
    assert len(early) == 0 and early.run == RUN and early.table.column_names == COLUMNS


def test_append_rejects_wrong_length_and_closed_log(tmp_path):
    log = FlightLogWriter(tmp_path, COLUMNS, RUN, flush_rows=4)
    with pytest.raises(ValueError):
        log.append(np.zeros(2))
    with pytest.raises(ValueError):
        log.append(np.zeros(4))
    with pytest.raises(ValueError):
        log.event(0, 8, "bad severity")
    log.close()
    log.close()
    with pytest.raises(ValueError):
        log.append(np.zeros(3))


def test_rejects_bad_columns(tmp_path):
    with pytest.raises(ValueError):
        FlightLogWriter(tmp_path, ["a", "a"], RUN)
    with pytest.raises(ValueError):
        FlightLogWriter(tmp_path, [], RUN)


KILL_CHILD = """
    import sys
    import numpy as np
    from flightstack.logs.flight_log import FlightLogWriter
    folder, counter_path, flush_rows = sys.argv[1], sys.argv[2], int(sys.argv[3])
    counter = np.memmap(counter_path, dtype=np.int64, mode="r+", shape=(2,))
    log = FlightLogWriter(folder, ["i", "half_i", "x"], {"seed": 7}, flush_rows=flush_rows)
    row = np.zeros(3)
    i = 0
    while True:
        row[0] = i; row[1] = 0.5 * i; row[2] = -i
        log.append(row)
        i += 1
        counter[0] = i                       # rows appended (a page of shared memory survives the kill)
        if i % 997 == 0:
            log.event(i, 6, f"tick {i}")
            counter[1] += 1
"""


def test_sigkill_loses_at_most_one_flush(tmp_path):
    flush_rows = 50
    counter_path = tmp_path / "counter.bin"
    np.zeros(2, np.int64).tofile(counter_path)
    counter = np.memmap(counter_path, dtype=np.int64, mode="r", shape=(2,))
    child = _run_child(KILL_CHILD, str(tmp_path / "log"), str(counter_path), str(flush_rows))
    try:
        deadline = time.monotonic() + 30.0
        while counter[0] < 20_000 + 13 and time.monotonic() < deadline and child.poll() is None:
            time.sleep(0.01)
        os.kill(child.pid, signal.SIGKILL)
    finally:
        child.wait()
    assert child.returncode == -signal.SIGKILL
    appended, events_done = int(counter[0]), int(counter[1])
    assert appended > 20_000
    log = read_flight_log(tmp_path / "log")
    n = len(log)
    assert log.truncated and log.run == {"seed": 7}
    assert n % flush_rows == 0 and appended - n < flush_rows and n <= appended + 1
    np.testing.assert_array_equal(log.column("i"), np.arange(n))
    np.testing.assert_array_equal(log.column("x"), -np.arange(n))
    assert events_done <= log.events.num_rows <= events_done + 1


ATEXIT_CHILD = """
    import sys
    import numpy as np
    from flightstack.logs.flight_log import FlightLogWriter
    log = FlightLogWriter(sys.argv[1], ["i"], {"seed": 1}, flush_rows=4)
    for i in range(10):
        log.append(np.array([float(i)]))
    log.event(5, 2, "exit without close")
"""


def test_open_writer_is_closed_at_interpreter_exit(tmp_path):
    child = _run_child(ATEXIT_CHILD, str(tmp_path))
    assert child.wait(timeout=30) == 0
    log = read_flight_log(tmp_path)
    assert not log.truncated and len(log) == 10 and log.events.num_rows == 1


@pytest.mark.parametrize("name", [FLIGHT_FILE, EVENTS_FILE])
def test_every_cut_loads_complete_batches_or_fails_cleanly(tmp_path, name):
    src, cut_dir = tmp_path / "src", tmp_path / "cut"
    rows = _write(src, 14, flush_rows=4)
    cut_dir.mkdir()
    other = FLIGHT_FILE if name == EVENTS_FILE else EVENTS_FILE
    (cut_dir / other).write_bytes((src / other).read_bytes())
    data = (src / name).read_bytes()
    loaded_from = None
    last = 0
    for cut in range(len(data) + 1):
        (cut_dir / name).write_bytes(data[:cut])
        try:
            log = read_flight_log(cut_dir)
        except FlightLogError:
            assert loaded_from is None, f"cut at {cut} failed after shorter cuts loaded"
            continue
        loaded_from = cut if loaded_from is None else loaded_from
        assert log.truncated == (cut < len(data))
        got = len(log) if name == FLIGHT_FILE else log.events.num_rows
        assert got >= last
        last = got
        if name == FLIGHT_FILE:
            assert got in (0, 4, 8, 12, 14)
            np.testing.assert_array_equal(log.column("motor_0"), rows[:got, 2])
        else:
            assert log.events.column("t_us").to_pylist() == [0, 1000, 2000][:got]
    assert loaded_from is not None and loaded_from < len(data) // 2
    assert last == (14 if name == FLIGHT_FILE else 3)
    (cut_dir / name).write_bytes(data[:-8])              # writer killed: no end-of-stream marker
    assert read_flight_log(cut_dir).truncated


def _assert_written_prefix(log: FlightLog, rows: np.ndarray) -> None:
    """What a damaged log gives back is what was written: the names, the run, and the first rows and
    events bit for bit; anything short of the whole is flagged truncated."""
    assert log.table.column_names == COLUMNS and log.run == RUN
    got = np.column_stack([log.column(c) for c in COLUMNS])
    np.testing.assert_array_equal(got.view(np.uint64), rows[:len(log)].view(np.uint64))
    assert log.events.to_pylist() == EVENTS[:log.events.num_rows]
    if len(log) < len(rows) or log.events.num_rows < len(EVENTS):
        assert log.truncated


def test_a_flipped_value_is_not_read_back(tmp_path):
    """Arrow IPC has no checksum of its own: without the per-batch CRC this 5.5 would read back as
    5.500000000000001, in a log that looks whole."""
    rows = _write(tmp_path, 14, flush_rows=4)
    data = bytearray((tmp_path / FLIGHT_FILE).read_bytes())
    at = data.find(np.float64(5.5).tobytes())            # motor_0 of row 5, in the second batch
    assert at > 0 and data.count(np.float64(5.5).tobytes()) == 1
    data[at] ^= 0x01
    (tmp_path / FLIGHT_FILE).write_bytes(bytes(data))
    log = read_flight_log(tmp_path)
    assert len(log) == 4 and log.truncated and log.unread_bytes > 0
    _assert_written_prefix(log, rows)


def test_a_damaged_schema_or_run_metadata_is_refused(tmp_path):
    _write(tmp_path, 3, flush_rows=4)
    good = (tmp_path / FLIGHT_FILE).read_bytes()
    assert good.count(b'"seed": 42') == 1 and good.count(b"motor_0") == 1
    _expect_error(tmp_path, good.replace(b'"seed": 42', b'"seed": 43'), "damaged")
    _expect_error(tmp_path, good.replace(b"motor_0", b"motor_1"), "damaged")


@pytest.mark.parametrize("name", [FLIGHT_FILE, EVENTS_FILE])
def test_flipped_bytes_give_the_written_rows_or_flight_log_error(tmp_path, name):
    rows = _write(tmp_path, 14, flush_rows=4)
    good = (tmp_path / name).read_bytes()
    rng = np.random.default_rng(3)
    outcomes = {"error": 0, "whole": 0, "part": 0}
    for _ in range(1500):
        bad = bytearray(good)
        for pos in rng.integers(0, len(bad), size=rng.integers(1, 6)):
            bad[pos] = int(rng.integers(0, 256))
        (tmp_path / name).write_bytes(bytes(bad))
        try:
            log = read_flight_log(tmp_path)
        except FlightLogError:
            outcomes["error"] += 1
            continue
        _assert_written_prefix(log, rows)
        outcomes["whole" if len(log) == len(rows) and log.events.num_rows == len(EVENTS) else "part"] += 1
    print(f"\n{name}, 1500 damaged copies: {outcomes}")
    assert min(outcomes.values()) > 10                   # every outcome met (damage to padding is harmless)


def _expect_error(folder: Path, content: bytes, match: str) -> None:
    folder.mkdir(exist_ok=True)
    (folder / FLIGHT_FILE).write_bytes(content)
    with pytest.raises(FlightLogError, match=match) as err:
        read_flight_log(folder)
    assert str(folder / FLIGHT_FILE) in str(err.value)


def test_garbage_files_raise_flight_log_error(tmp_path):
    _write(tmp_path, 3, flush_rows=4)
    rng = np.random.default_rng(0)
    _expect_error(tmp_path, rng.integers(0, 256, 4096, dtype=np.uint8).tobytes(), "not an Arrow IPC stream")
    _expect_error(tmp_path, b"", "not an Arrow IPC stream")
    _expect_error(tmp_path, b"t_s,motor_0\n0.0,0.5\n", "not an Arrow IPC stream")

    foreign = pa.BufferOutputStream()
    with pa.ipc.new_stream(foreign, pa.schema([("a", pa.float64())])) as w:
        w.write_batch(pa.record_batch([pa.array([1.0])], names=["a"]))
    _expect_error(tmp_path, foreign.getvalue().to_pybytes(), "not a flightstack steps log")

    unchecked = pa.BufferOutputStream()                  # format 1: the layout before the CRCs
    schema = pa.schema([("a", pa.float64())],
                       metadata={b"flightstack.format": b"1", b"flightstack.stream": b"steps"})
    with pa.ipc.new_stream(unchecked, schema) as w:
        w.write_batch(pa.record_batch([pa.array([1.0])], schema=schema))
    _expect_error(tmp_path, unchecked.getvalue().to_pybytes(), "unsupported flight log format b'1'")

    arrow_file = pa.BufferOutputStream()
    with pa.ipc.new_file(arrow_file, pa.schema([("a", pa.float64())])) as w:
        w.write_batch(pa.record_batch([pa.array([1.0])], names=["a"]))
    _expect_error(tmp_path, arrow_file.getvalue().to_pybytes(), "not an Arrow IPC stream")

    with pytest.raises(FlightLogError, match="cannot read"):
        read_flight_log(tmp_path / "missing")
