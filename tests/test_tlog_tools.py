"""The flight's tlog in the tools pilots open it with: MAVExplorer's loader and graph engine (MAVProxy, from
PyPI) on the tlog of a ``flightstack sitl --demo`` run as a user starts it, and the record layout that every
tlog reader (MAVExplorer, Mission Planner, UAV Log Viewer) expects: an 8-byte big-endian microsecond
timestamp, then one whole MAVLink frame, to the end of the file.

MAVExplorer's window needs wxPython, which has no wheel for this machine, so its ``loadfile`` steps are run
here as it runs them (the connection with a progress callback, the flight-mode list, the parameters); its
graphs come from ``MAVProxy.modules.lib.grapher`` run up to the data it plots (its ``plot_date`` call is gone
from matplotlib ≥ 3.10, a MAVProxy issue, not the log's)."""

from __future__ import annotations

import struct
import subprocess
import sys
from pathlib import Path

import pytest
from MAVProxy.modules.lib.grapher import MavGraph
from pymavlink import mavutil

from flightstack.mavlink.tlog import TLOG_FILE

DEMO_S = {"quad": 35.0, "plane": 25.0}
MAVLINK2_MAGIC, MAVLINK1_MAGIC = 0xFD, 0xFE     # headers of 10 and 6 bytes, then the payload and a 2-byte CRC
SIGNATURE_BYTES, SIGNED_FLAG = 13, 0x01


@pytest.fixture(scope="module", params=["quad", "plane"])
def demo(request, tmp_path_factory):
    """(vehicle, its tlog, the events printed) of a ``--demo`` flight at full speed."""
    vehicle, logs = request.param, tmp_path_factory.mktemp(request.param)
    run = subprocess.run([sys.executable, "-m", "flightstack.cli", "sitl", "--vehicle", vehicle, "--demo",
                          "--speedup", "0", "--duration", str(DEMO_S[vehicle]), "--log-dir", str(logs),
                          "--mavlink", "udpin:127.0.0.1:0"], capture_output=True, text=True, timeout=180)
    assert run.returncode == 0, run.stderr
    (folder,) = logs.iterdir()
    events = {line.split("INFO: ")[1]: float(line[1:].split("s]")[0]) for line in run.stdout.splitlines()
              if "INFO: " in line}
    return vehicle, folder / TLOG_FILE, events


def test_every_record_is_a_timestamp_and_one_whole_mavlink_frame(demo):
    _, tlog, _ = demo
    data = tlog.read_bytes()
    offset, records, stamps = 0, 0, []
    while offset < len(data):
        (stamp_us,) = struct.unpack_from(">Q", data, offset)
        magic, length = data[offset + 8], data[offset + 9]
        if magic == MAVLINK2_MAGIC:
            size = 10 + length + 2 + (SIGNATURE_BYTES if data[offset + 10] & SIGNED_FLAG else 0)
        else:
            assert magic == MAVLINK1_MAGIC, f"no MAVLink frame at byte {offset + 8}"
            size = 6 + length + 2
        stamps.append(stamp_us)
        offset += 8 + size
        records += 1
    assert offset == len(data) and records > 500
    assert stamps == sorted(stamps)


def test_mavexplorer_loads_the_tlog_with_its_flight_modes(demo):
    vehicle, tlog, events = demo
    progress = []
    mlog = mavutil.mavlink_connection(str(tlog), notimestamps=False, zero_time_base=False,
                                      progress_callback=progress.append)
    assert mlog._count > 500 and progress and "HEARTBEAT" in mlog.messages and "ATTITUDE" in mlog.messages
    modes = mlog.flightmode_list()
    t0 = modes[0][1]
    if vehicle == "quad":
        assert [m[0] for m in modes] == ["STABILIZE", "GUIDED", "LAND"]
        guided = modes[1]
        # the heartbeat that shows a mode comes within its 1 s period of the change
        assert guided[1] - t0 == pytest.approx(events["Mode GUIDED"], abs=1.1)
        assert guided[2] - guided[1] == pytest.approx(events["Mode LAND"] - events["Mode GUIDED"], abs=1.1)
    else:
        assert [m[0] for m in modes] == ["MANUAL", "AUTO"]
        assert modes[1][1] - t0 == pytest.approx(events["Mode AUTO"], abs=1.1)
    assert modes[-1][2] - t0 == pytest.approx(DEMO_S[vehicle], abs=1.5)      # the tlog runs on sim time
    assert mlog.params == {}                          # no GCS fetched the parameters in this flight


def test_mavexplorer_graphs_the_climb(demo):
    vehicle, tlog, _ = demo
    mlog = mavutil.mavlink_connection(str(tlog), notimestamps=False, zero_time_base=False)
    graph = MavGraph()
    graph.add_mav(mlog)
    graph.add_field("GLOBAL_POSITION_INT.relative_alt*0.001")
    graph.add_field("degrees(ATTITUDE.pitch)")
    graph.process([], mlog.flightmode_list(), 0)
    height_m, pitch_deg = graph.y
    assert len(height_m) > 50 and len(pitch_deg) > 100
    if vehicle == "quad":
        assert max(height_m) == pytest.approx(10.0, abs=0.5)        # the demo's 10 m hover
        assert abs(height_m[-1]) < 0.3                               # landed
    else:
        assert max(height_m) > 20.0 and max(pitch_deg) > 5.0          # climbing out
    span_s = (graph.x[0][-1] - graph.x[0][0]) * 86400.0              # matplotlib date numbers: days
    assert span_s == pytest.approx(DEMO_S[vehicle], abs=1.5)


def test_tlog_path_is_the_log_folders(demo):
    _, tlog, _ = demo
    assert tlog.parent.joinpath("flight.arrow").is_file() and Path(tlog).stat().st_size > 10_000
