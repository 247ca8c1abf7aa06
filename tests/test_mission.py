"""Missions: item checks and the store (old list kept on any rejection), mission files, and AUTO flying
missions in the full SITL (MuJoCo physics, sensors, the autopilot on its own EKF)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from flightstack.copter.modes import CopterMode
from flightstack.frames import geodetic_to_ned, ned_to_geodetic
from flightstack.copter.navigation.auto import leg_speed_mps
from flightstack.navigation.mission_runner import MissionState
from flightstack.navigation.mission import (CAPACITY, Cmd, Frame, MissionItem, MissionResult, MissionStore,
                                            MissionType, check_item, check_list, command_item, home_item,
                                            waypoint)
from flightstack.navigation.plan_files import read_plan, read_waypoints
from scenario import make_sim

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
HOME = (47.397742, 8.545594, 488.0)


def square(seq0: int = 1, side_m: float = 15.0, alt_m: float = 12.0, origin=HOME) -> list[MissionItem]:
    corners = [(side_m, 0.0), (side_m, side_m), (0.0, side_m), (0.0, 0.0)]
    items = []
    for i, (n, e) in enumerate(corners):
        lat, lon, _ = ned_to_geodetic(np.array([n, e, 0.0]), origin)
        items.append(waypoint(seq0 + i, lat, lon, alt_m))
    return items


def mission(*body: MissionItem) -> list[MissionItem]:
    """Home placeholder + ``body``, renumbered."""
    return [replace(it, seq=i) for i, it in enumerate([home_item(*HOME), *body])]


TAKEOFF = waypoint(0, 0.0, 0.0, 10.0, Cmd.NAV_TAKEOFF)


# ------------------------------------------------------------------------------------------ item checks
@pytest.mark.parametrize("item, result", [
    (waypoint(1, 47.4, 8.5, 10, frame=1), MissionResult.UNSUPPORTED_FRAME),                 # LOCAL_NED
    (waypoint(1, 47.4, 8.5, 10, frame=Frame.MISSION), MissionResult.UNSUPPORTED_FRAME),
    (waypoint(1, 47.4, 8.5, 10, frame=10), MissionResult.UNSUPPORTED_FRAME),                # terrain
    (waypoint(1, 47.4, 8.5, 10, params=(-1.0, 0, 0, math.nan)), MissionResult.INVALID_PARAM1),
    (waypoint(1, 47.4, 8.5, 10, params=(0, math.nan, 0, math.nan)), MissionResult.INVALID_PARAM2),
    (waypoint(1, 47.4, 8.5, 10, params=(0, 0, 0, math.inf)), MissionResult.INVALID_PARAM4),
    (waypoint(1, 91.0, 8.5, 10), MissionResult.INVALID_PARAM5_X),
    (waypoint(1, 47.4, -181.0, 10), MissionResult.INVALID_PARAM6_Y),
    (waypoint(1, 47.4, 8.5, math.nan), MissionResult.INVALID_PARAM7),
    (waypoint(1, 47.4, 8.5, 10, command=31000), MissionResult.UNSUPPORTED),                 # unknown
    (waypoint(1, 47.4, 8.5, 10, command=Cmd.NAV_RALLY_POINT), MissionResult.UNSUPPORTED),   # wrong type
    (command_item(1, Cmd.DO_CHANGE_SPEED, (1, 0.0, -1, 0)), MissionResult.INVALID_PARAM2),
    (command_item(1, Cmd.DO_CHANGE_SPEED, (7, 5.0, -1, 0)), MissionResult.INVALID_PARAM1),
    (command_item(1, Cmd.DO_JUMP, (0, 1, 0, 0)), MissionResult.INVALID_PARAM1),             # to home
    (command_item(1, Cmd.DO_JUMP, (1, 1, 0, 0)), MissionResult.INVALID_PARAM1),             # to itself
    (command_item(1, Cmd.DO_JUMP, (5, 1, 0, 0)), MissionResult.INVALID_PARAM1),             # past the end
    (command_item(1, Cmd.DO_JUMP, (2, 1.5, 0, 0)), MissionResult.INVALID_PARAM2),
    (command_item(1, Cmd.DO_SET_HOME, (0, 0, 0, 0)), MissionResult.UNSUPPORTED_FRAME),      # no location
    (command_item(1, Cmd.NAV_RETURN_TO_LAUNCH), MissionResult.ACCEPTED),
    (command_item(1, Cmd.DO_JUMP, (2, -1, 0, 0)), MissionResult.ACCEPTED),
    (waypoint(1, 47.4, 8.5, 10, frame=Frame.GLOBAL), MissionResult.ACCEPTED),
    (waypoint(1, 0.0, 0.0, 0.0, Cmd.NAV_LAND), MissionResult.ACCEPTED),                     # land here
])
def test_item_checks(item, result):
    assert check_item(item, MissionType.MISSION, 4) is result


def test_fence_and_rally_items_are_checked_against_their_own_type():
    vertex = waypoint(0, 47.4, 8.5, 0, Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION, Frame.GLOBAL, (4, 0, 0, 0))
    assert check_item(vertex, MissionType.FENCE, 4) is MissionResult.ACCEPTED
    assert check_item(vertex, MissionType.MISSION, 4) is MissionResult.UNSUPPORTED
    two_sided = waypoint(0, 47.4, 8.5, 0, Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION, Frame.GLOBAL, (2, 0, 0, 0))
    assert check_item(two_sided, MissionType.FENCE, 2) is MissionResult.INVALID_PARAM1
    circle = waypoint(0, 47.4, 8.5, 0, Cmd.NAV_FENCE_CIRCLE_EXCLUSION, Frame.GLOBAL, (0, 0, 0, 0))
    assert check_item(circle, MissionType.FENCE, 1) is MissionResult.INVALID_PARAM1
    rally = waypoint(0, 47.4, 8.5, 30, Cmd.NAV_RALLY_POINT)
    assert check_item(rally, MissionType.RALLY, 1) is MissionResult.ACCEPTED
    assert check_item(rally, MissionType.FENCE, 1) is MissionResult.UNSUPPORTED


# ------------------------------------------------------------------------------------------ the store
def test_rejected_list_keeps_the_old_one_and_reports_the_item():
    store = MissionStore()
    good = mission(TAKEOFF, *square())
    assert store.replace(MissionType.MISSION, good) == (MissionResult.ACCEPTED, -1)
    version = store.version()
    bad = mission(TAKEOFF, waypoint(0, 47.4, 8.5, 10, frame=Frame.MISSION))
    assert store.replace(MissionType.MISSION, bad) == (MissionResult.UNSUPPORTED_FRAME, 2)
    shuffled = [good[0], good[2], good[1]]
    assert store.replace(MissionType.MISSION, shuffled) == (MissionResult.INVALID_SEQUENCE, 1)
    too_many = mission(*[waypoint(0, 47.4, 8.5, 10)] * CAPACITY[MissionType.MISSION])
    assert store.replace(MissionType.MISSION, too_many)[0] is MissionResult.NO_SPACE
    assert store.items() == tuple(good) and store.version() == version


def test_item_zero_of_a_mission_is_only_a_home_placeholder():
    """ArduPilot numbering: whatever sits in slot 0 is not checked (nor flown); fence/rally have no slot."""
    store = MissionStore()
    odd_home = MissionItem(0, 99, 31000)
    assert store.replace(MissionType.MISSION, [odd_home, *square()])[0] is MissionResult.ACCEPTED
    fence = [MissionItem(0, 99, 31000, mission_type=MissionType.FENCE)]
    assert store.replace(MissionType.FENCE, fence) == (MissionResult.UNSUPPORTED, 0)


def test_lists_are_independent_and_clear_all_clears_all():
    store = MissionStore()
    rally = [waypoint(0, 47.4, 8.5, 30, Cmd.NAV_RALLY_POINT, mission_type=MissionType.RALLY)]
    assert store.replace(MissionType.MISSION, mission(*square()))[0] is MissionResult.ACCEPTED
    assert store.replace(MissionType.RALLY, rally)[0] is MissionResult.ACCEPTED
    store.clear(MissionType.RALLY)
    assert store.count(MissionType.RALLY) == 0 and store.count() == 5
    store.clear(MissionType.ALL)
    assert store.count() == 0


def test_leg_speed_limits_horizontal_and_vertical_parts():
    assert leg_speed_mps(np.array([10.0, 0, 0]), 5.0, 2.5, 1.5) == pytest.approx(5.0)
    assert leg_speed_mps(np.array([0.0, 0, -10.0]), 5.0, 2.5, 1.5) == pytest.approx(2.5)
    assert leg_speed_mps(np.array([0.0, 0, 10.0]), 5.0, 2.5, 1.5) == pytest.approx(1.5)
    diagonal = np.array([10.0, 0.0, -10.0])          # 5 m/s horizontally would climb at 5 m/s: capped
    assert leg_speed_mps(diagonal, 5.0, 2.5, 1.5) == pytest.approx(2.5 * math.sqrt(2))


# ------------------------------------------------------------------------------------------ files
def test_example_files_hold_a_valid_takeoff_square_and_rtl():
    wpl = read_waypoints(MISSIONS / "square.waypoints")
    plan = read_plan(MISSIONS / "square.plan")[MissionType.MISSION]
    for items in (wpl, plan):
        assert check_list(items, MissionType.MISSION) == (MissionResult.ACCEPTED, -1)
        cmds = [it.command for it in items[1:]]
        assert cmds == [Cmd.NAV_TAKEOFF] + [Cmd.NAV_WAYPOINT] * 4 + [Cmd.NAV_RETURN_TO_LAUNCH]
        home = items[0]
        corners = [geodetic_to_ned(it.lat_deg, it.lon_deg, 0.0, (home.lat_deg, home.lon_deg, 0.0))
                   for it in items[2:6]]
        sides = [np.linalg.norm(corners[(i + 1) % 4] - corners[i]) for i in range(4)]
        assert all(10.0 <= s <= 20.0 for s in sides), sides
        assert all(10.0 <= it.z <= 20.0 for it in items[1:6])
    assert [(a.command, a.x, a.y, a.z) for a in wpl] == [(b.command, b.x, b.y, b.z) for b in plan]


def test_waypoints_file_errors(tmp_path):
    bad = tmp_path / "bad.waypoints"
    bad.write_text("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.4\t8.5\n")
    with pytest.raises(ValueError, match="12 fields"):
        read_waypoints(bad)
    bad.write_text("hello\n")
    with pytest.raises(ValueError, match="QGC WPL 110"):
        read_waypoints(bad)


# ------------------------------------------------------------------------------------------ AUTO in the SITL
def _ready(sim):
    ap = sim.autopilot
    assert sim.wait_until(lambda: ap.estimator.converged and not ap.prearm_failures(), timeout_s=20.0), \
        ap.prearm_failures()
    assert sim.set_mode("GUIDED").ok
    return ap


def _fly(sim, timeout_s: float, until=None):
    """Step until ``until()`` (default: disarmed); return {seq: (t_s, estimate, truth)} at each reach."""
    ap = sim.autopilot
    task = ap.tasks[CopterMode.AUTO]
    reached: dict[int, list] = {}

    def check():
        while task.reached:
            reached.setdefault(task.reached.popleft(), []).append(
                (sim.time_s, ap.state.pos_ned_m.copy(), sim.truth.pos_ned_m.copy()))
        return until() if until is not None else not ap.armed
    assert sim.wait_until(check, timeout_s), f"timed out at item {task.current_seq}, reached {sorted(reached)}"
    return reached


def _ned(sim, item: MissionItem) -> np.ndarray:
    """An item's location in the estimator's NED (relative altitudes above home)."""
    ap = sim.autopilot
    ned = geodetic_to_ned(item.lat_deg, item.lon_deg, 0.0, ap.estimator.origin)
    ned[2] = ap.home_ned_m[2] - item.z
    return ned


def test_auto_flies_a_square_from_the_ground_and_returns():
    """MISSION_START armed on the ground: takeoff, the four corners within WPNAV_RADIUS (by the estimate the
    vehicle flies on, and by truth within the GPS error), back home by RTL, landed and disarmed."""
    with make_sim(seed=11) as sim:
        ap = _ready(sim)
        body = mission(TAKEOFF, *square(origin=ap.estimator.origin), command_item(0, Cmd.NAV_RETURN_TO_LAUNCH))
        assert ap.missions.replace(MissionType.MISSION, body)[0] is MissionResult.ACCEPTED
        assert ap.arm().ok
        assert ap.mission_start(0, 0).ok and ap.mode == CopterMode.AUTO
        reached = _fly(sim, 120.0)
        assert sorted(reached) == [1, 2, 3, 4, 5, 6] and all(len(v) == 1 for v in reached.values())
        times = [reached[s][0][0] for s in range(1, 7)]
        assert times == sorted(times)
        radius = ap.params["WPNAV_RADIUS"]
        truth_offset = geodetic_to_ned(*ap.estimator.origin, HOME)      # estimator origin vs sim home
        for seq in range(2, 6):
            _, est, truth = reached[seq][0]
            target = _ned(sim, body[seq])
            assert np.linalg.norm(est - target) <= radius
            assert np.linalg.norm(truth - (target + truth_offset)) <= radius + 1.5
        assert reached[1][0][1][2] == pytest.approx(ap.home_ned_m[2] - 10.0, abs=radius)
        assert ap.tasks[CopterMode.AUTO].state is MissionState.COMPLETE
        assert np.linalg.norm(sim.truth.pos_ned_m[:2] - ap.home_ned_m[:2] - truth_offset[:2]) < 2.0
        assert sim.truth.on_ground


def test_do_jump_repeats_and_do_change_speed_applies():
    """takeoff, A, B, JUMP→A ×2 (A,B flown 3 times), CHANGE_SPEED 2 m/s, C (flown at 2 m/s), then hold."""
    with make_sim(seed=12) as sim:
        ap = _ready(sim)
        a, b, c = square(side_m=10.0, alt_m=8.0, origin=ap.estimator.origin)[:3]
        body = mission(waypoint(0, 0, 0, 8.0, Cmd.NAV_TAKEOFF), a, b, command_item(0, Cmd.DO_JUMP, (2, 2, 0, 0)),
                       command_item(0, Cmd.DO_CHANGE_SPEED, (1, 2.0, -1, 0)), c)
        assert ap.missions.replace(MissionType.MISSION, body)[0] is MissionResult.ACCEPTED
        assert ap.arm().ok and ap.mission_start(0, 0).ok
        task = ap.tasks[CopterMode.AUTO]
        order = []
        speeds = []

        def done():
            while task.reached:
                order.append(task.reached.popleft())
            if order and order[-1] == 3 and task.current_seq == 6:
                speeds.append(float(np.linalg.norm(sim.truth.vel_ned_mps[:2])))
            return task.complete
        assert sim.wait_until(done, 150.0)
        assert order == [1, 2, 3, 2, 3, 2, 3, 6]
        assert max(speeds) == pytest.approx(2.0, abs=0.3)
        hold = ap.state.pos_ned_m.copy()
        sim.run_for(3.0)                                        # mission over: holds at the last waypoint
        assert ap.armed and np.linalg.norm(ap.state.pos_ned_m - hold) < 0.5
        assert np.linalg.norm(hold - _ned(sim, c)) < ap.params["WPNAV_RADIUS"]


def test_mission_start_on_the_ground_needs_a_takeoff_and_land_item_lands_there():
    with make_sim(seed=13) as sim:
        ap = _ready(sim)
        a, b = square(side_m=12.0, alt_m=6.0, origin=ap.estimator.origin)[:2]
        assert ap.missions.replace(MissionType.MISSION, mission(a, b))[0] is MissionResult.ACCEPTED
        assert ap.arm().ok
        assert not ap.mission_start(0, 0).ok and ap.mode == CopterMode.GUIDED
        assert ap.events.history[-1].text == "Auto: Missing Takeoff Cmd"
        land_at_b = waypoint(0, b.lat_deg, b.lon_deg, 0.0, Cmd.NAV_LAND)
        body = mission(waypoint(0, 0, 0, 6.0, Cmd.NAV_TAKEOFF), a, land_at_b)
        assert ap.missions.replace(MissionType.MISSION, body)[0] is MissionResult.ACCEPTED
        assert ap.mission_start(0, 0).ok
        reached = _fly(sim, 90.0, until=lambda: ap.tasks[CopterMode.AUTO].complete and ap.landed)
        assert sorted(reached) == [1, 2, 3]
        assert np.linalg.norm(ap.state.pos_ned_m[:2] - _ned(sim, b)[:2]) < 1.0
        assert sim.truth.on_ground


def test_set_current_in_flight_turns_towards_that_item():
    with make_sim(seed=14) as sim:
        ap = _ready(sim)
        corners = square(side_m=15.0, alt_m=8.0, origin=ap.estimator.origin)
        body = mission(waypoint(0, 0, 0, 8.0, Cmd.NAV_TAKEOFF), *corners)
        assert ap.missions.replace(MissionType.MISSION, body)[0] is MissionResult.ACCEPTED
        assert ap.arm().ok and ap.mission_start(0, 0).ok
        task = ap.tasks[CopterMode.AUTO]
        assert sim.wait_until(lambda: task.current_seq == 2, 30.0)
        task.reached.clear()
        assert not ap.mission_set_current(9).ok
        assert ap.mission_set_current(4).ok
        reached = _fly(sim, 60.0, until=lambda: task.complete)
        assert 2 not in reached and sorted(reached) == [4, 5]


def test_loiter_time_set_home_delay_and_land_here():
    """LOITER_TIME holds its 3 s at its point, DO_SET_HOME (here) moves home there, NAV_DELAY waits 2 s,
    and NAV_LAND with lat = lon = 0 lands where the vehicle is."""
    with make_sim(seed=15) as sim:
        ap = _ready(sim)
        point = square(side_m=10.0, alt_m=6.0, origin=ap.estimator.origin)[0]
        loiter = waypoint(0, point.lat_deg, point.lon_deg, 6.0, Cmd.NAV_LOITER_TIME, params=(3.0, 0, 0, math.nan))
        body = mission(waypoint(0, 0, 0, 6.0, Cmd.NAV_TAKEOFF), loiter, command_item(0, Cmd.DO_SET_HOME, (1, 0, 0, 0)),
                       command_item(0, Cmd.NAV_DELAY, (2.0, -1, -1, -1)), waypoint(0, 0.0, 0.0, 0.0, Cmd.NAV_LAND))
        assert ap.missions.replace(MissionType.MISSION, body)[0] is MissionResult.ACCEPTED
        home_before = ap.home_ned_m.copy()
        assert ap.arm().ok and ap.mission_start(0, 0).ok
        task = ap.tasks[CopterMode.AUTO]
        land_start: list[float] = []

        def landed():
            if task.current_seq == 5 and not land_start:
                land_start.append(sim.time_s)
            return task.complete and ap.landed
        reached = _fly(sim, 60.0, until=landed)
        assert sorted(reached) == [1, 2, 4, 5]
        (t_loiter, est_loiter, _), = reached[2]
        (t_delay, _, _), = reached[4]
        target = _ned(sim, loiter)
        target[2] = home_before[2] - 6.0
        assert np.linalg.norm(est_loiter - target) <= ap.params["WPNAV_RADIUS"]
        assert t_delay - t_loiter == pytest.approx(3.0, abs=0.05)     # a delay is "reached" as it starts
        assert land_start[0] - t_delay == pytest.approx(2.0, abs=0.05)
        assert np.linalg.norm(ap.home_ned_m[:2] - target[:2]) < 1.0 < np.linalg.norm(home_before[:2] - target[:2])
        assert np.linalg.norm(ap.state.pos_ned_m[:2] - target[:2]) < 1.0 and sim.truth.on_ground


def test_a_mission_replaced_in_flight_goes_on_at_the_same_index():
    with make_sim(seed=16) as sim:
        ap = _ready(sim)
        takeoff, origin = waypoint(0, 0, 0, 8.0, Cmd.NAV_TAKEOFF), ap.estimator.origin
        old = mission(takeoff, *square(side_m=12.0, alt_m=8.0, origin=origin))
        new = mission(takeoff, *square(side_m=6.0, alt_m=10.0, origin=origin))
        assert ap.missions.replace(MissionType.MISSION, old)[0] is MissionResult.ACCEPTED
        assert ap.arm().ok and ap.mission_start(0, 0).ok
        task = ap.tasks[CopterMode.AUTO]
        assert sim.wait_until(lambda: task.current_seq == 3, 40.0)
        task.reached.clear()
        assert ap.missions.replace(MissionType.MISSION, new)[0] is MissionResult.ACCEPTED
        reached = _fly(sim, 60.0, until=lambda: task.complete)
        assert sorted(reached) == [3, 4, 5]
        for seq in (3, 4, 5):
            assert np.linalg.norm(reached[seq][0][1] - _ned(sim, new[seq])) <= ap.params["WPNAV_RADIUS"]
