"""Flight log: round trip, storage types and compression, survival of kill -9 and cut files, clear errors
for garbage, format-2 logs still read."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import json

import numpy as np
import pyarrow as pa
import pytest

from flightstack.logs import flight_log
from flightstack.logs.column_types import step_column_type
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


def _write(folder: Path, n_rows: int, flush_rows: int, **layout) -> np.ndarray:
    rows = _rows(n_rows)
    with FlightLogWriter(folder, COLUMNS, RUN, flush_rows=flush_rows, **layout) as log:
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
    rows = _write(tmp_path, 14, flush_rows=4, compression=None)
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


TYPED = {"t_s": pa.float64(), "t_us": pa.int64(), "mode": pa.int8(), "armed": pa.int8(), "nn_called": pa.int8(),
         "est_pos_n_m": pa.float64(), "sp_vel_d_mps": pa.float64(), "hover_thrust": pa.float64(),
         "nn_obs_0": pa.float64(), "gps_lat_deg": pa.float64(), "gps_fix": pa.float32(),
         "imu_gyro_x_radps": pa.float32(), "truth_qw": pa.float32(), "motor_2": pa.float64(),
         "out_torque_x_nm": pa.float64(), "innov_gps_pos_n_m": pa.float32(), "some_new_column": pa.float32()}


def test_step_columns_are_stored_as_documented(tmp_path):
    """The README's rule: integers and flags as integers, what relabelling replays as float64, the rest
    (and any column the rule does not name) as float32; every column reads back as float64."""
    names = list(TYPED)
    rng = np.random.default_rng(5)
    rows = rng.normal(size=(9, len(names)))
    rows[:, names.index("t_us")] = np.arange(9) * 2500
    for flag in ("mode", "armed", "nn_called"):
        rows[:, names.index(flag)] = rng.integers(0, 5, 9)
    with FlightLogWriter(tmp_path, names, RUN, flush_rows=4) as log:
        for r in rows:
            log.append(r)
    assert {n: step_column_type(n) for n in names} == TYPED
    read = read_flight_log(tmp_path)
    assert dict(zip(read.table.schema.names, read.table.schema.types)) == TYPED
    for j, name in enumerate(names):
        stored = rows[:, j].astype(TYPED[name].to_pandas_dtype())
        np.testing.assert_array_equal(read.table.column(name).to_numpy(), stored)
        assert read.column(name).dtype == np.float64
        np.testing.assert_array_equal(read.column(name), stored.astype(np.float64))


def test_integer_columns_refuse_what_they_cannot_hold(tmp_path):
    with FlightLogWriter(tmp_path, ["t_s", "mode"], RUN, flush_rows=2) as log:
        log.append(np.array([0.0, 4.0]))
        with pytest.raises(ValueError, match=r"\['mode'\] are stored as int8"):
            log.append(np.array([0.1, np.nan]))          # fills the batch: refused, not written as garbage
    assert len(read_flight_log(tmp_path)) == 0
    with pytest.raises(ValueError, match="int8"):
        with FlightLogWriter(tmp_path, ["mode"], RUN, flush_rows=2) as log:
            log.append(np.array([300.0]))                # refused by close()


def test_compressed_log_opens_with_plain_pyarrow(tmp_path):
    """flight.arrow is compressed (LZ4) by Arrow IPC itself: pyarrow's own stream reader (any Arrow reader
    with the codec) decompresses it, and it is much smaller than the same rows uncompressed."""
    rows = np.column_stack([np.arange(4000) * 0.0025, np.full(4000, 1.25), np.repeat(np.arange(40.0), 100)])
    for folder, layout in ((tmp_path / "default", {}), (tmp_path / "none", {"compression": None})):
        with FlightLogWriter(folder, COLUMNS, RUN, **layout) as log:
            for r in rows:
                log.append(r)
    steps = pa.ipc.open_stream(tmp_path / "default" / FLIGHT_FILE).read_all()
    np.testing.assert_array_equal(steps.column("t_s").to_numpy(), rows[:, 0])
    np.testing.assert_array_equal(steps.column("motor_0").to_numpy(), rows[:, 2])
    assert json.loads(steps.schema.metadata[b"flightstack.run"]) == RUN
    assert steps.schema.metadata[b"flightstack.format"] == flight_log.FORMAT_VERSION.encode() == b"3"
    compressed, plain = ((tmp_path / f / FLIGHT_FILE).stat().st_size for f in ("default", "none"))
    assert compressed < plain / 3, (compressed, plain)


def test_a_flipped_byte_in_a_compressed_batch_is_not_read_back(tmp_path):
    rows = _write(tmp_path, 14, flush_rows=4)
    good = (tmp_path / FLIGHT_FILE).read_bytes()
    bodies = _body_offsets(good)               # schema, the empty first batch, then 4 + 4 + 4 + 2 rows
    assert len(bodies) == 6
    start, end = bodies[3]                     # the second batch of rows, compressed
    assert end - start > 0
    loaded = set()
    for at in range(start, end):
        bad = bytearray(good)
        bad[at] ^= 0x10
        (tmp_path / FLIGHT_FILE).write_bytes(bytes(bad))
        try:
            log = read_flight_log(tmp_path)
        except FlightLogError:
            continue
        _assert_written_prefix(log, rows)
        loaded.add(len(log))
    assert loaded <= {4, 14} and 4 in loaded


def _body_offsets(data: bytes) -> list[tuple[int, int]]:
    """(start, end) in ``data`` of each message's body, schema first."""
    source, out = pa.BufferReader(data), []
    reader = pa.ipc.MessageReader.open_stream(source)
    for message in reader:
        end = source.tell()
        out.append((end - message.body.size, end))
    return out


