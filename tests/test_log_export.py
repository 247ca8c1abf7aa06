"""``flightstack log export``: a flight flown in the real SITL, exported to CSV and Parquet, reads back
with other readers (pyarrow's CSV and Parquet readers, Python's csv module) equal to the log, every column
and every event; a missing or damaged log exits 2 saying why; a log cut short exports its intact rows."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np
import pyarrow.csv as pa_csv
import pyarrow.ipc as ipc
import pyarrow.parquet as pq
import pytest

from flightstack.cli import main
from flown_logs import fly_quad_mission


@pytest.fixture(scope="module")
def quad_log(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("quad") / "log"
    fly_quad_mission(folder, seed=4)
    return folder


def _steps_and_events(folder: Path):
    """The log through plain pyarrow IPC, the reference the exports are compared with."""
    return (ipc.open_stream(folder / "flight.arrow").read_all(), ipc.open_stream(folder / "events.arrow").read_all())


def _assert_same_columns(got: dict[str, np.ndarray], want) -> None:
    """``got`` (as a reader parsed it, float64 from CSV) is the log's values once held in their own type
    (a float32 column's shortest decimal reads back to the same float32)."""
    assert list(got) == want.column_names
    for name in want.column_names:
        values = want.column(name).to_numpy()
        np.testing.assert_array_equal(np.asarray(got[name]).astype(values.dtype), values,
                                      err_msg=name)                                    # NaN == NaN here


def test_csv_export_reads_back_equal_to_the_log(quad_log, tmp_path, capsys):
    out = tmp_path / "flight.csv"
    assert main(["log", "export", str(quad_log), "--to", "csv", "--out", str(out)]) == 0
    steps, events = _steps_and_events(quad_log)
    assert f"{steps.num_rows} rows × {steps.num_columns} columns" in capsys.readouterr().out
    read = pa_csv.read_csv(out)
    _assert_same_columns({n: read.column(n).to_numpy() for n in read.column_names}, steps)
    with open(out, newline="") as f:                              # the standard library's reader too
        rows = list(csv.reader(f))
    assert rows[0] == steps.column_names and len(rows) == steps.num_rows + 1
    _assert_same_columns({n: np.array([float(r[i]) for r in rows[1:]]) for i, n in enumerate(rows[0])}, steps)
    assert any(math.isnan(float(v)) for r in rows[1:] for v in r)   # missing readings survive as nan
    with open(tmp_path / "flight_events.csv", newline="") as f:
        got = [(int(r["t_us"]), int(r["severity"]), r["text"]) for r in csv.DictReader(f)]
    assert got == [(e["t_us"], e["severity"], e["text"]) for e in events.to_pylist()] and got


def test_parquet_export_keeps_columns_events_and_run_metadata(quad_log, tmp_path):
    assert main(["log", "export", str(quad_log), "--to", "parquet"]) == 0      # default: LOG/flight.parquet
    steps, events = _steps_and_events(quad_log)
    table = pq.read_table(quad_log / "flight.parquet")
    assert table.schema.types == steps.schema.types
    _assert_same_columns({n: table.column(n).to_numpy() for n in table.column_names}, steps)
    assert pq.read_table(quad_log / "flight_events.parquet").to_pylist() == events.to_pylist()
    run = json.loads(table.schema.metadata[b"flightstack.run"])
    assert run["vehicle"] == "quad" and run["seed"] == 4 and run["params"]


def test_a_log_cut_short_exports_its_intact_rows(quad_log, tmp_path, capsys):
    folder = tmp_path / "killed"
    folder.mkdir()
    data = (quad_log / "flight.arrow").read_bytes()
    (folder / "flight.arrow").write_bytes(data[:len(data) // 2])       # a run killed half-way
    (folder / "events.arrow").write_bytes((quad_log / "events.arrow").read_bytes())
    assert main(["log", "export", str(folder), "--to", "parquet", "--out", str(tmp_path / "k.parquet")]) == 0
    assert "cut short" in capsys.readouterr().err
    rows = pq.read_table(tmp_path / "k.parquet").num_rows
    assert 0 < rows < _steps_and_events(quad_log)[0].num_rows


@pytest.mark.parametrize("damage, message", [
    ("missing", "no such log folder"),
    ("file", "not a folder"),
    ("garbage", "not an Arrow IPC stream"),
])
def test_export_of_a_missing_or_corrupt_log_exits_2_saying_why(quad_log, tmp_path, capsys, damage, message):
    target = tmp_path / "log"
    if damage == "file":
        target.write_text("hello")
    if damage == "garbage":
        target.mkdir()
        (target / "flight.arrow").write_bytes(b"\xffnot arrow" * 50)
        (target / "events.arrow").write_bytes((quad_log / "events.arrow").read_bytes())
    assert main(["log", "export", str(target), "--to", "csv", "--out", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("flightstack log export: ") and message in err and "Traceback" not in err, err
    assert not (tmp_path / "x.csv").exists()
