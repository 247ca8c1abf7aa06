"""Rally points: where RTL goes instead of home (MAV_MISSION_TYPE_RALLY, MAV_CMD_NAV_RALLY_POINT items).

As ArduPilot's ``calc_best_rally_or_home_location``: the nearest rally point wins, unless home is nearer and
RALLY_INCL_HOME is set, or the nearest rally point lies beyond RALLY_LIMIT_KM (when not 0) and home is nearer.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from flightstack.frames import geodetic_to_ned
from flightstack.navigation.mission import RELATIVE_FRAMES, MissionItem


def rally_points_ned_m(items: Sequence[MissionItem], origin: tuple[float, float, float],
                       home_ned_m: np.ndarray) -> np.ndarray:
    """(n, 3) NED positions of the rally items; altitudes above home in the relative frames, AMSL otherwise."""
    points = []
    for item in items:
        p = np.asarray(geodetic_to_ned(item.lat_deg, item.lon_deg, item.z, origin), float)
        if item.frame in RELATIVE_FRAMES:
            p[2] = home_ned_m[2] - item.z
        points.append(p)
    return np.array(points).reshape(-1, 3)


def best_return_point(here_ned_m: np.ndarray, home_ned_m: np.ndarray, rally_ned_m: np.ndarray,
                      limit_km: float, include_home: bool) -> np.ndarray:
    """The point RTL flies to: home or one row of ``rally_ned_m`` (distances are horizontal)."""
    if len(rally_ned_m) == 0:
        return home_ned_m
    dist = np.linalg.norm(rally_ned_m[:, :2] - here_ned_m[:2], axis=1)
    best = int(np.argmin(dist))
    home_dist = float(np.linalg.norm(home_ned_m[:2] - here_ned_m[:2]))
    beyond_limit = limit_km > 0 and dist[best] > limit_km * 1000.0
    if home_dist < dist[best] and (include_home or beyond_limit):
        return home_ned_m
    return rally_ned_m[best]
