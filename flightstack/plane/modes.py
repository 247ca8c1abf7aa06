"""Fixed-wing flight modes, numbered as ArduPlane's custom modes so MAVLink clients name them."""

from __future__ import annotations

from enum import IntEnum

from flightstack.commander.mode_table import ModeTable


class PlaneMode(IntEnum):
    MANUAL = 0
    CIRCLE = 1
    STABILIZE = 2
    FBWA = 5
    FBWB = 6
    CRUISE = 7
    AUTO = 10
    RTL = 11
    LOITER = 12
    TAKEOFF = 13
    GUIDED = 15


#: modes that navigate, so need a position estimate
NAV_MODES = frozenset({PlaneMode.AUTO, PlaneMode.RTL, PlaneMode.LOITER, PlaneMode.TAKEOFF, PlaneMode.GUIDED})
#: modes in which the pilot's throttle stick is the throttle
MANUAL_THROTTLE_MODES = frozenset({PlaneMode.MANUAL, PlaneMode.STABILIZE, PlaneMode.FBWA})

PLANE_MODES = ModeTable(
    modes=PlaneMode, armable=frozenset(PlaneMode), position=NAV_MODES, manual_throttle=MANUAL_THROTTLE_MODES,
    # ArduPlane's base_mode: GUIDED_ENABLED while it navigates on its own
    guided_flag=NAV_MODES | {PlaneMode.CIRCLE},
    z_control=NAV_MODES | {PlaneMode.CIRCLE, PlaneMode.FBWB, PlaneMode.CRUISE},
    xy_control=NAV_MODES | {PlaneMode.CIRCLE},
    pilot=MANUAL_THROTTLE_MODES | {PlaneMode.FBWB, PlaneMode.CRUISE})
