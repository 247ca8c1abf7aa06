"""Telemetry messages built from the autopilot's state: one builder per MAVLink message.

Values are what the autopilot knows — the estimate, the sensor samples it received, its modes and
health — except SIM_STATE, which carries the simulator's ground truth through the ``truth`` provider
(the SITL passes it in; the autopilot package never imports the simulator). Quaternions are converted
from scalar-last to MAVLink's (w, x, y, z) here, at the edge. Identity and mode flags follow ArduCopter
(:func:`base_mode`) so ground stations treat the vehicle as an ArduPilot copter.
"""

from __future__ import annotations

import math
from enum import IntEnum
import zlib
from collections.abc import Callable
from typing import Protocol

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as m

import flightstack
from flightstack.autopilot import Autopilot
from flightstack.commander.mode_table import ModeTable
from flightstack.commander.telemetry_view import OutputChannel
from flightstack.frames import GRAVITY_MPS2, ned_to_geodetic, quat_to_euler, quat_to_wxyz
from flightstack.estimation.nav_math import indicated_airspeed_mps
from flightstack.sensor_sample import AirspeedSample, BaroSample, GpsSample, MagSample, SensorSample

MAV_TYPES = {"quad": m.MAV_TYPE_QUADROTOR, "plane": m.MAV_TYPE_FIXED_WING}
SENSOR_BITS = {"imu": m.MAV_SYS_STATUS_SENSOR_3D_GYRO | m.MAV_SYS_STATUS_SENSOR_3D_ACCEL,
               "mag": m.MAV_SYS_STATUS_SENSOR_3D_MAG, "baro": m.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE,
               "gps": m.MAV_SYS_STATUS_SENSOR_GPS, "airspeed": m.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE,
               "battery": m.MAV_SYS_STATUS_SENSOR_BATTERY}
CONTROL_BITS = (m.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | m.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                | m.MAV_SYS_STATUS_SENSOR_YAW_POSITION)
PWM_MIN_US, PWM_MAX_US = 1000, 2000
UINT16_MAX = 65535
INT16_MAX = 32767
TAKEOFF_DONE_M = 0.5               # TAKEOFF landed-state ends this close to the takeoff altitude
STATUSTEXT_BYTES = 50
#: NAMED_VALUE_INT telling which controller flies while a policy is loaded: 0 PID (policy in shadow), 1 neural
NN_ACTIVE_NAME = b"NN_ACTIVE"
#: the component that heartbeats for the neural controller while a policy is loaded (MAV_COMP_ID_USER1)
NN_COMPONENT_ID = 25

#: POSITION_TARGET_LOCAL_NED type_mask bits of the position and velocity axes, and of what we never send
_TARGET_POS_IGNORE = (m.POSITION_TARGET_TYPEMASK_X_IGNORE, m.POSITION_TARGET_TYPEMASK_Y_IGNORE,
                      m.POSITION_TARGET_TYPEMASK_Z_IGNORE)
