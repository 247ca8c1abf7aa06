"""The parameter table: every gain, limit, failsafe and sensor setting of the autopilot, declared once.

Names follow ArduPilot's where a counterpart exists, but units are SI (stated in ``unit``), not
ArduPilot's centi-units. MAVLink exposes this table in declaration order; the order is stable.
"""

from __future__ import annotations

from flightstack.commander.failsafe_params import FAILSAFE_PARAMS
from flightstack.estimation.ins_params import INS_PARAMS
from flightstack.mavlink.mavlink_params import MAVLINK_PARAMS
from flightstack.params import ParamDef as P
from flightstack.policy.nn_params import NN_PARAMS

CONTROL_PARAMS = [
    # body-rate loop: PID on rad/s error, output angular acceleration rad/s^2 (× inertia → torque)
    P("ATC_RAT_RLL_P", 28.0, 0.0, 200.0, "1/s", "roll rate P"),
    P("ATC_RAT_RLL_I", 20.0, 0.0, 500.0, "1/s^2", "roll rate I"),
    P("ATC_RAT_RLL_D", 0.25, 0.0, 5.0, "", "roll rate D"),
    P("ATC_RAT_RLL_IMAX", 20.0, 0.0, 200.0, "rad/s^2", "roll rate integrator limit"),
    P("ATC_RAT_PIT_P", 28.0, 0.0, 200.0, "1/s", "pitch rate P"),
    P("ATC_RAT_PIT_I", 20.0, 0.0, 500.0, "1/s^2", "pitch rate I"),
    P("ATC_RAT_PIT_D", 0.25, 0.0, 5.0, "", "pitch rate D"),
    P("ATC_RAT_PIT_IMAX", 20.0, 0.0, 200.0, "rad/s^2", "pitch rate integrator limit"),
    P("ATC_RAT_YAW_P", 12.0, 0.0, 200.0, "1/s", "yaw rate P"),
    P("ATC_RAT_YAW_I", 4.0, 0.0, 500.0, "1/s^2", "yaw rate I"),
    P("ATC_RAT_YAW_D", 0.0, 0.0, 5.0, "", "yaw rate D"),
    P("ATC_RAT_YAW_IMAX", 10.0, 0.0, 200.0, "rad/s^2", "yaw rate integrator limit"),
    P("ATC_RAT_D_HZ", 40.0, 1.0, 200.0, "Hz", "rate D-term low-pass cutoff"),
    P("ATC_ACC_RP_MAX", 150.0, 1.0, 1000.0, "rad/s^2", "roll/pitch angular acceleration limit"),
    P("ATC_ACC_Y_MAX", 30.0, 1.0, 1000.0, "rad/s^2", "yaw angular acceleration limit"),
    # attitude loop: quaternion error P, output body rate
    P("ATC_ANG_RLL_P", 11.0, 0.0, 50.0, "1/s", "roll angle P"),
    P("ATC_ANG_PIT_P", 11.0, 0.0, 50.0, "1/s", "pitch angle P"),
    P("ATC_ANG_YAW_P", 4.0, 0.0, 50.0, "1/s", "yaw angle P"),
    P("ATC_RATE_RP_MAX", 220.0, 10.0, 1080.0, "deg/s", "roll/pitch rate limit"),
    P("ATC_RATE_Y_MAX", 90.0, 5.0, 720.0, "deg/s", "yaw rate limit"),
    P("ANGLE_MAX", 35.0, 5.0, 80.0, "deg", "tilt limit in the position-controlled modes"),
    # position / velocity loops
    P("PSC_POSXY_P", 1.2, 0.0, 10.0, "1/s", "horizontal position P"),
    P("PSC_POSZ_P", 1.5, 0.0, 10.0, "1/s", "vertical position P"),
    P("PSC_VELXY_P", 3.5, 0.0, 20.0, "1/s", "horizontal velocity P"),
    P("PSC_VELXY_I", 1.0, 0.0, 20.0, "1/s^2", "horizontal velocity I"),
    P("PSC_VELXY_D", 0.1, 0.0, 5.0, "", "horizontal velocity D"),
    P("PSC_VELXY_IMAX", 3.0, 0.0, 10.0, "m/s^2", "horizontal velocity integrator limit"),
    P("PSC_VELZ_P", 5.0, 0.0, 20.0, "1/s", "vertical velocity P"),
    P("PSC_VELZ_I", 2.0, 0.0, 20.0, "1/s^2", "vertical velocity I"),
    P("PSC_VELZ_D", 0.0, 0.0, 5.0, "", "vertical velocity D"),
    P("PSC_VELZ_IMAX", 4.0, 0.0, 10.0, "m/s^2", "vertical velocity integrator limit"),
    P("PSC_ACCZ_MAX", 8.0, 1.0, 30.0, "m/s^2", "vertical acceleration limit"),
    P("PSC_VELXY_MAX", 10.0, 0.5, 30.0, "m/s", "horizontal speed limit of the position loop"),
    P("PILOT_SPEED_UP", 2.5, 0.1, 10.0, "m/s", "climb rate limit"),
    P("PILOT_SPEED_DN", 1.5, 0.1, 10.0, "m/s", "descent rate limit"),
    P("LOIT_SPEED", 5.0, 0.5, 20.0, "m/s", "LOITER full-stick horizontal speed"),
    # motors, frame and mixer
    P("MOT_THST_HOVER", 0.29, 0.05, 0.8, "", "initial hover thrust as a fraction of total maximum thrust"),
    P("MOT_HOVER_LEARN", 1, 0, 1, "", "learn the hover thrust in flight (0 off, 1 on)", integer=True),
    P("MOT_SPIN_ARM", 0.10, 0.0, 0.3, "", "rotor speed fraction while armed and idle"),
    P("MOT_SPIN_MIN", 0.15, 0.0, 0.5, "", "lowest rotor speed fraction in flight"),
    P("MOT_THST_MAX_N", 6.0, 0.1, 100.0, "N", "maximum thrust of one rotor"),
    P("MOT_YAW_K_M", 0.016, 0.0, 0.1, "m", "rotor reaction-torque / thrust ratio"),
    P("FRAME_ARM_M", 0.17, 0.02, 2.0, "m", "motor arm length (plus frame)"),
    P("FRAME_IXX", 0.0075, 1e-5, 1.0, "kg.m^2", "roll inertia"),
    P("FRAME_IYY", 0.0075, 1e-5, 1.0, "kg.m^2", "pitch inertia"),
    P("FRAME_IZZ", 0.0125, 1e-5, 1.0, "kg.m^2", "yaw inertia"),
]

