"""The built-in scenarios of ``flightstack sweep``: each one seeded flight in the full SITL (physics,
sensors, the autopilot on its own filter, ``speedup`` 0), a function of the seed alone returning an
:class:`Outcome`. The seed seeds the simulation and draws the flight's wind (and throw).

* ``hover-wind``: take off to 5 m in GUIDED, hover 8 s in a wind of 0–8 m/s from any direction gusting
  0–3 m/s; fails when the truth strays :data:`HOVER_DRIFT_M` from the setpoint;
* ``square-mission``: an AUTO mission — take off to 5 m, an 8 m square, land at home — in a wind of
  0–5 m/s gusting 0–1.5 m/s; fails unless it lands within :data:`MISSION_TIMEOUT_S`, or if it strays
  :data:`MISSION_DRIFT_M` from the path's setpoint;
* ``throw``: a random physical throw (:func:`sitl.throw.draw_throw`) from a 10 m hover in still air;
  passes when recovered :data:`sitl.throw.RECOVER_S` later (the failure says why not);
* ``plane-circuit``: the fixed wing's demo circuit in AUTO, runway take-off to landing, in a wind of
  0–4 m/s; fails unless it lands and disarms, or if it strays :data:`PLANE_ROUTE_M` from the circuit's
  ground track (:func:`distance_to_route_m`: the turns cut the corners).

Whatever the scenario, it fails as ``crash`` when the vehicle hits the ground or tips past
:data:`CRASH_TILT_DEG` while it should fly (a thrown quad: the ground only; the plane: the tilt only), and
as ``estimator`` when the filter's position is :data:`ESTIMATOR_LIMIT_M` (plane
:data:`PLANE_ESTIMATOR_LIMIT_M`) from the truth; ``timeout`` when a phase
does not finish in time, ``drift`` when the tracking error passes the scenario's limit. A user scenario is
any module-level function of the seed returning an :class:`Outcome` (or a dict of its fields), named as
``path/to/file.py:function`` (or ``package.module:function``).
"""

from __future__ import annotations

import importlib
import importlib.util
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

CRASH, DRIFT, TIMEOUT, ESTIMATOR = "crash", "drift", "timeout", "estimator"
CRASH_TILT_DEG = 80.0
ESTIMATOR_LIMIT_M, PLANE_ESTIMATOR_LIMIT_M = 1.0, 10.0
HOVER_M, HOVER_S, HOVER_DRIFT_M = 5.0, 8.0, 0.5
MISSION_SIDE_M, MISSION_TIMEOUT_S, MISSION_DRIFT_M = 8.0, 60.0, 1.5
THROW_HOVER_M, THROW_LEAD_S = 10.0, 1.0
PLANE_TIMEOUT_S, PLANE_ROUTE_M = 300.0, 40.0
_SP_POS = slice(0, 3)                   # sp_pos_{n,e,d}_m of the copter's trace


@dataclass(frozen=True)
class Outcome:
    """One flight's verdict: passed, or the kind of failure; its worst tracking error (truth against the
    setpoint; NaN when it never got to track), worst estimator position error and the sim seconds flown."""
    passed: bool
    failure: str = ""
    worst_error_m: float = math.nan
    worst_est_error_m: float = math.nan
    sim_s: float = 0.0
    detail: str = ""                    # free text, e.g. the exception of a flight that raised

    @classmethod
    def of(cls, value: Outcome | dict) -> Outcome:
        """A scenario's return value as an Outcome (a user's scenario may return a dict of the fields)."""
        return value if isinstance(value, Outcome) else cls(**dict(value))


class Watch:
    """A step hook: while :attr:`on`, the worst tracking and estimator errors, and whether it crashed."""

    def __init__(self, tracking_error_m: Callable[[object], float], tilt_limit_deg: float = CRASH_TILT_DEG,
                 ground_is_crash: bool = True):
        self.tracking_error_m = tracking_error_m
        self.tilt_limit_deg, self.ground_is_crash = tilt_limit_deg, ground_is_crash
        self.on = False
        self.worst_m = self.worst_est_m = 0.0
        self.crashed = False

    def __call__(self, sim) -> None:
        if not self.on:
            return
        from flightstack.frames import quat_tilt_rad
        self.worst_m = max(self.worst_m, self.tracking_error_m(sim))
        est_error_m = float(np.linalg.norm(sim.autopilot.state.pos_ned_m - sim.truth.pos_ned_m))
        self.worst_est_m = max(self.worst_est_m, est_error_m)
        tilt_deg = math.degrees(quat_tilt_rad(sim.truth.quat))
        self.crashed = (self.crashed or (self.ground_is_crash and sim.truth.on_ground)
                        or tilt_deg > self.tilt_limit_deg)

    def outcome(self, sim, failure: str, drift_m: float, est_limit_m: float = ESTIMATOR_LIMIT_M) -> Outcome:
        """The verdict: a crash or a bad estimate first, then ``failure`` (the scenario's own), then drift."""
        for kind, failed in ((CRASH, self.crashed), (ESTIMATOR, self.worst_est_m > est_limit_m),
                             (failure, bool(failure)), (DRIFT, self.worst_m > drift_m)):
            if failed:
                break
        else:
            kind = ""
        return Outcome(not kind, kind, self.worst_m, self.worst_est_m, sim.time_s)


