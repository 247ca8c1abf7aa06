"""Parameters of the failsafes the commander adds to the battery and estimator ones: the geofence, rally
points, pilot-input (RC) loss and offboard-setpoint loss. Names and numbering follow ArduPilot's
(COM_OF_LOSS_T and COM_OBL_ACT: PX4's), units SI."""

from __future__ import annotations

from flightstack.params import ParamDef as P

FAILSAFE_PARAMS = [
    P("FENCE_ENABLE", 0, 0, 1, "", "geofence: 0 off, 1 on (checked while armed and flying, and before arming)",
      integer=True),
    P("FENCE_TYPE", 7, 0, 7, "", "fences enforced, a bitmask: 1 maximum altitude (FENCE_ALT_MAX), 2 circle "
      "around home (FENCE_RADIUS), 4 the uploaded inclusion/exclusion polygons and circles", integer=True),
    P("FENCE_ACTION", 1, 0, 5, "", "on a breach: 0 report only, 1 RTL (LAND without a position, or further than "
      "100 m outside), 2 LAND, 3 RTL, 4 LAND, 5 LAND (3-5 are ArduCopter's SmartRTL and brake choices, flown as "
      "their fall-backs); a plane flies RTL for any action but 0", integer=True),
    P("FENCE_ALT_MAX", 100.0, 10.0, 1000.0, "m", "maximum altitude above home"),
    P("FENCE_RADIUS", 300.0, 30.0, 10000.0, "m", "circle fence: maximum horizontal distance from home"),
    P("FENCE_MARGIN", 2.0, 1.0, 10.0, "m", "a breach clears this far back inside; RTL's altitude stays this far "
      "below FENCE_ALT_MAX"),
    P("RALLY_LIMIT_KM", 0.3, 0.0, 100.0, "km", "a rally point further than this is passed over for home when home "
      "is nearer (0: no limit)"),
    P("RALLY_INCL_HOME", 1, 0, 1, "", "RTL: 1 home competes with the rally points (the nearest wins), 0 the "
      "nearest rally point always", integer=True),
    P("FS_THR_ENABLE", 1, 0, 5, "", "pilot-input (MANUAL_CONTROL / RC override) loss in a stick-flown mode: "
      "0 report only, 1 RTL, 2 RTL, 3 LAND, 4 RTL, 5 LAND (LAND without a position)", integer=True),
    P("COM_OF_LOSS_T", 10.0, 0.0, 600.0, "s", "offboard setpoint loss: wall time the GUIDED hold (after "
      "GUID_TIMEOUT without a streamed setpoint) lasts before COM_OBL_ACT (0: hold for ever)"),
    P("COM_OBL_ACT", 2, 0, 2, "", "offboard setpoint loss action after COM_OF_LOSS_T: 0 LAND, 1 keep holding, "
      "2 RTL (PX4's numbering)", integer=True),
]

#: FS_THR_ENABLE → Autopilot._failsafe's action (0 report, 1 land, 2 RTL)
THR_ACTIONS = {0: 0, 1: 2, 2: 2, 3: 1, 4: 2, 5: 1}
#: COM_OBL_ACT → Autopilot._failsafe's action (None: keep holding)
OBL_ACTIONS = {0: 1, 1: None, 2: 2}