NAVIGATION_PARAMS = [
    P("TKOFF_SPEED", 2.0, 0.1, 10.0, "m/s", "takeoff climb rate"),
    P("LAND_SPEED", 0.7, 0.1, 5.0, "m/s", "final descent rate"),
    P("LAND_SPEED_HIGH", 1.5, 0.1, 10.0, "m/s", "descent rate above LAND_ALT_LOW"),
    P("LAND_ALT_LOW", 5.0, 0.0, 50.0, "m", "height below which LAND slows to LAND_SPEED"),
    P("LAND_DET_TIME", 1.0, 0.1, 10.0, "s", "time the landed conditions must hold"),
    P("RTL_ALT", 15.0, 2.0, 300.0, "m", "return altitude above home (climbs to it if lower)"),
    P("RTL_SPEED", 5.0, 0.5, 20.0, "m/s", "return horizontal speed"),
    P("RTL_LOIT_TIME", 2.0, 0.0, 60.0, "s", "hover time above home before landing"),
    P("WPNAV_SPEED", 5.0, 0.5, 20.0, "m/s", "waypoint horizontal speed"),
    P("WPNAV_ACCEL", 2.5, 0.1, 10.0, "m/s^2", "waypoint and takeoff acceleration"),
    P("WPNAV_RADIUS", 1.0, 0.1, 50.0, "m", "default waypoint acceptance radius"),
    P("GUID_TIMEOUT", 3.0, 0.1, 60.0, "s", "GUIDED velocity/attitude target timeout (then hold)"),
]

#: off by default, as PX4's actuator failure check: an external push (a throw, a collision, a hand catch)
#: held for LOSS_HOLD_S reads like a dead rotor to the detector (flightstack/copter/control/motor_failure.py)
MOTOR_FAILURE_PARAMS = [
    P("FD_ACT_EN", 0, 0, 1, "", "motor failure detection: a rotor giving no thrust → LAND on the other two, "
      "yaw spinning (0 off, 1 on)", integer=True),
]

#: flightstack/copter/crash_check.py (on by default, as ArduCopter's)
CRASH_CHECK_PARAMS = [
    P("FS_CRASH_CHECK", 1, 0, 1, "", "crash check: disarm when the attitude is 30° from its setpoint for 2 s "
      "without accelerating (tipped over on something; 0 off, 1 disarm)", integer=True),
]

COMMANDER_PARAMS = [
    P("ARMING_CHECK", 1, 0, 1, "", "run pre-arm checks (0 skip, 1 all)", integer=True),
    P("DISARM_DELAY", 10.0, 0.0, 127.0, "s", "auto-disarm after this long landed and idle (0 off)"),
    P("BATT_CAPACITY", 2100, 0, 100000, "mAh", "battery capacity", integer=True),
    P("BATT_ARM_VOLT", 10.5, 0.0, 100.0, "V", "minimum voltage to arm"),
    P("BATT_LOW_VOLT", 10.2, 0.0, 100.0, "V", "low-battery failsafe voltage (0 off)"),
    P("BATT_CRT_VOLT", 9.9, 0.0, 100.0, "V", "critical-battery failsafe voltage (0 off)"),
    P("BATT_FS_LOW_ACT", 2, 0, 2, "", "low-battery action: 0 none, 1 LAND, 2 RTL", integer=True),
    P("BATT_FS_CRT_ACT", 1, 0, 2, "", "critical-battery action: 0 none, 1 LAND, 2 RTL", integer=True),
    P("EKF_FS_ACT", 1, 0, 1, "", "estimator-failure action: 0 none, 1 LAND", integer=True),
    P("SYS_FAILURE_EN", 0, 0, 1, "", "accept MAV_CMD_INJECT_FAILURE (0 refused, 1 on; needs a simulator)",
      integer=True),
]


def all_params() -> list[P]:
    """The whole table: control, navigation, commander, then each subsystem's own declarations."""
    return CONTROL_PARAMS + NAVIGATION_PARAMS + COMMANDER_PARAMS + INS_PARAMS + MAVLINK_PARAMS + NN_PARAMS \
        + FAILSAFE_PARAMS + MOTOR_FAILURE_PARAMS + CRASH_CHECK_PARAMS


PARAMS = all_params()
