"""A vehicle's flight modes as the commander and the MAVLink endpoint see them.

Each vehicle numbers its modes as its ArduPilot counterpart's custom modes (ArduCopter, ArduPlane), so that
ground stations name them. Every vehicle has GUIDED, AUTO and RTL; the sets below say which modes need a
position estimate, may be armed in, take manual throttle, or control altitude and horizontal position.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum


@dataclass(frozen=True)
class ModeTable:
    modes: type[IntEnum]
    armable: frozenset
    position: frozenset          # need a position estimate (refused, or EKF failsafe, without one)
    manual_throttle: frozenset   # the pilot's throttle stick drives the motor(s)
    guided_flag: frozenset       # HEARTBEAT's MAV_MODE_FLAG_GUIDED_ENABLED
    z_control: frozenset         # SYS_STATUS: altitude control enabled
    xy_control: frozenset        # SYS_STATUS: horizontal position control enabled
    pilot: frozenset = frozenset()   # flown by the sticks: the pilot-input loss failsafe (FS_THR_ENABLE) acts

    def __post_init__(self) -> None:
        for name in ("GUIDED", "AUTO", "RTL"):
            if name not in self.modes.__members__:
                raise ValueError(f"{self.modes.__name__} lacks {name}, which every vehicle has")

    def parse(self, mode: IntEnum | int | str) -> IntEnum:
        """The mode of a number or a name; ValueError for one this vehicle lacks."""
        if isinstance(mode, str):
            try:
                return self.modes[mode.upper()]
            except KeyError:
                raise ValueError(f"unknown mode {mode!r}") from None
        return self.modes(int(mode))
