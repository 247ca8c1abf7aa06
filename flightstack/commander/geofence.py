"""The geofence, as ArduPilot's: FENCE_ENABLE, FENCE_TYPE bits (1 maximum altitude FENCE_ALT_MAX above home,
2 circle of FENCE_RADIUS around home, 4 the uploaded inclusion and exclusion polygons and circles), FENCE_MARGIN
and FENCE_ACTION.

The shapes come from the fence list of the mission protocol (MAV_MISSION_TYPE_FENCE): consecutive
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION / _EXCLUSION items form one polygon of param1 vertices;
MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION / _EXCLUSION are circles of param1 metres. The geometry is flat (NED
north-east, metres), which is exact to centimetres over the few kilometres a fence spans.

A breach is a position outside an inclusion shape or inside an exclusion shape; it clears once the vehicle
is back inside by FENCE_MARGIN, so a vehicle flying along the boundary does not toggle it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from flightstack.frames import geodetic_to_ned
from flightstack.navigation.mission import Cmd, MissionItem

TYPE_ALT_MAX, TYPE_CIRCLE, TYPE_POLYGON = 1, 2, 4
#: FENCE_ACTION (ArduCopter's numbering) → Autopilot._failsafe's action (0 report, 1 land, 2 RTL); the
#: SmartRTL choices fly RTL and the brake choice lands, as they fall back in ArduCopter
ACTIONS = {0: 0, 1: 2, 2: 1, 3: 2, 4: 1, 5: 1}
#: further than this outside the fence, RTL is given up for LAND (ArduCopter's AC_FENCE_GIVE_UP_DISTANCE)
GIVE_UP_DISTANCE_M = 100.0

_VERTICES = {Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION: True, Cmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION: False}
_CIRCLES = {Cmd.NAV_FENCE_CIRCLE_INCLUSION: True, Cmd.NAV_FENCE_CIRCLE_EXCLUSION: False}


@dataclass(frozen=True, slots=True)
class Polygon:
    vertices_ne_m: np.ndarray       # (n, 2)
    inclusion: bool


@dataclass(frozen=True, slots=True)
class Circle:
    centre_ne_m: np.ndarray         # (2,)
    radius_m: float
    inclusion: bool


@dataclass(frozen=True, slots=True)
class FenceShapes:
    polygons: tuple[Polygon, ...] = ()
    circles: tuple[Circle, ...] = ()
    problems: tuple[str, ...] = field(default=())      # what could not be read (an incomplete polygon)

    @property
    def empty(self) -> bool:
        return not self.polygons and not self.circles


# ---------------------------------------------------------------------------------------------- geometry
def inside_polygon(p_ne_m: np.ndarray, vertices_ne_m: np.ndarray) -> bool:
    """Even-odd rule: ``p`` strictly inside the closed polygon (any winding)."""
    a, b = vertices_ne_m, np.roll(vertices_ne_m, -1, axis=0)
    crosses = (a[:, 1] > p_ne_m[1]) != (b[:, 1] > p_ne_m[1])
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = a[:, 0] + (p_ne_m[1] - a[:, 1]) * (b[:, 0] - a[:, 0]) / (b[:, 1] - a[:, 1])
    return bool(np.count_nonzero(crosses & (p_ne_m[0] < x_at)) % 2)


def distance_to_polygon_edge_m(p_ne_m: np.ndarray, vertices_ne_m: np.ndarray) -> float:
    """Shortest distance from ``p`` to the polygon's boundary."""
    a, b = vertices_ne_m, np.roll(vertices_ne_m, -1, axis=0)
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", p_ne_m - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0, 1)
    return float(np.min(np.linalg.norm(a + t[:, None] * ab - p_ne_m, axis=1)))