_TARGET_VEL_IGNORE = (m.POSITION_TARGET_TYPEMASK_VX_IGNORE, m.POSITION_TARGET_TYPEMASK_VY_IGNORE,
                      m.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
_TARGET_ALWAYS_IGNORED = (m.POSITION_TARGET_TYPEMASK_AX_IGNORE | m.POSITION_TARGET_TYPEMASK_AY_IGNORE
                          | m.POSITION_TARGET_TYPEMASK_AZ_IGNORE | m.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)


class TruthLike(Protocol):
    """What SIM_STATE reads from the simulator's ground truth (duck-typed ``sitl.vehicle.TruthState``)."""
    pos_ned_m: np.ndarray
    vel_ned_mps: np.ndarray
    quat: np.ndarray
    rate_frd_radps: np.ndarray
    specific_force_frd_mps2: np.ndarray


def _i16(x: float) -> int:
    return 0 if not math.isfinite(x) else int(max(-INT16_MAX, min(INT16_MAX, round(x))))


def _u16(x: float, unknown: int = UINT16_MAX) -> int:
    return unknown if not math.isfinite(x) else int(max(0, min(UINT16_MAX - 1, round(x))))


def _e7(deg: float) -> int:
    return int(round(deg * 1e7))


def _heading_cdeg(yaw_rad: float) -> int:
    return int(round(math.degrees(yaw_rad) % 360.0 * 100)) % 36000


def base_mode(modes: ModeTable, mode: IntEnum, armed: bool) -> int:
    """HEARTBEAT.base_mode exactly as ArduPilot reports it (GCS_MAVLINK_Copter / _Plane::base_mode):
    GUIDED_ENABLED in the vehicle's guided-flag modes, never AUTO_ENABLED."""
    flags = (m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | m.MAV_MODE_FLAG_STABILIZE_ENABLED
             | m.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED)
    if mode in modes.guided_flag:
        flags |= m.MAV_MODE_FLAG_GUIDED_ENABLED
    if armed:
        flags |= m.MAV_MODE_FLAG_SAFETY_ARMED
    return flags


def pwm_us(channel: OutputChannel, armed: bool) -> int:
    """SERVO_OUTPUT_RAW pulse width of an output: 1000–2000 µs, a surface centred at 1500; a motor at
    the minimum while disarmed."""
    if channel.bipolar:
        x = 0.5 + 0.5 * min(1.0, max(-1.0, channel.value))
    else:
        x = min(1.0, max(0.0, channel.value)) if armed else 0.0
    return int(round(PWM_MIN_US + (PWM_MAX_US - PWM_MIN_US) * x))


def statustext_chunks(severity: int, text: str, chunk_id: int) -> list[m.MAVLink_statustext_message]:
    """One STATUSTEXT, or for texts over 50 bytes a MAVLink 2 chunk sequence (``id`` ≠ 0, ``chunk_seq``
    0, 1, ...; the last chunk is shorter than 50 bytes so it carries the terminating NUL)."""
    raw = text.encode("utf-8", errors="replace")
    if len(raw) <= STATUSTEXT_BYTES:
        return [m.MAVLink_statustext_message(severity, raw, 0, 0)]
    chunks, start = [], 0
    while start <= len(raw):
        end = min(start + STATUSTEXT_BYTES, len(raw))
        while end < len(raw) and end > start and (raw[end] & 0xC0) == 0x80:
            end -= 1                               # never split a UTF-8 character
        chunks.append(raw[start:end])
        if end - start < STATUSTEXT_BYTES:
            break
        start = end
    return [m.MAVLink_statustext_message(severity, c, chunk_id, i) for i, c in enumerate(chunks)]


def capabilities(mission_service: object | None) -> int:
    """AUTOPILOT_VERSION.capabilities: only what this endpoint really implements."""
    caps = (m.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | m.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
            | m.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
            | m.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
            | m.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
            | m.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET | m.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION)
    if mission_service is not None:
        caps |= m.MAV_PROTOCOL_CAPABILITY_MISSION_INT
        for attr, bit in (("supports_mission_float", m.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT),
                          ("supports_fence", m.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE),
                          ("supports_rally", m.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY)):
            if getattr(mission_service, attr, False):
                caps |= bit
    return caps


def flight_sw_version() -> int:
    """``major.minor.patch`` packed as MAVLink wants it, release type FIRMWARE_VERSION_TYPE_OFFICIAL."""
    major, minor, patch = (int(p) for p in flightstack.__version__.split(".")[:3])
    return (major << 24) | (minor << 16) | (patch << 8) | m.FIRMWARE_VERSION_TYPE_OFFICIAL


class Telemetry:
    """Builds each telemetry message on demand from the latest autopilot state and sensor samples."""

    def __init__(self, autopilot: Autopilot, system_id: int, epoch_us: int,
                 truth: Callable[[], TruthLike] | None = None,
                 truth_origin: tuple[float, float, float] | None = None,
                 mission_service: object | None = None,
                 link_errors: Callable[[], tuple[int, int]] = lambda: (0, 0),
                 gcs_failsafe: Callable[[], bool] = lambda: False):
        self.ap = autopilot
        self.system_id = system_id
        self.epoch_us = epoch_us
        self.truth, self.truth_origin = truth, truth_origin
        self.mission = mission_service
        self._link_errors = link_errors
        self._gcs_failsafe = gcs_failsafe
        self.mav_type = MAV_TYPES.get(autopilot.vehicle_type, m.MAV_TYPE_GENERIC)
        self.sample: SensorSample | None = None
        self.gps: GpsSample | None = None
        self.baro: BaroSample | None = None
        self.mag: MagSample | None = None
        self.airspeed: AirspeedSample | None = None
        self.takeoff_down_m: float | None = None
        self.builders: dict[int, Callable[[], m.MAVLink_message | None]] = {
            m.MAVLINK_MSG_ID_HEARTBEAT: self.heartbeat,
            m.MAVLINK_MSG_ID_SYS_STATUS: self.sys_status,
            m.MAVLINK_MSG_ID_ATTITUDE: self.attitude,
            m.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self.attitude_quaternion,
            m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self.global_position_int,
            m.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self.local_position_ned,
            m.MAVLINK_MSG_ID_GPS_RAW_INT: self.gps_raw_int,
            m.MAVLINK_MSG_ID_VFR_HUD: self.vfr_hud,
            m.MAVLINK_MSG_ID_BATTERY_STATUS: self.battery_status,
            m.MAVLINK_MSG_ID_HOME_POSITION: self.home_position,
            m.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: self.gps_global_origin,
            m.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: self.extended_sys_state,
            m.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self.servo_output_raw,
            m.MAVLINK_MSG_ID_RAW_IMU: self.raw_imu,
            m.MAVLINK_MSG_ID_HIGHRES_IMU: self.highres_imu,
            m.MAVLINK_MSG_ID_SCALED_PRESSURE: self.scaled_pressure,
            m.MAVLINK_MSG_ID_EKF_STATUS_REPORT: self.ekf_status_report,
            m.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: self.nav_controller_output,
            m.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: self.position_target_local_ned,
            m.MAVLINK_MSG_ID_SYSTEM_TIME: self.system_time,
            m.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self.autopilot_version,
            m.MAVLINK_MSG_ID_NAMED_VALUE_INT: self.nn_active,
        }
        if mission_service is not None:
            self.builders[m.MAVLINK_MSG_ID_MISSION_CURRENT] = mission_service.mission_current_msg
        if truth is not None and truth_origin is not None:
            self.builders[m.MAVLINK_MSG_ID_SIM_STATE] = self.sim_state

    def observe(self, sample: SensorSample) -> None:
        """Keep the latest reading of every sensor (called once per control cycle)."""
        self.sample = sample
        if sample.gps is not None:
            self.gps = sample.gps
        if sample.baro is not None:
            self.baro = sample.baro
        if sample.mag is not None:
            self.mag = sample.mag
        if sample.airspeed is not None:
            self.airspeed = sample.airspeed

    # ------------------------------------------------------------------ helpers
    @property
    def t_us(self) -> int:
        return self.ap.t_us

    def _boot_ms(self) -> int:
        return (self.ap.t_us // 1000) & 0xFFFFFFFF

    def _geodetic(self, pos_ned_m: np.ndarray) -> tuple[float, float, float] | None:
        origin = self.ap.estimator.origin
        return None if origin is None else ned_to_geodetic(pos_ned_m, origin)

    def failsafe_active(self) -> bool:
        return self.ap.failsafe_active or self._gcs_failsafe()

    def landed_state(self) -> int:
        ap = self.ap
        if ap.landed:
            return m.MAV_LANDED_STATE_ON_GROUND
        if ap.landing:
            return m.MAV_LANDED_STATE_LANDING
        if self.takeoff_down_m is not None:
            if ap.mode == ap.mode_table.modes.GUIDED and ap.state.pos_ned_m[2] - self.takeoff_down_m > TAKEOFF_DONE_M:
                return m.MAV_LANDED_STATE_TAKEOFF
            self.takeoff_down_m = None
        return m.MAV_LANDED_STATE_IN_AIR

    # ------------------------------------------------------------------ builders
    def heartbeat(self) -> m.MAVLink_message:
        ap = self.ap
        if self.failsafe_active():
            status = m.MAV_STATE_CRITICAL
        elif ap.landed:
            status = m.MAV_STATE_STANDBY
        else:
            status = m.MAV_STATE_ACTIVE
        return m.MAVLink_heartbeat_message(self.mav_type, m.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                           base_mode(ap.mode_table, ap.mode, ap.armed), int(ap.mode), status, 3)

    def sys_status(self) -> m.MAVLink_message:
        ap, h = self.ap, self.ap.health
        present = enabled = health = 0
        for name, bits in SENSOR_BITS.items():
            if h.present(name):
                present |= bits
                enabled |= bits
                ok = h.healthy(name) and (name != "gps" or h.gps_fix_type >= 3)
                if ok:
                    health |= bits
        present |= m.MAV_SYS_STATUS_AHRS | CONTROL_BITS | m.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL \
            | m.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | m.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS \
            | m.MAV_SYS_STATUS_PREARM_CHECK
        enabled |= m.MAV_SYS_STATUS_AHRS | CONTROL_BITS
        health |= CONTROL_BITS | m.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL \
            | m.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | m.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        fence_present, fence_enabled, fence_healthy = ap.fence_status()    # as ArduPilot: healthy unless breached
        present |= m.MAV_SYS_STATUS_GEOFENCE if fence_present else 0
        enabled |= m.MAV_SYS_STATUS_GEOFENCE if fence_enabled else 0
        health |= m.MAV_SYS_STATUS_GEOFENCE if fence_healthy else 0
        if ap.estimator.healthy and ap.estimator.converged:
            health |= m.MAV_SYS_STATUS_AHRS
        if ap.mode in ap.mode_table.z_control:
            enabled |= m.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
        if ap.mode in ap.mode_table.xy_control:
            enabled |= m.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
        if ap.armed:
            enabled |= m.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        if ap.params["ARMING_CHECK"]:
            enabled |= m.MAV_SYS_STATUS_PREARM_CHECK
        if ap.armed or not ap.prearm_failures():        # MAVLink: "always healthy when armed"
            health |= m.MAV_SYS_STATUS_PREARM_CHECK
        volt = h.battery_voltage_v
        bad, total = self._link_errors()
        return m.MAVLink_sys_status_message(
            present, enabled, health, 0, _u16(volt * 1000.0), _i16(h.battery_current_a * 100.0)
            if h.present("battery") else -1, self._battery_remaining(), _u16(1e4 * bad / total if total else 0.0, 0),
            min(bad, UINT16_MAX), 0, 0, 0, 0, 0, 0, 0)

    def _battery_remaining(self) -> int:
        capacity = self.ap.params["BATT_CAPACITY"]
        if capacity <= 0 or not self.ap.health.present("battery"):
            return -1
        return int(max(0.0, min(100.0, 100.0 * (1.0 - self.ap.health.battery_consumed_mah / capacity))))

    def attitude(self) -> m.MAVLink_message:
        s = self.ap.state
        roll, pitch, yaw = quat_to_euler(s.quat)
        p, q, r = s.rate_frd_radps
        return m.MAVLink_attitude_message(self._boot_ms(), roll, pitch, yaw, p, q, r)

    def attitude_quaternion(self) -> m.MAVLink_message:
        s = self.ap.state
        w, x, y, z = quat_to_wxyz(s.quat)
        p, q, r = s.rate_frd_radps
        return m.MAVLink_attitude_quaternion_message(self._boot_ms(), w, x, y, z, p, q, r, [0.0, 0.0, 0.0, 0.0])

    def global_position_int(self) -> m.MAVLink_message | None:
        s, ap = self.ap.state, self.ap
        geo = self._geodetic(s.pos_ned_m)
        if geo is None:
            return None
        lat, lon, alt = geo
        v = s.vel_ned_mps
        return m.MAVLink_global_position_int_message(
            self._boot_ms(), _e7(lat), _e7(lon), int(round(alt * 1000)),
            int(round((ap.home_ned_m[2] - s.pos_ned_m[2]) * 1000)), _i16(v[0] * 100), _i16(v[1] * 100),
            _i16(v[2] * 100), _heading_cdeg(quat_to_euler(s.quat)[2]))

    def local_position_ned(self) -> m.MAVLink_message:
        s = self.ap.state
        x, y, z = s.pos_ned_m
        vx, vy, vz = s.vel_ned_mps
        return m.MAVLink_local_position_ned_message(self._boot_ms(), x, y, z, vx, vy, vz)

    def position_target_local_ned(self) -> m.MAVLink_message | None:
        """The position controller's setpoint (as PX4 streams it): position and velocity feed-forward in
        LOCAL_POSITION_NED's frame, axes without a setpoint masked; yaw from the attitude setpoint.
        None while no loop above the attitude loop runs."""
        target = self.ap.position_target()
        if target is None:
            return None
        pos, vel = target.pos_ned_m, target.vel_ned_mps
        mask = _TARGET_ALWAYS_IGNORED
        for value, bit in zip((*pos, *vel), (*_TARGET_POS_IGNORE, *_TARGET_VEL_IGNORE)):
            if not math.isfinite(value):
                mask |= bit
        if target.yaw_rad is not None:
            yaw = target.yaw_rad
        else:
            yaw, mask = 0.0, mask | m.POSITION_TARGET_TYPEMASK_YAW_IGNORE
        x, y, z, vx, vy, vz = (float(v) if math.isfinite(v) else 0.0 for v in (*pos, *vel))
        return m.MAVLink_position_target_local_ned_message(self._boot_ms(), m.MAV_FRAME_LOCAL_NED, mask, x, y, z,
                                                           vx, vy, vz, 0.0, 0.0, 0.0, yaw, 0.0)

    def gps_raw_int(self) -> m.MAVLink_message:
        g = self.gps
        if g is None:
            return m.MAVLink_gps_raw_int_message(self.t_us, m.GPS_FIX_TYPE_NO_GPS, 0, 0, 0, UINT16_MAX, UINT16_MAX,
                                                 0, UINT16_MAX, 255, 0, 0, 0, 0, 0, 0)
        vn, ve = float(g.vel_ned_mps[0]), float(g.vel_ned_mps[1])
        speed = math.hypot(vn, ve)
        cog = _heading_cdeg(math.atan2(ve, vn)) if speed > 0.2 else UINT16_MAX
        # eph/epv are DOPs, which the simulated receiver does not model: reported unknown; h_acc/v_acc are real
        return m.MAVLink_gps_raw_int_message(
            g.t_us, int(g.fix_type), _e7(g.lat_deg), _e7(g.lon_deg), int(round(g.alt_m * 1000)), UINT16_MAX,
            UINT16_MAX, _u16(speed * 100), cog, min(int(g.num_sats), 255), 0,
            int(max(0.0, g.eph_m) * 1000), int(max(0.0, g.epv_m) * 1000), 0, 0, 0)

    def vfr_hud(self) -> m.MAVLink_message:
        s, ap = self.ap.state, self.ap
        v = s.vel_ned_mps
        ground = math.hypot(v[0], v[1])
        geo = self._geodetic(s.pos_ned_m)
        alt = geo[2] if geo is not None else -float(s.pos_ned_m[2])
        throttle = ap.throttle * 100.0 if ap.armed else 0.0
        heading = int(math.degrees(quat_to_euler(s.quat)[2]) % 360.0)
        # the pitot's indicated airspeed (ArduPlane); without one (a copter) the ground speed, as ArduCopter
        air = indicated_airspeed_mps(self.airspeed.differential_pressure_pa) if self.airspeed is not None else ground
        return m.MAVLink_vfr_hud_message(air, ground, heading, _u16(throttle, 0), alt, -float(v[2]))

    def battery_status(self) -> m.MAVLink_message:
        h, p = self.ap.health, self.ap.params
        volt = h.battery_voltage_v
        present = h.present("battery")
        if not present or not math.isfinite(volt):
            charge = m.MAV_BATTERY_CHARGE_STATE_UNDEFINED
        elif volt < p["BATT_CRT_VOLT"]:
            charge = m.MAV_BATTERY_CHARGE_STATE_CRITICAL
        elif volt < p["BATT_LOW_VOLT"]:
            charge = m.MAV_BATTERY_CHARGE_STATE_LOW
        else:
            charge = m.MAV_BATTERY_CHARGE_STATE_OK
        # cell voltages are not measured: the first entry is the pack voltage, the rest "unused"
        voltages = [_u16(volt * 1000.0)] + [UINT16_MAX] * 9
        return m.MAVLink_battery_status_message(
            0, m.MAV_BATTERY_FUNCTION_ALL, m.MAV_BATTERY_TYPE_LIPO, INT16_MAX, voltages,
            _i16(h.battery_current_a * 100.0) if present else -1,
            int(h.battery_consumed_mah) if present else -1, -1, self._battery_remaining(), 0, charge,
            [0, 0, 0, 0], 0, 0)

    def home_position(self) -> m.MAVLink_message | None:
        home = self.ap.home_ned_m
        geo = self._geodetic(home)
        if geo is None:
            return None
        lat, lon, alt = geo
        return m.MAVLink_home_position_message(_e7(lat), _e7(lon), int(round(alt * 1000)), float(home[0]),
                                               float(home[1]), float(home[2]), [1.0, 0.0, 0.0, 0.0],
                                               0.0, 0.0, 0.0, self.t_us)

    def gps_global_origin(self) -> m.MAVLink_message | None:
        origin = self.ap.estimator.origin
        if origin is None:
            return None
        return m.MAVLink_gps_global_origin_message(_e7(origin[0]), _e7(origin[1]), int(round(origin[2] * 1000)),
                                                   self.t_us)

    def extended_sys_state(self) -> m.MAVLink_message:
        # a plain multicopter: ArduCopter and PX4 both say UNDEFINED (MAVSDK reads anything else as a VTOL)
        return m.MAVLink_extended_sys_state_message(m.MAV_VTOL_STATE_UNDEFINED, self.landed_state())

    def servo_output_raw(self) -> m.MAVLink_message:
        pwm = [pwm_us(channel, self.ap.armed) for channel in self.ap.output_channels()]
        return m.MAVLink_servo_output_raw_message(self.t_us & 0xFFFFFFFF, 0, *(pwm + [0] * 16)[:16])    # 16 channels

    def raw_imu(self) -> m.MAVLink_message | None:
        s = self.sample
        if s is None:
            return None
        a = s.imu.accel_mps2 * (1000.0 / GRAVITY_MPS2)
        g = s.imu.gyro_radps * 1000.0
        mag = self.mag.field_gauss * 1000.0 if self.mag is not None else (0.0, 0.0, 0.0)
        return m.MAVLink_raw_imu_message(s.t_us, _i16(a[0]), _i16(a[1]), _i16(a[2]), _i16(g[0]), _i16(g[1]),
                                         _i16(g[2]), _i16(mag[0]), _i16(mag[1]), _i16(mag[2]), 0,
                                         _i16(s.imu.temperature_c * 100.0))

    def highres_imu(self) -> m.MAVLink_message | None:
        s = self.sample
        if s is None:
            return None
        a, g = s.imu.accel_mps2, s.imu.gyro_radps
        mag = self.mag.field_gauss if self.mag is not None else (0.0, 0.0, 0.0)
        press = self.baro.pressure_pa / 100.0 if self.baro is not None else 0.0
        updated = 0b111111 | (0b111000000 if self.mag is not None else 0) | (0b1000000000 if self.baro else 0)
        return m.MAVLink_highres_imu_message(s.t_us, *(float(v) for v in a), *(float(v) for v in g),
                                             *(float(v) for v in mag), press, 0.0, 0.0,
                                             float(s.imu.temperature_c), updated, 0)

    def scaled_pressure(self) -> m.MAVLink_message | None:
        b = self.baro
        if b is None:
            return None
        airspeed = self.sample.airspeed if self.sample is not None else None
        diff_hpa = airspeed.differential_pressure_pa / 100.0 if airspeed is not None else 0.0
        return m.MAVLink_scaled_pressure_message(self._boot_ms(), b.pressure_pa / 100.0, diff_hpa,
                                                 _i16(b.temperature_c * 100.0), 0)

    def ekf_status_report(self) -> m.MAVLink_message:
        est = self.ap.estimator
        status = getattr(est, "status", None)
        if status is None:
            good = est.converged and est.position_valid
            flags = (m.EKF_ATTITUDE | m.EKF_VELOCITY_HORIZ | m.EKF_VELOCITY_VERT | m.EKF_POS_HORIZ_REL
                     | m.EKF_POS_HORIZ_ABS | m.EKF_POS_VERT_ABS | m.EKF_PRED_POS_HORIZ_REL
                     | m.EKF_PRED_POS_HORIZ_ABS) if good else m.EKF_UNINITIALIZED
            return m.MAVLink_ekf_status_report_message(flags, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        st = status()
        # ESTIMATOR_STATUS_FLAGS and EKF_STATUS_FLAGS agree on bits 0-9; GPS glitch moves from 1024 to 32768
        flags = st.flags & 0x3FF
        if st.flags & 1024:
            flags |= m.EKF_GPS_GLITCHING
        if not st.aligned:
            flags |= m.EKF_UNINITIALIZED
        return m.MAVLink_ekf_status_report_message(flags, st.velocity_variance, st.pos_horiz_variance,
                                                   st.pos_vert_variance, st.compass_variance,
                                                   st.terrain_alt_variance, st.airspeed_variance)

    def nav_controller_output(self) -> m.MAVLink_message:
        o = self.ap.nav_output()
        return m.MAVLink_nav_controller_output_message(
            math.degrees(o.nav_roll_rad), math.degrees(o.nav_pitch_rad), int(round(math.degrees(o.nav_bearing_rad))),
            int(round(math.degrees(o.target_bearing_rad))), _u16(o.wp_dist_m, 0), o.alt_error_m, o.aspd_error_mps,
            o.xtrack_error_m)

    def system_time(self) -> m.MAVLink_message:
        return m.MAVLink_system_time_message(self.epoch_us + self.t_us, self._boot_ms())

    def sim_state(self) -> m.MAVLink_message:
        t = self.truth()
        w, x, y, z = quat_to_wxyz(t.quat)
        roll, pitch, yaw = quat_to_euler(t.quat)
        lat, lon, alt = ned_to_geodetic(t.pos_ned_m, self.truth_origin)
        f, r, v = t.specific_force_frd_mps2, t.rate_frd_radps, t.vel_ned_mps
        return m.MAVLink_sim_state_message(w, x, y, z, roll, pitch, yaw, float(f[0]), float(f[1]), float(f[2]),
                                           float(r[0]), float(r[1]), float(r[2]), lat, lon, alt, 0.0, 0.0,
                                           float(v[0]), float(v[1]), float(v[2]), _e7(lat), _e7(lon))

    def controller_heartbeat(self) -> m.MAVLink_message | None:
        """HEARTBEAT of the neural controller, sent from :data:`NN_COMPONENT_ID` beside the autopilot's own
        (none without a loaded policy): type MAV_TYPE_ONBOARD_CONTROLLER, autopilot MAV_AUTOPILOT_INVALID
        (so pymavlink, MAVProxy and MAVSDK never take it for the vehicle), system_status MAV_STATE_ACTIVE
        while the policy flies and MAV_STATE_STANDBY while it runs in shadow, custom_mode 1 / 0 likewise.
        The autopilot's HEARTBEAT keeps reporting the flight mode, as ground stations decode it."""
        if self.ap.nn is None:
            return None
        flying = self.ap.controller == "neural"
        return m.MAVLink_heartbeat_message(m.MAV_TYPE_ONBOARD_CONTROLLER, m.MAV_AUTOPILOT_INVALID, 0, int(flying),
                                           m.MAV_STATE_ACTIVE if flying else m.MAV_STATE_STANDBY, 3)

    def nn_active(self) -> m.MAVLink_message | None:
        """NAMED_VALUE_INT ``NN_ACTIVE`` (none without a loaded policy): 1 while the policy flies."""
        if self.ap.nn is None:
            return None
        return m.MAVLink_named_value_int_message(self._boot_ms(), NN_ACTIVE_NAME, int(self.ap.controller == "neural"))

    def autopilot_version(self) -> m.MAVLink_message:
        custom = flightstack.__version__.encode()[:8].ljust(8, b"\0")
        uid = zlib.crc32(f"flightstack-sitl-{self.system_id}".encode())
        return m.MAVLink_autopilot_version_message(capabilities(self.mission), flight_sw_version(), 0, 0, 0,
                                                   list(custom), [0] * 8, [0] * 8, 0, 0, uid, [0] * 18)
