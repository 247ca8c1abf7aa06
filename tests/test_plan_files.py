"""Plan files read and written (flightstack.navigation.plan_files), the distance camera trigger, and
``flightstack mission`` against a real ``flightstack sitl`` process: file → upload → download → file is
byte for byte the same, for the mission, fence and rally lists of a ``.plan`` and for ``QGC WPL 110``."""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from clients import Console
from flightstack.navigation.camera_trigger import CameraTrigger
from flightstack.navigation.mission import (Cmd, Frame, MissionItem, MissionResult, MissionType, check_item,
                                            command_item, home_item, waypoint)
from flightstack.navigation.plan_files import (PlanFileError, format_plan, format_waypoints, read_plan,
                                               read_waypoints, write_plan, write_waypoints)

REPO = Path(__file__).resolve().parents[1]
MISSIONS = REPO / "missions"
HOME = (47.397742, 8.545594, 488.0)            # the SITL's default home: item 0 of a download


def rich_plan() -> dict[MissionType, list[MissionItem]]:
    """Every kind of item a .plan holds, with params that are not exact in float32 (0.3, 2.7) and NaN yaw."""
    lat, lon, _ = HOME
    mission = [home_item(*HOME), MissionItem(1, Frame.GLOBAL_RELATIVE_ALT_INT, Cmd.NAV_TAKEOFF, z=12.5),
               command_item(2, Cmd.DO_CHANGE_SPEED, (1.0, 2.7, -1.0, 0.0)),
               waypoint(3, lat + 1.23e-4, lon - 4.56e-5, 12.3, params=(0.3, 1.5, 0.0, math.nan)),
               command_item(4, Cmd.DO_SET_CAM_TRIGG_DIST, (4.2, 0.0, 1.0, 0.0)),
               waypoint(5, lat + 2e-4, lon, 20.0, frame=Frame.GLOBAL_RELATIVE_ALT, params=(0.0, 1.0, 0.0, 90.0)),
               waypoint(6, lat, lon + 1e-4, 500.1, Cmd.NAV_LOITER_TIME, Frame.GLOBAL, (5.0, 0.0, 0.0, math.nan)),
               command_item(7, Cmd.DO_SET_CAM_TRIGG_DIST),
               MissionItem(8, Frame.MISSION, Cmd.NAV_RETURN_TO_LAUNCH)]
    square = [(lat + 1e-3, lon - 1e-3), (lat + 1e-3, lon + 1e-3), (lat - 1e-3, lon + 1e-3), (lat - 1e-3, lon - 1e-3)]
    hole = [(lat + 1e-4, lon), (lat, lon + 1e-4), (lat - 1e-4, lon)]
    fence = [waypoint(0, a, b, 0.0, Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION, Frame.GLOBAL, (4, 0, 0, 0),
                      MissionType.FENCE) for a, b in square]
    fence += [waypoint(0, a, b, 0.0, Cmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION, Frame.GLOBAL, (3, 0, 0, 0),
                       MissionType.FENCE) for a, b in hole]
    fence += [waypoint(0, lat + 5e-4, lon, 0.0, Cmd.NAV_FENCE_CIRCLE_EXCLUSION, Frame.GLOBAL, (12.5, 0, 0, 0),
                       MissionType.FENCE)]
    fence = [replace(it, seq=i) for i, it in enumerate(fence)]
    rally = [waypoint(i, lat + d, lon - d, 30.0 + i, Cmd.NAV_RALLY_POINT, Frame.GLOBAL_RELATIVE_ALT, (0, 0, 0, 0),
                      MissionType.RALLY) for i, d in enumerate((3e-4, 6e-4))]
    return {MissionType.MISSION: mission, MissionType.FENCE: fence, MissionType.RALLY: rally}


# ------------------------------------------------------------------------------------------ files alone
@pytest.mark.parametrize("name", ["square.plan", "square.waypoints"])
def test_shipped_files_are_written_as_the_writers_write_them(name):
    path = MISSIONS / name
    text = format_plan(read_plan(path)) if name.endswith(".plan") else format_waypoints(read_waypoints(path))
    assert text == path.read_text()