def _format2_log(folder: Path, rows: np.ndarray) -> None:
    """A log as format 2 wrote it (every step column float64, uncompressed, with its CRCs)."""
    folder.mkdir()
    for name, fields, stream, batches in (
            (FLIGHT_FILE, [(c, pa.float64()) for c in COLUMNS], "steps",
             [pa.record_batch([pa.array(rows[:, j]) for j in range(len(COLUMNS))], names=COLUMNS)]),
            (EVENTS_FILE, flight_log.EVENT_FIELDS, "events", [pa.RecordBatch.from_pylist(EVENTS)])):
        schema = pa.schema(fields, metadata={b"flightstack.format": b"2", b"flightstack.stream": stream.encode(),
                                             b"flightstack.run": json.dumps(RUN).encode()})
        schema = schema.with_metadata({**schema.metadata, b"flightstack.crc32": flight_log._schema_crc(schema)})
        sink = pa.BufferOutputStream()
        with pa.ipc.new_stream(sink, schema) as w:
            for batch in batches:
                batch = pa.RecordBatch.from_arrays(batch.columns, schema=schema)
                w.write_batch(batch, custom_metadata={b"flightstack.crc32": flight_log._batch_crc(batch)})
        (folder / name).write_bytes(sink.getvalue().to_pybytes())


def test_format_2_logs_still_read(tmp_path):
    rows = _rows(10)
    _format2_log(tmp_path / "v2", rows)
    log = read_flight_log(tmp_path / "v2")
    assert not log.truncated and log.run == RUN and log.events.to_pylist() == EVENTS
    np.testing.assert_array_equal(np.column_stack([log.column(c) for c in COLUMNS]), rows)


MB_PER_FLIGHT_HOUR_MAX = 460     # measured 437 hovering with 93 columns (format 2 wrote 1088); see README


def test_a_hover_logs_under_the_size_bound_per_flight_hour(tmp_path):
    """A real SITL flight (MuJoCo quad, EKF, every control step logged): bytes of flight.arrow per sim
    hour, counted over the hover after take-off (the last whole batches, so no ground time)."""
    from scenario import fly_to_hover, make_sim
    with make_sim(seed=4, log_dir=tmp_path) as sim:
        fly_to_hover(sim, settle_s=1.0)
        size_at_hover = (tmp_path / FLIGHT_FILE).stat().st_size
        rows_at_hover = len(read_flight_log(tmp_path))
        sim.run_for(20.0)
        size = (tmp_path / FLIGHT_FILE).stat().st_size
        rows = len(read_flight_log(tmp_path))
    assert rows - rows_at_hover >= 7600
    mb_per_hour = (size - size_at_hover) / (rows - rows_at_hover) * 400 * 3600 / 1e6
    print(f"\nhover: {mb_per_hour:.0f} MB per flight-hour, {len(sim.log_columns)} columns")
    assert mb_per_hour <= MB_PER_FLIGHT_HOUR_MAX