def _copter_error_m(sim) -> float:
    return float(np.linalg.norm(sim.truth.pos_ned_m - sim.autopilot.trace[_SP_POS]))


def _wind(rng: np.random.Generator, max_mps: float, max_gust_mps: float):
    from sitl.simulation import WindConfig
    return WindConfig(float(rng.uniform(0.0, max_mps)), float(rng.uniform(0.0, 360.0)),
                      float(rng.uniform(0.0, max_gust_mps)))


def _sim(seed: int, wind=None, vehicle: str = "quad"):
    from sitl.simulation import SimConfig, Simulation, WindConfig
    return Simulation(SimConfig(vehicle=vehicle, seed=seed, speedup=0, wind=wind or WindConfig()))


def _not_ready(sim) -> Outcome:
    return Outcome(False, TIMEOUT, sim_s=sim.time_s)


def hover_wind(seed: int) -> Outcome:
    from sitl.eval_scenarios import take_off
    with _sim(seed, _wind(np.random.default_rng(seed), 8.0, 3.0)) as sim:
        if not take_off(sim, settle_s=1.0, height_m=HOVER_M):
            return _not_ready(sim)
        watch = Watch(_copter_error_m)
        sim.step_hooks.append(watch)
        watch.on = True
        sim.run_for(HOVER_S)
        return watch.outcome(sim, "", HOVER_DRIFT_M)


def _square(origin: tuple[float, float, float]) -> list:
    from flightstack.frames import ned_to_geodetic
    from flightstack.navigation.mission import Cmd, home_item, waypoint
    corners = ((MISSION_SIDE_M, 0.0), (MISSION_SIDE_M, MISSION_SIDE_M), (0.0, MISSION_SIDE_M), (0.0, 0.0))
    items = [home_item(*origin), waypoint(1, 0.0, 0.0, HOVER_M, Cmd.NAV_TAKEOFF)]
    for north_m, east_m in corners:
        lat, lon, _ = ned_to_geodetic(np.array([north_m, east_m, 0.0]), origin)
        items.append(waypoint(len(items), lat, lon, HOVER_M))
    items.append(waypoint(len(items), 0.0, 0.0, 0.0, Cmd.NAV_LAND))
    return items


def square_mission(seed: int) -> Outcome:
    from flightstack.copter.modes import CopterMode
    from flightstack.navigation.mission import MissionResult, MissionType
    with _sim(seed, _wind(np.random.default_rng(seed), 5.0, 1.5)) as sim:
        ap = sim.autopilot
        if not sim.wait_until(lambda: ap.estimator.converged and not ap.prearm_failures(), timeout_s=15.0):
            return _not_ready(sim)
        if ap.missions.replace(MissionType.MISSION, _square(ap.estimator.origin))[0] is not MissionResult.ACCEPTED:
            raise RuntimeError("square mission rejected")
        if not (ap.arm().ok and ap.mission_start(0, 0).ok):
            return _not_ready(sim)
        auto = ap.tasks[CopterMode.AUTO]
        watch = Watch(_copter_error_m)
        sim.step_hooks.append(watch)
        t_end_s = sim.time_s + MISSION_TIMEOUT_S
        if not sim.wait_until(lambda: auto.current_seq >= 2, timeout_s=MISSION_TIMEOUT_S):   # take-off done
            return watch.outcome(sim, TIMEOUT, MISSION_DRIFT_M)
        watch.on = True
        in_time = sim.wait_until(lambda: auto.current_seq >= ap.missions.count() - 1,
                                 timeout_s=t_end_s - sim.time_s)               # the square flown: landing
        watch.on = False
        landed = in_time and sim.wait_until(lambda: auto.complete and ap.landed, timeout_s=t_end_s - sim.time_s)
        return watch.outcome(sim, "" if landed else TIMEOUT, MISSION_DRIFT_M)