def test_write_read_write_is_byte_stable_and_keeps_every_field(tmp_path):
    lists = rich_plan()
    write_plan(tmp_path / "a.plan", lists)
    back = read_plan(tmp_path / "a.plan")
    assert format_plan(back) == (tmp_path / "a.plan").read_text()
    for t, items in lists.items():
        assert len(back[t]) == len(items)
        for a, b in zip(items, back[t]):
            assert (a.frame, a.command, a.x, a.y, a.autocontinue) == (b.frame, b.command, b.x, b.y, b.autocontinue)
            for p, q in zip((a.param1, a.param2, a.param3, a.param4, a.z), (b.param1, b.param2, b.param3, b.param4, b.z)):
                assert (math.isnan(p) and math.isnan(q)) or np.float32(p) == np.float32(q)
    write_waypoints(tmp_path / "a.waypoints", lists[MissionType.MISSION])
    assert format_waypoints(read_waypoints(tmp_path / "a.waypoints")) == (tmp_path / "a.waypoints").read_text()
    assert "\t0.3\t" not in (tmp_path / "a.waypoints").read_text() and "\t0.300000\t" in (tmp_path / "a.waypoints").read_text()
    # what float32 carries is written as its shortest decimal: 2.7 stays 2.7, not 2.700000047683716
    assert '2.7,' in (tmp_path / "a.plan").read_text() and "2.7000000" not in (tmp_path / "a.plan").read_text()


@pytest.mark.parametrize("text, message", [
    ("{", "not JSON"),
    ('{"fileType": "Mission"}', "not a QGroundControl plan"),
    ('{"fileType": "Plan", "mission": {"items": []}}', "plannedHomePosition"),
    ('{"fileType": "Plan", "mission": {"plannedHomePosition": [47, 8, 488], "items": [{"type": "ComplexItem"}]}}',
     "unsupported item type 'ComplexItem'"),
    ('{"fileType": "Plan", "mission": {"plannedHomePosition": [47, 8, 488], "items": '
     '[{"type": "SimpleItem", "command": 16, "frame": 3, "params": [0, 0, 0]}]}}', "mission item 1: expected 7 params"),
    ('{"fileType": "Plan", "mission": {"plannedHomePosition": [47, 8, 488], "items": []}, '
     '"rallyPoints": {"points": [[47, "x"]]}}', "rally point"),
    ('{"fileType": "Plan", "mission": {"plannedHomePosition": [47, 8, 488], "items": []}, '
     '"geoFence": {"circles": [{"circle": {"center": [47, 8], "radius": "big"}}]}}', "malformed plan \\(ValueError"),
])
def test_bad_plan_files_say_what_is_wrong(tmp_path, text, message):
    path = tmp_path / "bad.plan"
    path.write_text(text)
    with pytest.raises(PlanFileError, match=message):
        read_plan(path)


@pytest.mark.parametrize("text, message", [
    ("hello\n", "not a QGC WPL 110 file"),
    ("QGC WPL 110\n", "no items"),
    ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.4\t8.5\n", ":2: expected 12 fields, got 10"),
    ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.4\t8.5\t488\t1\n1\t0\t3\tsixteen\t0\t0\t0\t0\t47.4\t8.5\t10\t1\n",
     ":3: invalid literal"),
])
def test_bad_waypoints_files_say_what_is_wrong(tmp_path, text, message):
    path = tmp_path / "bad.waypoints"
    path.write_text(text)
    with pytest.raises(PlanFileError, match=message):
        read_waypoints(path)


def test_a_fence_item_a_plan_cannot_hold_is_refused_by_the_writer():
    lists = rich_plan()
    lists[MissionType.FENCE] = lists[MissionType.FENCE][:2]          # a 4-vertex polygon cut after 2
    with pytest.raises(PlanFileError, match="polygon of 4 vertices"):
        format_plan(lists)


# ------------------------------------------------------------------------------------------ camera trigger
def test_cam_trigg_dist_is_checked_and_triggers_every_distance():
    ok = command_item(1, Cmd.DO_SET_CAM_TRIGG_DIST, (5.0, 0.0, 1.0, 0.0))
    assert check_item(ok, MissionType.MISSION, 3) is MissionResult.ACCEPTED
    assert check_item(command_item(1, Cmd.DO_SET_CAM_TRIGG_DIST, (-1.0, 0, 0, 0)), MissionType.MISSION, 3) \
        is MissionResult.INVALID_PARAM1
    assert check_item(command_item(1, Cmd.DO_SET_CAM_TRIGG_DIST, (5.0, 0, 2.0, 0)), MissionType.MISSION, 3) \
        is MissionResult.INVALID_PARAM3
    cam = CameraTrigger()
    cam.set_distance(5.0, 0, np.zeros(3), shoot_now=True)
    for i in range(1, 101):                       # 20 m north in 0.2 m steps, 3 m up: altitude does not count
        cam.update(i * 1000, np.array([0.2 * i, 0.0, -0.03 * i]))
    assert [s.index for s in cam.shots] == [1, 2, 3, 4, 5]
    assert [round(s.pos_ned_m[0], 6) for s in cam.shots] == [0.0, 5.0, 10.0, 15.0, 20.0]
    cam.set_distance(0.0, 0, np.zeros(3), shoot_now=False)
    cam.update(0, np.array([100.0, 0.0, 0.0]))
    assert cam.count == 5


