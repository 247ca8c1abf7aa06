"""The fixed wing's neural-policy parameters: the multicopter's engagement and safety-envelope parameters
(:mod:`flightstack.policy.nn_params`) with the plane's mode numbers and rates."""

from __future__ import annotations

from dataclasses import replace

from flightstack.params import ParamDef as P
from flightstack.plane.modes import PlaneMode
from flightstack.policy.nn_params import NN_PARAMS, modes_mask

#: NN_IN_MODES default: every mode that runs the attitude loop (all but MANUAL)
PLANE_NN_MODES = modes_mask(m for m in PlaneMode if m != PlaneMode.MANUAL)

_PLANE = {
    "NN_MAX_ATT_ERR": {"default": 20.0, "doc": "safety monitor: largest bank or pitch a policy may fly beyond "
                                               "LIM_ROLL_CD and LIM_PITCH_MIN … LIM_PITCH_MAX"},
    "NN_MAX_RATE": {"default": 300.0},        # the PID itself passes 200 deg/s in a full-deflection reversal
    "NN_IN_MODES": {"default": PLANE_NN_MODES, "max": (1 << 16) - 1,
                    "doc": "bitmask of flight modes a policy may fly in, bit n = ArduPlane mode number n "
                           "(FBWA 5, AUTO 10, RTL 11, LOITER 12, TAKEOFF 13, GUIDED 15); default every mode "
                           "but MANUAL"},
}

PLANE_NN_PARAMS: list[P] = [replace(d, **_PLANE.get(d.name, {})) for d in NN_PARAMS if d.name != "NN_MAX_POS_ERR"]
