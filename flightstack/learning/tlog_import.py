"""MAVLink telemetry logs (``.tlog``) as flight-log columns, for :mod:`flightstack.learning.dataset`.

The file is read with pymavlink (``mavutil.mavlink_connection``), keeping only the vehicle's own messages:
the system and component of the first HEARTBEAT that is not a ground station's. One row per attitude
message (ATTITUDE_QUATERNION, or ATTITUDE where a log has none); every other quantity is its latest
message at or before that row's tlog timestamp (zero-order hold), NaN before its first message:

=============================  ==============================================================================
ATTITUDE_QUATERNION            ``est_qx..est_qw`` (MAVLink's w, x, y, z → scalar-last; both FRD → NED)
ATTITUDE                       ``est_rate_{x,y,z}_radps``; the quaternion from roll/pitch/yaw if no ATTITUDE_QUATERNION
LOCAL_POSITION_NED             ``est_pos_{n,e,d}_m``, ``est_vel_{n,e,d}_mps``
HIGHRES_IMU, else SCALED_IMU,  ``imu_gyro_{x,y,z}_radps``, ``imu_accel_{x,y,z}_mps2``; SCALED/RAW_IMU in mrad/s
else RAW_IMU                   and milli-g (ArduPilot's RAW_IMU is scaled the same; so is ours)
SERVO_OUTPUT_RAW, else         ``motor_0..3`` = (PWM − 1000 µs) / 1000 µs; channel k is motor ``servo_order[k]``
ACTUATOR_OUTPUT_STATUS         (default: our endpoint's ArduCopter plus-frame order); a 0 (unused) channel → NaN
POSITION_TARGET_LOCAL_NED      ``sp_pos_*``, ``sp_vel_*`` in MAV_FRAME_LOCAL_NED; fields its type_mask ignores → NaN
HEARTBEAT                      ``mode`` = custom_mode (ArduCopter numbering on ArduPilot and on flightstack),
                               ``armed`` = base_mode's SAFETY_ARMED flag
=============================  ==============================================================================

``t_s`` is the attitude message's ``time_boot_ms`` (the vehicle's clock); rows whose time does not advance
are dropped. A file cut mid-record, or with frames that fail their checksum, gives every intact message and
is flagged ``truncated``; a file with no vehicle HEARTBEAT or no attitude message raises :class:`TlogError`.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pyarrow as pa
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as m

from flightstack.frames import GRAVITY_MPS2, quat_from_euler     # MAVLink's milli-g is of standard gravity
from flightstack.copter.copter import MOTOR_OF_CHANNEL
from flightstack.learning.resample import advancing, hold_latest, median_rate_hz
from flightstack.mavlink.messages import PWM_MAX_US, PWM_MIN_US

MOTOR_COUNT = 4
_POS_IGNORE = (m.POSITION_TARGET_TYPEMASK_X_IGNORE, m.POSITION_TARGET_TYPEMASK_Y_IGNORE,
               m.POSITION_TARGET_TYPEMASK_Z_IGNORE)
_VEL_IGNORE = (m.POSITION_TARGET_TYPEMASK_VX_IGNORE, m.POSITION_TARGET_TYPEMASK_VY_IGNORE,
               m.POSITION_TARGET_TYPEMASK_VZ_IGNORE)

QUAT = ["est_qx", "est_qy", "est_qz", "est_qw"]
RATE = [f"est_rate_{a}_radps" for a in "xyz"]
POS_VEL = [f"est_pos_{a}_m" for a in "ned"] + [f"est_vel_{a}_mps" for a in "ned"]
IMU = [f"imu_gyro_{a}_radps" for a in "xyz"] + [f"imu_accel_{a}_mps2" for a in "xyz"]
MOTORS = [f"motor_{i}" for i in range(MOTOR_COUNT)]
SETPOINT = [f"sp_pos_{a}_m" for a in "ned"] + [f"sp_vel_{a}_mps" for a in "ned"]
MODE = ["mode", "armed"]


class TlogError(ValueError):
    """A tlog with nothing to read; the message names the file."""


@dataclass(frozen=True, slots=True)
class TlogFlight:
    table: pa.Table              # float64 columns, t_s first
    rate_hz: float               # attitude message rate (median)
    truncated: bool              # cut mid-record or some frames failed their checksum
    system_id: int
    component_id: int


def _quaternion(msg) -> Sequence[float]:
    return msg.q2, msg.q3, msg.q4, msg.q1


def _euler_quaternion(msg) -> Sequence[float]:
    return tuple(quat_from_euler(msg.roll, msg.pitch, msg.yaw))


def _rates(msg) -> Sequence[float]:
    return msg.rollspeed, msg.pitchspeed, msg.yawspeed


def _local_position(msg) -> Sequence[float]:
    return msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz


def _highres_imu(msg) -> Sequence[float]:
    return msg.xgyro, msg.ygyro, msg.zgyro, msg.xacc, msg.yacc, msg.zacc


def _scaled_imu(msg) -> Sequence[float]:
    g, a = 1e-3, GRAVITY_MPS2 * 1e-3
    return msg.xgyro * g, msg.ygyro * g, msg.zgyro * g, msg.xacc * a, msg.yacc * a, msg.zacc * a


def _position_target(msg) -> Sequence[float]:
    if msg.coordinate_frame != m.MAV_FRAME_LOCAL_NED:
        return (math.nan,) * 6
    values = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz)
    return tuple(math.nan if msg.type_mask & bit else v for v, bit in zip(values, _POS_IGNORE + _VEL_IGNORE))


def _heartbeat(msg) -> Sequence[float]:
    return float(msg.custom_mode), float(bool(msg.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED))


def pwm_to_command(pwm_us: Sequence[float], servo_order: Sequence[int]) -> list[float]:
    """Motor commands 0..1 from output channels in PWM µs: channel k drives motor ``servo_order[k]``."""
    out = [math.nan] * MOTOR_COUNT
    for k, motor in enumerate(servo_order):
        pwm = pwm_us[k]
        if pwm > 0:
            out[motor] = min(1.0, max(0.0, (pwm - PWM_MIN_US) / (PWM_MAX_US - PWM_MIN_US)))
    return out


#: (column names, [(message type, converter), ...] in order of preference: the first type the log has wins)
Extractor = tuple[list[str], list[tuple[str, Callable]]]


def _extractors(servo_order: Sequence[int]) -> list[Extractor]:
    servo = (lambda msg: pwm_to_command([getattr(msg, f"servo{k + 1}_raw") for k in range(len(servo_order))],
                                        servo_order))
    actuator = lambda msg: pwm_to_command(msg.actuator, servo_order)       # noqa: E731
    return [
        (QUAT, [("ATTITUDE_QUATERNION", _quaternion), ("ATTITUDE", _euler_quaternion)]),
        (RATE, [("ATTITUDE", _rates), ("ATTITUDE_QUATERNION", _rates)]),
        (POS_VEL, [("LOCAL_POSITION_NED", _local_position)]),
        (IMU, [("HIGHRES_IMU", _highres_imu), ("SCALED_IMU", _scaled_imu), ("RAW_IMU", _scaled_imu)]),
        (MOTORS, [("SERVO_OUTPUT_RAW", servo), ("ACTUATOR_OUTPUT_STATUS", actuator)]),
        (SETPOINT, [("POSITION_TARGET_LOCAL_NED", _position_target)]),
        (MODE, [("HEARTBEAT", _heartbeat)]),
    ]


def _is_vehicle_heartbeat(msg) -> bool:
    return (msg.get_type() == "HEARTBEAT" and msg.type != m.MAV_TYPE_GCS
            and msg.autopilot != m.MAV_AUTOPILOT_INVALID)


def _read_messages(path: Path) -> tuple[dict[str, list], tuple[int, int] | None, bool]:
    """The vehicle's messages by type, each as (tlog timestamp s, message), its (system, component), and
    whether the file had bytes that are not intact frames."""
    conn = mavutil.mavlink_connection(str(path))
    by_type: dict[str, list] = {}
    vehicle: tuple[int, int] | None = None
    damaged, end = False, 0
    try:
        while True:
            msg = conn.recv_match()
            if msg is None:
                break
            if msg.get_type() == "BAD_DATA":
                damaged = True
                continue
            end = conn.f.tell()
            source = (msg.get_srcSystem(), msg.get_srcComponent())
            if vehicle is None and _is_vehicle_heartbeat(msg):
                vehicle = source
            by_type.setdefault(source, {}).setdefault(msg.get_type(), []).append((msg._timestamp, msg))
    finally:
        conn.close()
    damaged = damaged or end != path.stat().st_size
    return (by_type.get(vehicle, {}) if vehicle is not None else {}), vehicle, damaged


def read_tlog(path: str | os.PathLike, servo_order: Sequence[int] = MOTOR_OF_CHANNEL) -> TlogFlight:
    """The tlog's vehicle telemetry as float64 flight-log columns (see the module docstring)."""
    path = Path(path)
    try:
        messages, vehicle, damaged = _read_messages(path)
    except OSError as exc:
        raise TlogError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if vehicle is None:
        raise TlogError(f"{path}: no vehicle HEARTBEAT in it: not a MAVLink telemetry log, or a corrupt one")
    base_type = next((t for t in ("ATTITUDE_QUATERNION", "ATTITUDE") if messages.get(t)), None)
    if base_type is None:
        raise TlogError(f"{path}: no ATTITUDE_QUATERNION or ATTITUDE message from system {vehicle[0]}")
    base = messages[base_type]
    t_s = np.array([msg.time_boot_ms * 1e-3 for _, msg in base])
    keep = advancing(t_s)
    stamps = np.array([stamp for stamp, _ in base])[keep]
    columns = {"t_s": t_s[keep]}
    for names, sources in _extractors(servo_order):
        found = next(((t, convert) for t, convert in sources if messages.get(t)), None)
        if found is None:
            continue
        held = _zero_order_hold(messages[found[0]], found[1], stamps, len(names))
        columns.update(zip(names, held.T))
    table = pa.table({name: pa.array(values, pa.float64()) for name, values in columns.items()})
    return TlogFlight(table, median_rate_hz(columns["t_s"]), damaged, *vehicle)


def _zero_order_hold(timed: list, convert: Callable, at_s: np.ndarray, width: int) -> np.ndarray:
    """Each row of ``at_s``: the converted values of the latest message at or before it; NaN before the first."""
    stamps = np.array([stamp for stamp, _ in timed])
    values = np.array([convert(msg) for _, msg in timed], dtype=float).reshape(len(timed), width)
    return hold_latest(stamps, values, at_s)
