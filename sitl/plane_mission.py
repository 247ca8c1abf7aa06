"""The fixed-wing scenario mission and its tracking figures (the plane scenario tests, bench/bench_plane.py).

The mission, relative to home (the runway start, heading north): take-off to 100 m; a 400 m square at
100 m (corners (500, −200), (500, 200), (100, 200), (100, −200) m north/east); two loiter turns of
80 m radius round (300, 0); DO_LAND_START; an approach point 400 m south at 30 m (a 4.3° glide slope); land at home.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightstack.frames import ned_to_geodetic
from flightstack.navigation.mission import Cmd, Frame, MissionItem

SQUARE_NE_M = ((500.0, -200.0), (500.0, 200.0), (100.0, 200.0), (100.0, -200.0))
SQUARE_HEIGHT_M = 100.0
CRUISE_MPS = 18.0
LOITER_NE_M, LOITER_RADIUS_M, LOITER_TURNS = (300.0, 0.0), 80.0, 2
LOITER_SEQ = 6
LAND_SEQ = 9
LEG_SEQS = (3, 4, 5)            # the square's three legs from corner to corner (the first is a capture)
LEG_FROM = 0.3                  # tracking is scored from this fraction of a leg on (after the capture)
LOITER_CAPTURE_M = 1.0          # the loiter is scored once the vehicle has come this close to its circle


def mission(home: tuple[float, float, float]) -> list[MissionItem]:
    rel = Frame.GLOBAL_RELATIVE_ALT_INT

    def at(seq: int, cmd: Cmd, ne: tuple[float, float], alt_m: float, **params: float) -> MissionItem:
        lat, lon, _ = ned_to_geodetic(np.array([ne[0], ne[1], 0.0]), home)
        return MissionItem(seq, rel, int(cmd), x=round(lat * 1e7), y=round(lon * 1e7), z=alt_m, **params)

    items = [at(0, Cmd.NAV_WAYPOINT, (0.0, 0.0), 0.0), MissionItem(1, rel, int(Cmd.NAV_TAKEOFF), z=SQUARE_HEIGHT_M)]
    items += [at(2 + i, Cmd.NAV_WAYPOINT, ne, SQUARE_HEIGHT_M) for i, ne in enumerate(SQUARE_NE_M)]
    items.append(at(LOITER_SEQ, Cmd.NAV_LOITER_TURNS, LOITER_NE_M, SQUARE_HEIGHT_M, param1=LOITER_TURNS,
                    param3=LOITER_RADIUS_M))
    items.append(MissionItem(7, rel, int(Cmd.DO_LAND_START)))
    items.append(at(8, Cmd.NAV_WAYPOINT, (-400.0, 0.0), 30.0))
    items.append(at(LAND_SEQ, Cmd.NAV_LAND, (0.0, 0.0), 0.0))
    return items


@dataclass
class Tracking:
    crosstrack_rms_m: float
    height_rms_m: float
    airspeed_err_max_mps: float
    airspeed_err_mean_mps: float
    airspeed_err_rms_mps: float
    loiter_radius_err_max_m: float
    touchdown_from_point_m: float
    touchdown_sink_mps: float


def tracking(t_s, seq, pos_ned_m, vel_ned_mps, airspeed_mps, on_ground) -> Tracking:
    """Scores of a flight recorded as arrays over time (truth; ``seq`` the mission item under way)."""
    cross, height, speed = [], [], []
    for s in LEG_SEQS:
        a, b = np.array(SQUARE_NE_M[s - 3]), np.array(SQUARE_NE_M[s - 2])
        u = (b - a) / np.linalg.norm(b - a)
        m = seq == s
        rel = pos_ned_m[m, :2] - a
        along = rel @ u
        keep = (along > LEG_FROM * np.linalg.norm(b - a))
        cross.append((rel[:, 0] * u[1] - rel[:, 1] * u[0])[keep])
        height.append(-pos_ned_m[m, 2][keep] - SQUARE_HEIGHT_M)
        speed.append(airspeed_mps[m][keep] - CRUISE_MPS)
    cross, height, speed = (np.concatenate(x) for x in (cross, height, speed))
    loiter = np.flatnonzero(seq == LOITER_SEQ)
    if loiter.size == 0 or cross.size == 0:
        raise AssertionError("the square or the loiter was never flown")
    radius = np.hypot(pos_ned_m[loiter, 0] - LOITER_NE_M[0], pos_ned_m[loiter, 1] - LOITER_NE_M[1])
    reached = np.flatnonzero(np.abs(radius - LOITER_RADIUS_M) < LOITER_CAPTURE_M)
    if reached.size == 0:
        raise AssertionError("the loiter circle was never reached")
    radius = radius[reached[0]:]                                 # from the capture on
    landing = np.flatnonzero((seq == LAND_SEQ) & on_ground)      # first contact of the landing (a bounce after)
    if landing.size == 0 or landing[0] == 0:
        raise AssertionError("no touchdown in the landing")
    td = landing[0]
    return Tracking(float(np.sqrt(np.mean(cross ** 2))), float(np.sqrt(np.mean(height ** 2))),
                    float(np.max(np.abs(speed))), float(np.mean(speed)), float(np.sqrt(np.mean(speed ** 2))),
                    float(np.max(np.abs(radius - LOITER_RADIUS_M))),
                    float(math.hypot(*pos_ned_m[td, :2])), float(vel_ned_mps[td - 1, 2]))


class MissionRecorder:
    """A step hook (``sim.step_hooks.append(recorder)``) that records the truth every ``every``-th physics
    step (40 Hz at 400 Hz) with the mission item under way; :meth:`tracking` scores the flight."""

    def __init__(self, every: int = 10) -> None:
        self.every = every
        self.rows: list[tuple] = []
        self._n = 0

    def __call__(self, sim) -> None:
        self._n += 1
        if self._n % self.every:
            return
        t = sim.truth
        self.rows.append((sim.time_s, sim.autopilot.auto.current_seq, *t.pos_ned_m, *t.vel_ned_mps,
                          float(np.linalg.norm(t.airspeed_frd_mps)), t.on_ground))

    def tracking(self) -> Tracking:
        r = np.array(self.rows, float)
        return tracking(r[:, 0], r[:, 1].astype(int), r[:, 2:5], r[:, 5:8], r[:, 8], r[:, 9] > 0.5)
