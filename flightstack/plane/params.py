"""The fixed wing's parameter table: its control gains (named and scaled as ArduPlane's, declared by the
loops' gain sets), navigation, and the shared commander, estimator and MAVLink parameters with the
plane's battery (4S) figures."""

from __future__ import annotations

from dataclasses import fields, replace

from flightstack.commander.failsafe_params import FAILSAFE_PARAMS
from flightstack.estimation.ins_params import INS_PARAMS
from flightstack.mavlink.mavlink_params import MAVLINK_PARAMS
from flightstack.param_table import COMMANDER_PARAMS
from flightstack.params import ParamDef as P
from flightstack.plane.control.attitude import PlaneAttitudeGains
from flightstack.plane.control.gains import ParamGains
from flightstack.plane.control.l1 import L1Gains
from flightstack.plane.control.tecs import TecsGains
from flightstack.plane.policy_params import PLANE_NN_PARAMS

#: explicit ranges where "0 … 10 × default" does not fit (ArduPlane's units: centidegrees, percent)
_RANGES = {"LIM_PITCH_MIN": (-9000.0, 0.0), "LIM_PITCH_MAX": (0.0, 9000.0), "LIM_ROLL_CD": (0.0, 9000.0),
           "THR_MAX": (0.0, 100.0), "THR_MIN": (0.0, 100.0), "TRIM_THROTTLE": (0.0, 100.0),
           "TECS_SPDWEIGHT": (0.0, 2.0), "AIRSPEED_MIN": (5.0, 100.0), "AIRSPEED_MAX": (5.0, 100.0),
           "TRIM_ARSPD_CM": (500.0, 10000.0)}


#: defaults tuned for this airframe in the full SITL (a 90° corner of a 400 m square is captured within 3 m)
_TUNED = {"NAVL1_PERIOD": 10.0}


def gain_params(gains: type[ParamGains], doc: str) -> list[P]:
    """ParamDefs for a loop's gain set, defaults from the dataclass (or this airframe's tuning)."""
    defs = []
    for f in fields(gains):
        d = _TUNED.get(f.name, float(f.default))
        lo, hi = _RANGES.get(f.name, (0.0, max(10.0 * d, 1.0)) if d >= 0 else (min(10.0 * d, -1.0), 0.0))
        defs.append(P(f.name, d, lo, hi, "", doc))
    return defs


CONTROL_PARAMS = (gain_params(PlaneAttitudeGains, "attitude → surfaces (flightstack/plane/control/attitude.py)")
                  + gain_params(TecsGains, "TECS height and airspeed (flightstack/plane/control/tecs.py)")
                  + gain_params(L1Gains, "L1 lateral guidance (flightstack/plane/control/l1.py)")
                  + [P("STEER2SRV_P", 2.0, 0.0, 10.0, "1/rad", "ground steering: rudder per rad of heading error"),
                     P("STEER2SRV_D", 0.3, 0.0, 5.0, "s/rad", "ground steering: rudder per rad/s of yaw rate")])

NAVIGATION_PARAMS = [
    P("TRIM_ARSPD_CM", 1800.0, 500.0, 10000.0, "cm/s", "cruise airspeed (AUTO, RTL, LOITER, GUIDED, CRUISE)"),
    P("WP_RADIUS", 30.0, 1.0, 1000.0, "m", "waypoint reached within this distance (or past its finish line)"),
    P("WP_LOITER_RAD", 60.0, -1000.0, 1000.0, "m", "loiter radius (negative: anticlockwise)"),
    P("RTL_RADIUS", 0.0, -1000.0, 1000.0, "m", "RTL loiter radius (0: WP_LOITER_RAD)"),
    P("ALT_HOLD_RTL", 10000.0, -1.0, 100000.0, "cm", "RTL height above home (-1: the current height)"),
    P("TKOFF_ALT", 50.0, 5.0, 1000.0, "m", "TAKEOFF mode: height above the start"),
    P("TKOFF_ROTATE_SPD", 12.0, 5.0, 50.0, "m/s", "take-off: airspeed at which the climb-out starts"),
    P("TKOFF_THR_MAX", 100.0, 0.0, 100.0, "%", "take-off roll throttle"),
    P("TKOFF_THR_MINACC", 0.0, 0.0, 30.0, "m/s/s",
      "hand launch: forward acceleration that detects the throw, the motor off until then (0: runway take-off)"),
    P("TKOFF_THR_DELAY", 2.0, 0.0, 127.0, "ds", "hand launch: delay from the throw to the motor start"),
    P("TKOFF_THR_MINSPD", 0.0, 0.0, 30.0, "m/s", "hand launch: least ground speed for the motor start"),
    P("TKOFF_LVL_PITCH", 15.0, 0.0, 45.0, "deg", "hand launch: pitch held before the throw, least pitch of the climb-out"),
    P("TKOFF_LVL_ALT", 10.0, 0.0, 50.0, "m", "hand launch: wings held level below this height above the start"),
    P("LAND_FLARE_ALT", 2.0, 0.5, 20.0, "m", "landing: flare below this height above the landing point"),
    P("LAND_PITCH_CD", 300.0, -2000.0, 2000.0, "cdeg", "landing: flare pitch at the target sink rate"),
    P("TECS_LAND_SPDWGT", -1.0, -1.0, 2.0, "", "landing approach speed weight; -1: from TECS_SPDWEIGHT at the "
      "approach's start down to 0 (height only) at the flare"),
    P("TECS_LAND_ARSPD", 14.0, 5.0, 50.0, "m/s", "landing approach airspeed"),
    P("TECS_LAND_SINK", 0.4, 0.0, 3.0, "m/s", "landing: least sink rate demanded in the flare"),
    P("LAND_SINK_MAX", 0.6, 0.1, 3.0, "m/s", "landing: greatest sink rate demanded in the flare"),
    P("LAND_RWY_LEN", 500.0, 50.0, 5000.0, "m", "runway length from the take-off point along its heading"),
    P("LAND_RWY_WIDTH", 30.0, 5.0, 200.0, "m", "runway width: a landing point off the runway is moved onto it"),
    P("LAND_DET_TIME", 1.0, 0.1, 10.0, "s", "time the landed conditions must hold"),
    P("GUID_TIMEOUT", 3.0, 0.1, 60.0, "s", "GUIDED target stream timeout"),
]


def _commander_params() -> list[P]:
    plane = {"BATT_CAPACITY": 4000, "BATT_ARM_VOLT": 14.0, "BATT_LOW_VOLT": 13.6, "BATT_CRT_VOLT": 13.2}
    docs = {"BATT_FS_LOW_ACT": "low-battery action: 0 none, 1 or 2 RTL",
            "BATT_FS_CRT_ACT": "critical-battery action: 0 none, 1 or 2 RTL",
            "EKF_FS_ACT": "estimator-failure action: 0 none, 1 RTL (CIRCLE without a position)"}
    return [replace(d, default=plane.get(d.name, d.default), doc=docs.get(d.name, d.doc)) for d in COMMANDER_PARAMS]


def plane_params() -> list[P]:
    return (CONTROL_PARAMS + NAVIGATION_PARAMS + _commander_params() + INS_PARAMS + MAVLINK_PARAMS + PLANE_NN_PARAMS
            + FAILSAFE_PARAMS)
