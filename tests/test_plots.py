"""``flightstack plot`` on flights flown in the real SITL: the PNGs are written and not blank, and the data
the figures draw is the flown flight and its mission, read back from the matplotlib artists."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.ipc as ipc
import pytest
from PIL import Image

from flightstack.cli import main
from flightstack.logs.flight_log import FlightLogWriter, read_flight_log
from flightstack.plots.altitude import altitude_figure
from flightstack.plots.battery import battery_figure
from flightstack.plots.flight_data import FlightData
from flightstack.plots.outputs import outputs_figure
from flightstack.plots.plan import find_plan, read_plan_file
from flightstack.plots.track import PLAN, SETPOINT, TRUTH, track_3d_figure, track_figure
from flightstack.plots.write import figures
from flown_logs import (HOME, QUAD_CORNERS_NEU_M, QUAD_TAKEOFF_M, fly_plane_mission, fly_quad_mission,
                        quad_mission)

STEMS = ("track", "track_3d", "altitude", "attitude", "rates", "outputs", "estimator", "battery", "events",
         "innovations")
PLAN_TOLERANCE_M = 0.02             # lat/lon travel as degrees × 1e7: about 1 cm


@pytest.fixture(scope="module")
def quad_log(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("quad") / "log"
    fly_quad_mission(folder)
    return folder


@pytest.fixture(scope="module")
def plane_log(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("plane") / "log"
    fly_plane_mission(folder)
    return folder


def _columns(folder: Path) -> dict[str, np.ndarray]:
    """The log's steps through plain pyarrow (not the reader the plots use)."""
    table = ipc.open_stream(folder / "flight.arrow").read_all()
    return {n: table.column(n).to_numpy() for n in table.column_names}


def _line(ax, label: str):
    (line,) = [ln for ln in ax.get_lines() if ln.get_label() == label]
    return line


def _assert_pngs(out: Path) -> None:
    assert sorted(p.stem for p in out.glob("*.png")) == sorted(STEMS)
    for path in out.glob("*.png"):
        with Image.open(path) as img:
            assert img.format == "PNG" and img.width >= 600 and img.height >= 300, path.name
            extrema = img.convert("L").getextrema()
        assert extrema[1] - extrema[0] > 100, f"{path.name} is blank"


def _assert_every_legend_entry_draws(data: FlightData, plan) -> None:
    """Each labelled line of every figure has two neighbouring finite points, so it shows (a sensor column
    is NaN between its samples: drawn as it is logged, it would be an empty line)."""
    for stem, draw in figures(data, plan).items():
        for ax in draw().axes:
            for line in ax.get_lines():
                if line.get_label().startswith("_") or len(line.get_xdata()) < 2:
                    continue
                y = np.asarray(line.get_ydata(), float)
                assert np.any(np.isfinite(y[1:]) & np.isfinite(y[:-1])), f"{stem}: {line.get_label()} is empty"


def _data(folder: Path) -> FlightData:
    return FlightData.from_log(read_flight_log(folder), folder.name)


def test_plot_draws_the_quad_mission_as_flown(quad_log, tmp_path, capsys):
    out = tmp_path / "png"
    assert main(["plot", str(quad_log), "--out", str(out)]) == 0
    assert "mission.plan" in capsys.readouterr().out
    _assert_pngs(out)

    data, cols = _data(quad_log), _columns(quad_log)
    plan = read_plan_file(quad_log / "mission.plan", data.home)
    ax = track_figure(data, plan).axes[0]
    truth = _line(ax, TRUTH)
    np.testing.assert_array_equal(truth.get_xdata(), cols["truth_pos_e_m"])     # east right, north up
    np.testing.assert_array_equal(truth.get_ydata(), cols["truth_pos_n_m"])
    planned_neu = np.array([(0.0, 0.0, QUAD_TAKEOFF_M), *QUAD_CORNERS_NEU_M, (0.0, 0.0, 0.0)])
    drawn = _line(ax, PLAN)
    np.testing.assert_allclose(drawn.get_xdata(), planned_neu[:, 1], atol=PLAN_TOLERANCE_M)
    np.testing.assert_allclose(drawn.get_ydata(), planned_neu[:, 0], atol=PLAN_TOLERANCE_M)
    track_en = np.column_stack([truth.get_xdata(), truth.get_ydata()])
    for n, e, _ in QUAD_CORNERS_NEU_M:                   # the drawn track passes each corner (WPNAV_RADIUS 2 m)
        assert np.min(np.hypot(*(track_en - (e, n)).T)) < 2.0, (n, e)

    z = _line(track_3d_figure(data, plan).axes[0], TRUTH).get_data_3d()[2]
    np.testing.assert_array_equal(z, -cols["truth_pos_d_m"])
    assert np.max(z) == pytest.approx(max(c[2] for c in QUAD_CORNERS_NEU_M), abs=0.5)
    height = _line(altitude_figure(data).axes[0], "setpoint").get_ydata()
    np.testing.assert_array_equal(height, -cols["sp_pos_d_m"])
    motors = [ln.get_label() for ln in outputs_figure(data).axes[0].get_lines() if ln.get_label().startswith("motor")]
    assert motors == [f"motor {i}" for i in range(4)]
    _assert_every_legend_entry_draws(data, plan)
    ok = np.isfinite(cols["batt_current_a"])                      # the battery's 10 Hz readings
    t_s, amps = cols["t_s"][ok], cols["batt_current_a"][ok]
    expected_mah = np.sum(np.diff(t_s) * 0.5 * (amps[1:] + amps[:-1])) / 3.6
    drawn = next(ln for ln in battery_figure(data).axes[2].get_lines() if ln.get_label().startswith("drawn"))
    assert drawn.get_ydata()[-1] == pytest.approx(expected_mah, rel=1e-9) and expected_mah > 20.0


