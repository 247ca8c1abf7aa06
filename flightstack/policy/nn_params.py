"""Parameters of the neural-policy runtime: engagement, the modes it may fly in, the safety envelope."""

from __future__ import annotations

from flightstack.copter.modes import POSITION_MODES, CopterMode
from flightstack.params import ParamDef as P

#: NN_IN_MODES default: GUIDED and LOITER (bit n = ArduCopter mode number n)
DEFAULT_NN_MODES = (1 << CopterMode.GUIDED) | (1 << CopterMode.LOITER)


def modes_mask(modes) -> int:
    return sum(1 << int(mode) for mode in set(modes))


def flyable_modes_mask(first_slot: str) -> int:
    """NN_IN_MODES for a policy engaged from boot (``--controller neural``): every mode that feeds the
    span's first slot — the position modes (AUTO, GUIDED, LOITER, RTL, LAND) for a span from the position
    or velocity loop, every mode for one from the attitude or rate loop."""
    return modes_mask(POSITION_MODES if first_slot in ("position", "velocity") else CopterMode)

NN_PARAMS = [
    P("NN_ENABLE", 0, 0, 1, "",
      "controller: 0 PID, 1 the loaded neural policy (refused without a policy or outside its envelope; "
      "set back to 0 by the safety monitor; boots at 0 whatever the parameter file says)", integer=True),
    P("NN_MAX_ATT_ERR", 30.0, 1.0, 180.0, "deg", "safety monitor: largest attitude error a policy may fly"),
    P("NN_MAX_RATE", 360.0, 10.0, 2000.0, "deg/s", "safety monitor: largest body rate (norm) a policy may fly"),
    P("NN_MAX_POS_ERR", 5.0, 0.01, 1000.0, "m", "safety monitor: largest position error a policy may fly"),
    P("NN_IN_MODES", DEFAULT_NN_MODES, 0, (1 << 10) - 1, "",
      "bitmask of flight modes a policy may fly in, bit n = mode number n (STABILIZE 0, ALT_HOLD 2, AUTO 3, "
      "GUIDED 4, LOITER 5, RTL 6, LAND 9); default 48 = GUIDED + LOITER", integer=True),
    P("NN_POS_I", 0.5, 0.0, 5.0, "1/s",
      "position spans: gain of the setpoint trim, the integrator that takes out a policy's steady position "
      "error (flightstack.copter.control.position_trim); 0 off"),
    P("NN_POS_IMAX", 0.3, 0.0, 2.0, "m", "position spans: largest setpoint trim, per axis"),
    P("NN_TIME_BUDGET", 0.5, 0.01, 1.0, "",
      "safety monitor: inference wall time allowed, as a fraction of the policy's period"),
]
