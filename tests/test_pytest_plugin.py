"""The pytest plugin (sitl/pytest_plugin.py, the ``pytest11`` entry point) as its users meet it: scenario files
run by an inner pytest (``pytester``), each vehicle a real ``flightstack sitl`` subprocess on its own loopback
ports, flown over real pymavlink (and MAVSDK) links."""

from __future__ import annotations

import asyncio
import json
import re
import shlex
import subprocess
import sys
import time
from pathlib import Path
from xml.etree import ElementTree

import pytest
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from flightstack.gcs.vehicle_client import FlightFailed
from flightstack.logs.flight_log import read_flight_log
from sitl.sitl_vehicle import SitlVehicle

pytest_plugins = ["pytester"]

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"

#: the start of an inner scenario file: ``record(request, vehicle)`` leaves what the outer test checks in
#: RECORDS; SQUARE is a mission file of missions/
PREAMBLE = """
import json, os
from pathlib import Path
import pytest

RECORDS = Path({records!r})
SQUARE = Path({square!r})

def record(request, v):
    facts = {{"pid": v.pid, "port": v.gcs_port, "run_dir": str(v.run_dir),
              "worker": os.environ.get("PYTEST_XDIST_WORKER", "main")}}
    (RECORDS / (request.node.name + ".json")).write_text(json.dumps(facts))
"""


def scenario(pytester: pytest.Pytester, body: str) -> Path:
    records = pytester.mkdir("records")
    square = ROOT / "missions" / "square.waypoints"
    pytester.makepyfile(test_scenario=PREAMBLE.format(records=str(records), square=str(square)) + body)
    return records


def records_of(records: Path) -> dict[str, dict]:
    return {p.stem: json.loads(p.read_text()) for p in records.glob("*.json")}


def assert_torn_down(pid: int, run_dir: Path) -> None:
    """The simulator process is gone and its log folder holds the complete flight log and tlog."""
    assert not Path(f"/proc/{pid}").exists(), f"SITL pid {pid} still exists after the test"
    for name in ("flight.arrow", "flight.tlog"):
        assert (run_dir / name).stat().st_size > 0, f"{run_dir / name} missing or empty"
    assert not read_flight_log(run_dir).truncated, "the flight log was not closed (the SITL was killed?)"


def test_passing_scenario_flies_with_its_options_and_tears_down(pytester):
    """Seed, home, wind, a fault and a parameter from the marker all reach the vehicle; a .waypoints file
    uploads (read back as sent); it takes off, lands, and after the test its process is gone, its logs
    complete, and the report has no SITL section."""
    records = scenario(pytester, """
from flightstack.mavlink import mission_client

@pytest.mark.sitl(vehicle="quad", seed=5, home=(47.3977, 8.5456, 488.0), wind=(4.0, 90.0),
                  faults={"SIM_BATT_RES_OHM": 0.015}, params={"FS_GCS_TIMEOUT": 7})
def test_hop(request, sitl_vehicle):
    v = sitl_vehicle
    record(request, v)
    assert v.get_param("SIM_BATT_RES_OHM") == pytest.approx(0.015)
    assert v.get_param("SIM_WIND_SPD") == pytest.approx(4.0)
    assert v.get_param("FS_GCS_TIMEOUT") == pytest.approx(7.0)
    lat, lon, alt = v.home()
    assert lat == pytest.approx(47.3977, abs=1e-4) and lon == pytest.approx(8.5456, abs=1e-4)
    items = v.upload_mission(SQUARE)
    on_board = mission_client.download(v.conn)
    assert [(i.command, i.x, i.y, i.z) for i in on_board[1:]] == [(i.command, i.x, i.y, i.z) for i in items[1:]]
    assert len(items) == 7
    v.take_off(3.0, timeout_s=60)
    assert v.wait_altitude(2.5, 3.5, timeout_s=10) == pytest.approx(3.0, abs=0.5)
    v.land()
    v.wait_mode("LAND", timeout_s=10)
    v.wait_disarmed(timeout_s=60)
""")
    result = pytester.runpytest("-p", "no:cacheprovider")
    result.assert_outcomes(passed=1)
    assert "flightstack SITL" not in result.stdout.str()
    facts = records_of(records)["test_hop"]
    assert_torn_down(facts["pid"], Path(facts["run_dir"]))
    run = read_flight_log(Path(facts["run_dir"])).run                  # what the simulator was started with
    assert (run["vehicle"], run["seed"], run["home"]) == ("quad", 5, [47.3977, 8.5456, 488.0])
    assert (run["wind"]["speed_mps"], run["wind"]["from_dir_deg"]) == (4.0, 90.0)
    assert run["params"]["SIM_BATT_RES_OHM"] == pytest.approx(0.015) and run["params"]["FS_GCS_TIMEOUT"] == 7


