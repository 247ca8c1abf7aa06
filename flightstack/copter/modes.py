"""Multicopter flight modes, numbered as ArduCopter's custom modes so MAVLink clients recognise them."""

from __future__ import annotations

from enum import IntEnum

from flightstack.commander.mode_table import ModeTable


class CopterMode(IntEnum):
    STABILIZE = 0
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    LOITER = 5
    RTL = 6
    LAND = 9


ARMABLE_MODES = frozenset({CopterMode.STABILIZE, CopterMode.ALT_HOLD, CopterMode.GUIDED, CopterMode.LOITER})
POSITION_MODES = frozenset({CopterMode.AUTO, CopterMode.GUIDED, CopterMode.LOITER, CopterMode.RTL,
                            CopterMode.LAND})
MANUAL_THROTTLE_MODES = frozenset({CopterMode.STABILIZE})
_Z_CONTROL = frozenset({CopterMode.ALT_HOLD}) | POSITION_MODES

COPTER_MODES = ModeTable(
    modes=CopterMode, armable=ARMABLE_MODES, position=POSITION_MODES, manual_throttle=MANUAL_THROTTLE_MODES,
    guided_flag=frozenset({CopterMode.AUTO, CopterMode.GUIDED, CopterMode.LOITER, CopterMode.RTL}),
    z_control=_Z_CONTROL, xy_control=POSITION_MODES,
    pilot=frozenset({CopterMode.STABILIZE, CopterMode.ALT_HOLD, CopterMode.LOITER}))