def outside_by_m(p_ne_m: np.ndarray, shape: Polygon | Circle) -> float:
    """Signed distance to the shape's allowed side: positive = breaching by that much, negative = that far
    inside the allowed region."""
    if isinstance(shape, Circle):
        d = float(np.linalg.norm(p_ne_m - shape.centre_ne_m)) - shape.radius_m
    else:
        edge = distance_to_polygon_edge_m(p_ne_m, shape.vertices_ne_m)
        d = -edge if inside_polygon(p_ne_m, shape.vertices_ne_m) else edge
    return d if shape.inclusion else -d


def shapes_from_items(items: Sequence[MissionItem], origin: tuple[float, float, float]) -> FenceShapes:
    """The fence list's polygons and circles in NED metres about ``origin`` (lat, lon, alt AMSL)."""
    polygons, circles, problems = [], [], []
    i = 0
    while i < len(items):
        item = items[i]
        ne = geodetic_to_ned(item.lat_deg, item.lon_deg, origin[2], origin)[:2]
        if item.command in _CIRCLES:
            circles.append(Circle(np.asarray(ne, float), float(item.param1), _CIRCLES[item.command]))
            i += 1
        elif item.command in _VERTICES:
            count = int(item.param1)
            run = items[i:i + count]
            if len(run) < count or any(v.command != item.command or int(v.param1) != count for v in run):
                problems.append(f"polygon at item {i} has fewer than its {count} vertices")
                i += 1
                while i < len(items) and items[i].command == item.command:
                    i += 1
                continue
            vertices = np.array([geodetic_to_ned(v.lat_deg, v.lon_deg, origin[2], origin)[:2] for v in run])
            polygons.append(Polygon(vertices, _VERTICES[item.command]))
            i += count
        else:
            i += 1                                        # a return point: not a boundary
    return FenceShapes(tuple(polygons), tuple(circles), tuple(problems))


# ---------------------------------------------------------------------------------------------- breaches
def breaches(pos_ned_m: np.ndarray, home_ned_m: np.ndarray, fence_type: int, alt_max_m: float, radius_m: float,
             shapes: FenceShapes, horizontal: bool = True) -> dict[str, float]:
    """Each breached fence by name ("altitude", "circle", "polygon") → how far outside it, metres (≤ 0: inside
    by that much; only the enabled fences appear). ``horizontal`` False (no position estimate): altitude only."""
    out: dict[str, float] = {}
    if fence_type & TYPE_ALT_MAX:
        out["altitude"] = float(home_ned_m[2] - pos_ned_m[2]) - alt_max_m
    if horizontal and fence_type & TYPE_CIRCLE:
        out["circle"] = float(np.linalg.norm(pos_ned_m[:2] - home_ned_m[:2])) - radius_m
    if horizontal and fence_type & TYPE_POLYGON and not shapes.empty:
        p = np.asarray(pos_ned_m[:2], float)
        out["polygon"] = max(outside_by_m(p, s) for s in (*shapes.polygons, *shapes.circles))
    return out


# ---------------------------------------------------------------------------------------------- the monitor
class Geofence:
    """The fence state of one vehicle: its shapes (rebuilt when the fence list or the origin changes) and
    which fences are breached now."""

    def __init__(self) -> None:
        self.breached: dict[str, float] = {}      # fence name → how far outside it was found, metres
        self._key: tuple | None = None
        self._shapes = FenceShapes()

    def shapes(self, items: Sequence[MissionItem], version: int,
               origin: tuple[float, float, float] | None) -> FenceShapes:
        key = (version, origin)
        if key != self._key:
            self._key = key
            self._shapes = FenceShapes() if origin is None else shapes_from_items(items, origin)
        return self._shapes

    def update(self, distances: dict[str, float], margin_m: float) -> dict[str, float]:
        """Take this cycle's :func:`breaches`; return the fences newly breached (name → metres outside).
        A breach clears once the vehicle is FENCE_MARGIN back inside."""
        new = {k: d for k, d in distances.items() if d > 0 and k not in self.breached}
        self.breached = {k: d for k, d in distances.items()
                         if d > 0 or (k in self.breached and d > -margin_m)}
        return new

    def clear(self) -> None:
        self.breached = {}