def test_plot_draws_the_plane_against_its_mission(plane_log, tmp_path):
    out = tmp_path / "png"
    assert main(["plot", str(plane_log), "--out", str(out)]) == 0
    _assert_pngs(out)
    from sitl.plane_mission import SQUARE_HEIGHT_M, SQUARE_NE_M
    data, cols = _data(plane_log), _columns(plane_log)
    ax = track_figure(data, read_plan_file(plane_log / "mission.plan", HOME)).axes[0]
    np.testing.assert_array_equal(_line(ax, TRUTH).get_ydata(), cols["truth_pos_n_m"])
    drawn = _line(ax, PLAN)
    corners = np.column_stack([drawn.get_ydata(), drawn.get_xdata()])[1:5]       # after the take-off point
    np.testing.assert_allclose(corners, SQUARE_NE_M, atol=PLAN_TOLERANCE_M)
    assert np.max(-cols["truth_pos_d_m"]) > 0.9 * SQUARE_HEIGHT_M                # it climbed to the square
    surfaces = [ln.get_label() for ln in outputs_figure(data).axes[0].get_lines() if ln.get_label()[0] != "_"]
    assert surfaces == ["aileron", "elevator", "rudder"]
    tecs = _line(altitude_figure(data).axes[0], "setpoint (TECS)").get_ydata()
    np.testing.assert_array_equal(tecs, cols["sp_height_m"])
    _assert_every_legend_entry_draws(data, None)


def test_plot_of_a_demo_flown_by_the_cli_draws_the_setpoints(tmp_path):
    """``flightstack sitl --demo`` as a user types it, then ``flightstack plot`` on its log (into LOG/plots):
    no mission file, so the quad's position setpoint is the plan."""
    run = subprocess.run([sys.executable, "-m", "flightstack.cli", "sitl", "--vehicle", "quad", "--demo",
                          "--speedup", "0", "--duration", "12",
                          "--log-dir", str(tmp_path / "logs"), "--mavlink", "udpin:127.0.0.1:0"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    (folder,) = (tmp_path / "logs").iterdir()
    assert main(["plot", str(folder)]) == 0
    _assert_pngs(folder / "plots")
    data, cols = _data(folder), _columns(folder)
    assert "track" in figures(data, None)
    ax = track_figure(data, None).axes[0]
    np.testing.assert_array_equal(_line(ax, SETPOINT).get_xdata(), cols["sp_pos_e_m"])
    assert np.nanmax(-cols["truth_pos_d_m"]) == pytest.approx(10.0, abs=0.5)     # the demo's 10 m hover


def test_plot_finds_a_mission_uploaded_over_mavlink_in_the_tlog(tmp_path, capsys):
    """No mission file beside the log: the plan is the mission a GCS uploaded, read back from flight.tlog."""
    from mavlink_sitl import SitlThread
    from flightstack.mavlink import mission_client
    folder = tmp_path / "log"
    with SitlThread(["udpin:127.0.0.1:0"], speedup=5.0, seed=6, home=HOME, log_dir=folder) as sitl:
        conn = mission_client.connect(f"udpout:127.0.0.1:{sitl.endpoint.local_addresses[0][1]}", timeout_s=10.0)
        mission_client.upload(conn, quad_mission())
        conn.close()
    assert main(["plot", str(folder), "--out", str(tmp_path / "png")]) == 0
    assert "plan: " in (said := capsys.readouterr().out) and said.rstrip().endswith("flight.tlog)"), said
    data = _data(folder)
    drawn = _line(track_figure(data, find_plan(folder, data.home)).axes[0], PLAN)
    planned_neu = np.array([(0.0, 0.0, QUAD_TAKEOFF_M), *QUAD_CORNERS_NEU_M, (0.0, 0.0, 0.0)])
    np.testing.assert_allclose(drawn.get_xdata(), planned_neu[:, 1], atol=PLAN_TOLERANCE_M)
    np.testing.assert_allclose(drawn.get_ydata(), planned_neu[:, 0], atol=PLAN_TOLERANCE_M)


@pytest.mark.parametrize("damage, message", [
    ("missing", "no such log folder"),
    ("empty", "flight.arrow: cannot read"),
    ("garbage", "not an Arrow IPC stream"),
    ("stepless", "holds no steps"),
])
def test_plot_of_a_missing_or_corrupt_log_exits_2_saying_why(quad_log, tmp_path, capsys, damage, message):
    folder = tmp_path / "log"
    if damage != "missing":
        folder.mkdir()
    if damage == "garbage":
        shutil.copy(quad_log / "events.arrow", folder / "events.arrow")
        (folder / "flight.arrow").write_bytes(b"\x00garbage" * 64)
    if damage == "stepless":                         # a run stopped before its first step
        FlightLogWriter(folder, read_flight_log(quad_log).table.column_names, {"vehicle": "quad"}).close()
    assert main(["plot", str(folder), "--out", str(tmp_path / "png")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("flightstack plot: ") and message in err and "Traceback" not in err, err
    assert not (tmp_path / "png").exists()


def test_plot_of_a_bad_plan_file_exits_2(quad_log, tmp_path, capsys):
    bad = tmp_path / "bad.waypoints"
    bad.write_text("not a mission\n")
    assert main(["plot", str(quad_log), "--plan", str(bad), "--out", str(tmp_path / "png")]) == 2
    assert "not a QGC WPL 110 file" in capsys.readouterr().err