def throw(seed: int) -> Outcome:
    from sitl.eval_scenarios import take_off
    from sitl.throw import RECOVER_S, draw_throw, recovery_outcome, throw_physically
    thrown = draw_throw(np.random.default_rng(seed))
    with _sim(seed) as sim:
        if not take_off(sim, settle_s=1.0, height_m=THROW_HOVER_M):
            return _not_ready(sim)
        sim.run_for(THROW_LEAD_S)
        hover_ned_m = sim.autopilot.trace[_SP_POS].copy()
        watch = Watch(lambda s: float(np.linalg.norm(s.truth.pos_ned_m - hover_ned_m)), tilt_limit_deg=math.inf)
        sim.step_hooks.append(watch)
        _, touched = throw_physically(sim, thrown)
        watch.on = True
        sim.run_for(RECOVER_S)
        why = recovery_outcome(sim.truth, touched or watch.crashed)
        return watch.outcome(sim, "" if why == "recovered" else why, math.inf)


def distance_to_route_m(point_ne_m: np.ndarray, route_ne_m: np.ndarray) -> float:
    """Horizontal distance from ``point_ne_m`` to the closed polygon through ``route_ne_m`` (N×2, metres)."""
    a, b = route_ne_m, np.roll(route_ne_m, -1, axis=0)
    ab = b - a
    along = np.clip(np.einsum("ij,ij->i", point_ne_m - a, ab) / np.einsum("ij,ij->i", ab, ab), 0.0, 1.0)
    return float(np.min(np.linalg.norm(a + along[:, None] * ab - point_ne_m, axis=1)))


def circuit_route_ne_m(heading_deg: float) -> np.ndarray:
    """The demo circuit's ground track from home (the runway start), north and east metres."""
    from sitl.demo import CIRCUIT_CORNERS_M
    h = math.radians(heading_deg)
    along_right = np.array([(0.0, 0.0), *CIRCUIT_CORNERS_M])
    return along_right @ np.array([[math.cos(h), math.sin(h)], [-math.sin(h), math.cos(h)]])


def plane_circuit(seed: int) -> Outcome:
    from sitl.demo import circuit_mission
    from flightstack.navigation.mission import MissionType
    with _sim(seed, _wind(np.random.default_rng(seed), 4.0, 1.2), vehicle="plane") as sim:
        ap = sim.autopilot
        if not sim.wait_until(lambda: ap.estimator.converged and not ap.prearm_failures(), timeout_s=30.0):
            return _not_ready(sim)
        ap.missions.replace(MissionType.MISSION, circuit_mission(sim.config.home, sim.config.heading_deg))
        if not (sim.arm().ok and ap.mission_start().ok):
            return _not_ready(sim)
        route = circuit_route_ne_m(sim.config.heading_deg)
        watch = Watch(lambda s: distance_to_route_m(s.truth.pos_ned_m[:2], route), ground_is_crash=False)
        sim.step_hooks.append(watch)
        t_end_s = sim.time_s + PLANE_TIMEOUT_S
        while sim.time_s < t_end_s and ap.armed:
            watch.on = not ap.landed
            sim.step()
        return watch.outcome(sim, TIMEOUT if ap.armed else "", PLANE_ROUTE_M, PLANE_ESTIMATOR_LIMIT_M)


SCENARIOS: dict[str, Callable[[int], Outcome]] = {
    "hover-wind": hover_wind, "square-mission": square_mission, "throw": throw, "plane-circuit": plane_circuit}


def resolve(name: str) -> Callable[[int], Outcome | dict]:
    """A built-in scenario by name, or ``FILE.py:FUNCTION`` / ``MODULE:FUNCTION``; ``ValueError`` if none."""
    if name in SCENARIOS:
        return SCENARIOS[name]
    source, sep, function = name.rpartition(":")
    if not sep or not source or not function:
        raise ValueError(f"unknown scenario {name!r}: one of {', '.join(SCENARIOS)}, or FILE.py:FUNCTION")
    if source.endswith(".py"):
        path = Path(source)
        spec = importlib.util.spec_from_file_location(f"sweep_scenario_{path.stem}", path)
        if spec is None or not path.is_file():
            raise ValueError(f"scenario file {source} not found")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    else:
        module = importlib.import_module(source)
    fn = getattr(module, function, None)
    if not callable(fn):
        raise ValueError(f"{source} has no function {function!r}")
    return fn
