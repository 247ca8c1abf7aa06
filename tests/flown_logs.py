"""Short flights in the real SITL (MuJoCo quad, JSBSim plane), logged, with their mission saved beside
the log as a QGroundControl .plan (how a pilot keeps a flight's plan with its log): the inputs of the log
tools' tests (tests/test_plots.py, tests/test_log_export.py)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from flightstack.frames import ned_to_geodetic
from flightstack.navigation.mission import Cmd, MissionItem, MissionResult, MissionType, home_item, waypoint
from flightstack.navigation.plan_files import write_plan
from sitl.simulation import SimConfig, Simulation

HOME = (47.397742, 8.545594, 488.0)
#: the quad's mission, (north, east, height above home) metres: take off, a 12 m square at 8-10 m, land home
QUAD_TAKEOFF_M = 8.0
QUAD_CORNERS_NEU_M = ((12.0, 0.0, 8.0), (12.0, 12.0, 10.0), (0.0, 12.0, 8.0))
PLANE_FLIGHT_S = 45.0


def _at(n_m: float, e_m: float, up_m: float, command: int = Cmd.NAV_WAYPOINT) -> MissionItem:
    lat, lon, _ = ned_to_geodetic(np.array([n_m, e_m, 0.0]), HOME)
    return waypoint(0, lat, lon, up_m, command)


def quad_mission() -> list[MissionItem]:
    body = [home_item(*HOME), waypoint(0, 0.0, 0.0, QUAD_TAKEOFF_M, Cmd.NAV_TAKEOFF),
            *(_at(*c) for c in QUAD_CORNERS_NEU_M), _at(0.0, 0.0, 0.0, Cmd.NAV_LAND)]
    return [replace(it, seq=i) for i, it in enumerate(body)]


def _ready(sim: Simulation) -> None:
    ap = sim.autopilot
    assert sim.wait_until(lambda: ap.estimator.converged and not ap.prearm_failures(), timeout_s=20.0), \
        ap.prearm_failures()


def fly_quad_mission(folder: Path, seed: int = 3) -> list[MissionItem]:
    """Fly :func:`quad_mission` in AUTO from the ground until landed and disarmed; its log in ``folder``."""
    items = quad_mission()
    with Simulation(SimConfig(seed=seed, speedup=0, home=HOME, log_dir=folder)) as sim:
        ap = sim.autopilot
        _ready(sim)
        assert sim.set_mode("GUIDED").ok
        assert ap.missions.replace(MissionType.MISSION, items)[0] is MissionResult.ACCEPTED
        assert ap.arm().ok and ap.mission_start(0, 0).ok
        assert sim.wait_until(lambda: not ap.armed, timeout_s=90.0), f"still armed in mode {ap.mode}"
    write_plan(folder / "mission.plan", {MissionType.MISSION: items})
    return items


def fly_plane_mission(folder: Path, seed: int = 3) -> list[MissionItem]:
    """The plane scenario mission (sitl.plane_mission) in AUTO, take-off and the first legs of its square."""
    from sitl.plane_mission import mission
    items = mission(HOME)
    with Simulation(SimConfig(vehicle="plane", seed=seed, speedup=0, home=HOME, log_dir=folder)) as sim:
        ap = sim.autopilot
        _ready(sim)
        assert ap.missions.replace(MissionType.MISSION, items)[0] is MissionResult.ACCEPTED
        assert ap.arm().ok and ap.mission_start().ok
        sim.run_for(PLANE_FLIGHT_S)
    write_plan(folder / "mission.plan", {MissionType.MISSION: items})
    return items
