"""Distance camera triggering (MAV_CMD_DO_SET_CAM_TRIGG_DIST): a photo each time the vehicle has covered
``distance_m`` over the ground since the last one, as ArduPilot's CAM_TRIGG_DIST and PX4's distance mode.

The trigger is a shutter event only (there is no camera): each shot is queued with its time and NED
position in :attr:`CameraTrigger.shots`, and the MAVLink edge reports it as CAMERA_TRIGGER.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class Shot:
    index: int                     # 1, 2, … since boot (CAMERA_TRIGGER.seq)
    t_us: int
    pos_ned_m: tuple[float, float, float]


class CameraTrigger:
    def __init__(self) -> None:
        self.distance_m = 0.0                  # 0: off
        self.count = 0
        self.shots: deque[Shot] = deque(maxlen=256)
        self._last_ne_m: np.ndarray | None = None

    def set_distance(self, distance_m: float, t_us: int, pos_ned_m: np.ndarray, shoot_now: bool) -> None:
        """DO_SET_CAM_TRIGG_DIST: param1 the distance (0 stops), param3 = 1 a photo at once."""
        self.distance_m = float(distance_m)
        self._last_ne_m = np.array(pos_ned_m[:2], float)
        if shoot_now:
            self._shoot(t_us, pos_ned_m)

    def update(self, t_us: int, pos_ned_m: np.ndarray) -> None:
        if self.distance_m <= 0 or self._last_ne_m is None:
            return
        if np.hypot(*(pos_ned_m[:2] - self._last_ne_m)) >= self.distance_m:
            self._last_ne_m = np.array(pos_ned_m[:2], float)
            self._shoot(t_us, pos_ned_m)

    def _shoot(self, t_us: int, pos_ned_m: np.ndarray) -> None:
        self.count += 1
        self.shots.append(Shot(self.count, int(t_us), tuple(float(v) for v in pos_ned_m[:3])))
