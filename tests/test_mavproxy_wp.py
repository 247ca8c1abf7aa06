"""MAVProxy, run non-interactively, loads ``missions/square.waypoints`` into the SITL (``wp load``); a
pymavlink download over a second connection then shows the vehicle holds exactly those items (home, as
ArduPilot reports it, at 0).

``--target-system/--target-component`` make MAVProxy file the loaded plan under vehicle 1 at once: its wp
module keeps one list per vehicle, and a ``--cmd`` runs before the vehicle's heartbeat has been seen."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from clients import executable
from flightstack.frames import ned_to_geodetic
from flightstack.navigation.mission import Frame, MissionType
from flightstack.navigation.plan_files import read_waypoints
from mission_gcs import Gcs, running_sitl, same_item

WAYPOINTS = Path(__file__).resolve().parents[1] / "missions" / "square.waypoints"


def test_mavproxy_wp_load(tmp_path):
    expected = read_waypoints(WAYPOINTS)
    mavproxy_py = executable("mavproxy.py")
    # Protocol only (upload, download; nothing flies): on truth the NED origin, so home, is fixed from step one.
    with running_sitl(speedup=2.0, state_source="truth") as (sim, port):
        mavproxy = subprocess.Popen(
            [sys.executable, mavproxy_py, f"--master=udpout:127.0.0.1:{port}", "--non-interactive",
             "--default-modules=wp", "--target-system=1", "--target-component=1", f"--cmd=wp load {WAYPOINTS}"],
            cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        try:
            deadline = time.monotonic() + 30.0
            while sim.mavlink.mission.stats.uploads == 0 and time.monotonic() < deadline:
                assert mavproxy.poll() is None, "MAVProxy exited"
                time.sleep(0.1)
            assert sim.mavlink.mission.stats.uploads == 1, "MAVProxy's upload did not complete"
            gcs = Gcs(port)
            got = gcs.download(MissionType.MISSION)
            gcs.close()
        finally:
            mavproxy.terminate()
            output, _ = mavproxy.communicate(timeout=20)
        lat, lon, alt = ned_to_geodetic(sim.autopilot.home_ned_m, sim.autopilot.estimator.origin)
    assert f"Sent all {len(expected)} waypoints" in output, output[-3000:]
    assert "Got MISSION_ACK: TYPE_MISSION: ACCEPTED" in output, output[-3000:]
    assert got is not None and len(got) == len(expected)
    assert all(same_item(a, b) for a, b in zip(expected[1:], got[1:]))
    assert got[0].frame == Frame.GLOBAL and (got[0].x, got[0].y) == (round(lat * 1e7), round(lon * 1e7))
    assert got[0].z == pytest.approx(alt, abs=0.01)