# ------------------------------------------------------------------------------------------ over MAVLink
def mission_cli(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "flightstack.cli", "mission", *args], capture_output=True,
                          text=True, timeout=timeout_s, cwd=REPO)


@pytest.fixture(scope="module")
def sitl_port():
    """One SITL for the transfers (nothing flies). On truth the NED origin, so home, is exactly --home."""
    sitl = Console([sys.executable, "-m", "flightstack.cli", "sitl", "--no-log", "--state", "truth", "--speedup", "1",
                    "--mavlink", "udpin:127.0.0.1:0"], REPO)
    try:
        yield int(sitl.expect(r"MAVLink: udpin:127\.0\.0\.1:0 \(local 127\.0\.0\.1:(\d+)\)", 30)[1])
    finally:
        assert sitl.close(eof=False) == 0, sitl.output[-2000:]


@pytest.mark.parametrize("name", ["square.plan", "rich.plan", "square.waypoints", "rich.waypoints"])
def test_upload_download_is_byte_stable(sitl_port, tmp_path, name):
    if name == "rich.plan":
        write_plan(tmp_path / name, rich_plan())
    elif name == "rich.waypoints":
        write_waypoints(tmp_path / name, rich_plan()[MissionType.MISSION])
    source = tmp_path / name if name.startswith("rich") else MISSIONS / name
    url = f"udpout:127.0.0.1:{sitl_port}"
    up = mission_cli("upload", str(source), "--connect", url)
    assert up.returncode == 0, up.stderr
    down = mission_cli("download", str(tmp_path / f"back{source.suffix}"), "--connect", url)
    assert down.returncode == 0, down.stderr
    assert (tmp_path / f"back{source.suffix}").read_bytes() == source.read_bytes()
    if source.suffix == ".plan":
        counts = [len(v) for v in read_plan(source).values()]
        assert f"downloaded {counts[0]} mission, {counts[1]} fence, {counts[2]} rally items" in down.stdout


def test_show_prints_the_items():
    out = mission_cli("show", str(MISSIONS / "square.plan"))
    assert out.returncode == 0, out.stderr
    lines = out.stdout.splitlines()
    assert lines[0] == "mission: 7 items (item 0: home)" and "NAV_TAKEOFF" in lines[2]
    assert "fence: 1 items" in lines and "NAV_FENCE_CIRCLE_INCLUSION" in out.stdout and "NAV_RALLY_POINT" in out.stdout


def test_bad_file_refused_upload_and_no_vehicle_exit_non_zero(sitl_port, tmp_path):
    bad = tmp_path / "bad.plan"
    bad.write_text('{"fileType": "Plan"}')
    out = mission_cli("upload", str(bad), "--connect", f"udpout:127.0.0.1:{sitl_port}")
    assert out.returncode == 2 and "plannedHomePosition" in out.stderr, out.stderr

    odd = read_waypoints(MISSIONS / "square.waypoints")
    odd[3] = MissionItem(3, Frame.GLOBAL_RELATIVE_ALT_INT, 31000, x=odd[3].x, y=odd[3].y, z=10.0)   # not a command
    write_waypoints(tmp_path / "odd.waypoints", odd)
    out = mission_cli("upload", str(tmp_path / "odd.waypoints"), "--connect", f"udpout:127.0.0.1:{sitl_port}")
    assert out.returncode == 1
    assert out.stderr.strip() == "flightstack mission: upload of the mission list refused: MAV_MISSION_UNSUPPORTED"

    out = mission_cli("download", str(tmp_path / "x.plan"), "--connect", "udpin:127.0.0.1:0", "--timeout", "1")
    assert out.returncode == 1 and "no vehicle heartbeat on udpin:127.0.0.1:0 within 1 s" in out.stderr
    assert not (tmp_path / "x.plan").exists()


def test_the_mission_tool_does_not_import_the_simulator():
    """A ground-station tool: ``flightstack mission`` and the client it uses load no ``sitl`` module."""
    code = ("import sys, flightstack.cli, flightstack.mission_cli, flightstack.mavlink.mission_client; "
            "flightstack.cli.build_parser(); print(sorted(m for m in sys.modules if m.split('.')[0] == 'sitl'))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=REPO, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"