def test_failing_scenario_tears_down_and_reports_its_logs(pytester):
    """A wait that runs out fails the test with what it waited for and saw; the report's SITL section names
    the pid, flight log and tlog (junitxml's properties too), the process is gone afterwards and both files
    are there. The ini's ``sitl_speedup`` is the one it ran at."""
    scenario(pytester, """
def test_climbs_too_high(sitl_vehicle):
    sitl_vehicle.take_off(3.0, timeout_s=60)
    sitl_vehicle.wait_altitude(50.0, timeout_s=2)
""")
    pytester.makeini("[pytest]\nsitl_speedup = 20\n")
    junit = pytester.path / "junit.xml"
    result = pytester.runpytest("-p", "no:cacheprovider", f"--junitxml={junit}")
    result.assert_outcomes(failed=1)
    out = result.stdout.str()
    assert re.search(r"FlightFailed: timed out after 2 s waiting for a height of 50\.\.inf m \(last: \d\.\d\d m\)",
                     out), out
    assert "flightstack SITL" in out
    pid = int(re.search(r"quad SITL pid (\d+) \(running until teardown\)", out)[1])
    log, tlog = re.search(r"flight log: (\S+), tlog: (\S+)", out).groups()
    assert Path(log).parent == Path(tlog).parent
    assert_torn_down(pid, Path(log).parent)
    properties = {p.get("name"): p.get("value") for p in ElementTree.parse(junit).iter("property")}
    assert properties == {"flight_log": log, "tlog": tlog}
    console = Path(re.search(r"console: (\S+)", out)[1]).read_text()
    assert "flightstack SITL: quad, seed 0, speedup 20, log " in console          # the ini's speedup


def test_two_scenarios_run_in_parallel_without_port_clashes(pytester):
    """``pytest -n 2`` (pytest-xdist, in a subprocess: the plugin comes from the entry point): a quad and a
    plane scenario on two workers, each on its own ports, both pass and both tear down."""
    records = scenario(pytester, """
def test_quad(request, sitl_vehicles):
    v = sitl_vehicles.start(vehicle="quad", seed=11)
    record(request, v)
    v.take_off(2.0, timeout_s=60)

def test_plane(request, sitl_vehicles):
    v = sitl_vehicles.start(vehicle="plane", seed=12)
    record(request, v)
    v.wait_mode("MANUAL", timeout_s=30)
    v.arm(None, timeout_s=60)
""")
    result = pytester.runpytest_subprocess("-p", "no:cacheprovider", "-n", "2", timeout=240)
    result.assert_outcomes(passed=2)
    facts = records_of(records)
    assert sorted(facts) == ["test_plane", "test_quad"]
    quad, plane = facts["test_quad"], facts["test_plane"]
    assert {quad["worker"], plane["worker"]} == {"gw0", "gw1"}
    assert quad["port"] != plane["port"] and quad["pid"] != plane["pid"] and quad["run_dir"] != plane["run_dir"]
    for f in (quad, plane):
        assert_torn_down(f["pid"], Path(f["run_dir"]))


def test_example_scenario_file_runs_as_written():
    """README's command for examples/test_scenario_example.py, run as written from the repository root (with
    this interpreter, and no cache written): every scenario in the file passes, two at a time."""
    (line,) = [ln for ln in re.findall(r"^```bash\n(.*?)^```", README.read_text(), re.MULTILINE | re.DOTALL)
               for ln in ln.splitlines() if "examples/test_scenario_example.py" in ln]
    argv = shlex.split(line.split("#")[0])
    assert argv[:3] == ["python3", "-m", "pytest"], line
    out = subprocess.run([sys.executable, *argv[1:], "-p", "no:cacheprovider"], cwd=ROOT, capture_output=True,
                         text=True, timeout=240)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]
    assert re.search(r"\b3 passed\b", out.stdout), out.stdout[-2000:]


def test_mavsdk_on_request_shares_the_vehicle_with_pymavlink(sitl_vehicles):
    """``mavsdk=True``: MAVSDK arms the vehicle over its own link; the pymavlink client sees it armed."""
    v = sitl_vehicles.start(vehicle="quad", seed=4, mavsdk=True)

    async def arm() -> None:
        async with v.mavsdk_system() as system:
            telemetry, action = TelemetryAsync(system), ActionAsync(system)
            async for health in telemetry.subscribe_health():
                if health.is_armable:
                    break
            await action.arm()
    asyncio.run(asyncio.wait_for(arm(), 60))
    v.wait(["HEARTBEAT"], lambda m: m.base_mode & 128, timeout_s=10, what="an armed heartbeat")


def test_faults_must_be_sim_parameters(tmp_path):
    with pytest.raises(ValueError, match=r"faults are SIM_\* parameters; give \['ARMING_CHECK'\] as params"):
        SitlVehicle(tmp_path, faults={"ARMING_CHECK": 0})
    assert not (tmp_path / "console.txt").exists()         # refused before anything started


def test_a_sitl_that_cannot_start_fails_at_once_with_its_console(tmp_path):
    """No waiting out the heartbeat timeout (here 120 s) for a simulator that exited: the exit and its own error
    are the message, within the time its start-up takes (measured 5 s loaded; asserted 60 s)."""
    start_s = time.monotonic()
    with pytest.raises(FlightFailed, match=r"flightstack sitl exited 2 before its first heartbeat; console .*\n"
                                           r"flightstack sitl: error: policy \S+missing\.pt: no such file"):
        SitlVehicle(tmp_path, args=["--policy", str(tmp_path / "missing.pt")], connect_timeout_s=120.0)
    assert time.monotonic() - start_s < 60.0
