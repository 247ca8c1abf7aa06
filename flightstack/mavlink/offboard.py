"""Offboard control in GUIDED, and joystick input.

SET_POSITION_TARGET_LOCAL_NED (frames LOCAL_NED, LOCAL_OFFSET_NED, BODY_NED, BODY_OFFSET_NED, as ArduCopter
reads them: the BODY frames rotate by heading and are offsets from the current position, BODY_OFFSET_NED
makes yaw relative), SET_POSITION_TARGET_GLOBAL_INT (GLOBAL_INT and GLOBAL: AMSL; GLOBAL_RELATIVE_ALT_INT:
above home; terrain frames refused) and SET_ATTITUDE_TARGET (quaternion + collective thrust 0…1 — the
MAVLink meaning, not ArduCopter's default climb-rate reading of the thrust field).

``type_mask``: a position target (x, y, z all given) → ``goto`` (velocity and acceleration feed-forward are
not used); else a velocity target → ``set_velocity_target``; yaw and yaw rate are taken when their ignore
bits are clear. Axes of one vector must be all given or all ignored; acceleration-only targets are refused.
A repeated identical position target is not re-planned (the vehicle would restart its leg each time).

Timeouts count in wall time: a velocity or attitude stream keeps the autopilot's (sim-time) GUIDED timeout
refreshed while its sender keeps sending in wall time, and after GUID_TIMEOUT wall seconds of silence
the vehicle holds position. MANUAL_CONTROL (x pitch forward, y roll right, z throttle 0…1000, r yaw; ±1000)
and RC_CHANNELS_OVERRIDE (channels 1-4 roll, pitch, throttle, yaw as ArduPilot's RCMAP default, 1000-2000 µs,
pitch stick low = forward; 0 releases a channel, UINT16_MAX leaves it unchanged) feed the pilot input,
which lapses after RC_OVERRIDE_TIME wall seconds: in a stick-flown mode that is the radio failsafe, whose
action is FS_THR_ENABLE's. A setpoint stream that stops holds the vehicle (GUID_TIMEOUT) and, if nothing
else arrives for COM_OF_LOSS_T more wall seconds, takes COM_OBL_ACT (RTL by default).
Invalid input (NaN, out of range) is ignored and reported.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as m

from flightstack.autopilot import Autopilot
from flightstack.commander.failsafe_params import OBL_ACTIONS, THR_ACTIONS
from flightstack.events import Severity
from flightstack.frames import geodetic_to_ned, wrap_pi
from flightstack.mavlink.commands import AMSL_FRAMES, RELATIVE_FRAMES, TERRAIN_FRAMES
from flightstack.copter.navigation.task import heading_rad
from flightstack.pilot_input import PilotInput

POS_IGNORE = 0b111
VEL_IGNORE = 0b111 << 3
ACC_IGNORE = 0b111 << 6
YAW_IGNORE = 1 << 10
YAW_RATE_IGNORE = 1 << 11
ATT_YAW_RATE_IGNORE = 1 << 2
ATT_THROTTLE_IGNORE = 1 << 6
ATT_ATTITUDE_IGNORE = 1 << 7
LOCAL_FRAMES = frozenset({m.MAV_FRAME_LOCAL_NED, m.MAV_FRAME_LOCAL_OFFSET_NED, m.MAV_FRAME_BODY_NED,
                          m.MAV_FRAME_BODY_OFFSET_NED})
BODY_FRAMES = frozenset({m.MAV_FRAME_BODY_NED, m.MAV_FRAME_BODY_OFFSET_NED})
SAME_TARGET_M = 0.01
REFRESH_FRACTION = 0.5            # refresh the sim-time GUIDED timeout after this fraction of it
STICK_MAX = 1000
INT16_MAX = 32767
UINT16_MAX = 65535
RC_MIN_US, RC_MAX_US = 800, 2200

PILOT_LOST, OFFBOARD_LOST = "pilot input lost", "offboard setpoints lost"

Warn = Callable[[str], None]


def _triplet(mask: int, ignore_bits: int) -> bool | None:
    """True: all three axes given; False: all ignored; None: a mix (invalid)."""
    bits = mask & ignore_bits
    return True if bits == 0 else False if bits == ignore_bits else None


def _rotate_heading(v: np.ndarray, yaw_rad: float) -> np.ndarray:
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])


def _stick(raw: int) -> float | None:
    """MANUAL_CONTROL axis −1000…1000 → −1…1; INT16_MAX = axis not used → None."""
    return None if raw == INT16_MAX else raw / STICK_MAX


class Offboard:
    def __init__(self, autopilot: Autopilot, warn: Warn):
        self.ap = autopilot
        self._warn = warn
        self._stream: tuple[Callable[[], object], float, int] | None = None   # (re-apply, wall_s, applied t_us)
        self._last_goto: tuple[np.ndarray, float | None] | None = None
        self._held_since_s: float | None = None   # wall time a lost stream's hold began
        self._pilot_wall_s: float | None = None
        self._rc = [None, None, None, None]       # roll, pitch, throttle, yaw in −1…1 / 0…1; None = released

    def reset(self) -> None:
        """Another GUIDED command took over: stop refreshing the streamed target."""
        self._stream = None
        self._last_goto = None
        self._held_since_s = None

    # ------------------------------------------------------------------ position / velocity targets
    def position_target_local(self, msg, wall_s: float) -> None:
        if msg.coordinate_frame not in LOCAL_FRAMES:
            self._warn(f"SET_POSITION_TARGET_LOCAL_NED: frame {msg.coordinate_frame} not supported")
            return
        heading = heading_rad(self.ap.state)
        frame = msg.coordinate_frame
        pos = np.array([msg.x, msg.y, msg.z], float)
        vel = np.array([msg.vx, msg.vy, msg.vz], float)
        if frame in BODY_FRAMES:
            pos, vel = _rotate_heading(pos, heading), _rotate_heading(vel, heading)
        if frame != m.MAV_FRAME_LOCAL_NED:
            pos = pos + self.ap.state.pos_ned_m
        yaw_offset = heading if frame == m.MAV_FRAME_BODY_OFFSET_NED else 0.0
        self._apply(msg.type_mask, pos, vel, msg.yaw, msg.yaw_rate, yaw_offset, wall_s, "SET_POSITION_TARGET_LOCAL_NED")

    def position_target_global(self, msg, wall_s: float) -> None:
        name = "SET_POSITION_TARGET_GLOBAL_INT"
        frame = msg.coordinate_frame
        if frame in TERRAIN_FRAMES:
            self._warn(f"{name}: terrain-relative altitude is not supported")
            return
        if frame not in AMSL_FRAMES | RELATIVE_FRAMES:
            self._warn(f"{name}: frame {frame} not supported")
            return
        origin = self.ap.estimator.origin
        if origin is None:
            self._warn(f"{name}: no position estimate yet")
            return
        pos = np.full(3, np.nan)
        if _triplet(msg.type_mask, POS_IGNORE):
            if not math.isfinite(msg.alt):
                self._warn(f"{name}: altitude not finite")
                return
            pos = geodetic_to_ned(msg.lat_int * 1e-7, msg.lon_int * 1e-7, msg.alt, origin)
            if frame in RELATIVE_FRAMES:
                pos[2] = self.ap.home_ned_m[2] - msg.alt
        vel = np.array([msg.vx, msg.vy, msg.vz], float)
        self._apply(msg.type_mask, pos, vel, msg.yaw, msg.yaw_rate, 0.0, wall_s, name)

    def _apply(self, mask: int, pos: np.ndarray, vel: np.ndarray, yaw: float, yaw_rate: float,
               yaw_offset: float, wall_s: float, name: str) -> None:
        use_pos, use_vel, use_acc = _triplet(mask, POS_IGNORE), _triplet(mask, VEL_IGNORE), _triplet(mask, ACC_IGNORE)
        if use_pos is None or use_vel is None or use_acc is None:
            self._warn(f"{name}: type_mask must give or ignore all three axes of a vector")
            return
        yaw_v = None if mask & YAW_IGNORE else yaw
        rate_v = 0.0 if mask & YAW_RATE_IGNORE else yaw_rate
        if yaw_v is not None:
            if not math.isfinite(yaw_v):
                self._warn(f"{name}: yaw not finite")
                return
            yaw_v = wrap_pi(yaw_v + yaw_offset)
        if not math.isfinite(rate_v):
            self._warn(f"{name}: yaw rate not finite")
            return
        ap = self.ap
        if use_pos:
            if not np.all(np.isfinite(pos)):
                self._warn(f"{name}: position not finite")
                return
            last = self._last_goto
            if (last is not None and ap.mode == ap.mode_table.modes.GUIDED and self._stream is None
                    and np.max(np.abs(last[0] - pos)) < SAME_TARGET_M and last[1] == yaw_v):
                return
            result = ap.goto(pos, None, yaw_v)
            if result.ok:
                self._stream = None
                self._held_since_s = None
                self.ap.clear_failsafe(OFFBOARD_LOST)
                self._last_goto = (pos.copy(), yaw_v)
        elif use_vel:
            if not np.all(np.isfinite(vel)):
                self._warn(f"{name}: velocity not finite")
                return
            vel = vel.copy()
            result = self._start_stream(lambda: ap.set_velocity_target(vel, yaw_v, rate_v), wall_s)
        elif use_acc:
            self._warn(f"{name}: acceleration targets are not supported")
            return
        elif yaw_v is not None:
            result = ap.set_yaw(yaw_v)
        else:
            self._warn(f"{name}: type_mask ignores everything")
            return
        if not result.ok:
            self._warn(f"{name}: {result.reason}")

    def attitude_target(self, msg, wall_s: float) -> None:
        name = "SET_ATTITUDE_TARGET"
        mask = msg.type_mask
        if mask & ATT_ATTITUDE_IGNORE or mask & ATT_THROTTLE_IGNORE:
            self._warn(f"{name}: needs both an attitude and a thrust")
            return
        w, x, y, z = msg.q
        quat = np.array([x, y, z, w], float)
        yaw_rate = 0.0 if mask & ATT_YAW_RATE_IGNORE else msg.body_yaw_rate
        if not (np.all(np.isfinite(quat)) and math.isfinite(msg.thrust) and math.isfinite(yaw_rate)):
            self._warn(f"{name}: values not finite")
            return
        thrust = float(msg.thrust)
        result = self._start_stream(lambda: self.ap.set_attitude_target(quat, thrust, yaw_rate), wall_s)
        if not result.ok:
            self._warn(f"{name}: {result.reason}")

    def _start_stream(self, apply: Callable[[], object], wall_s: float):
        result = apply()
        if result.ok:
            self._stream = (apply, wall_s, self.ap.t_us)
            self._last_goto = None
            self._held_since_s = None
            self.ap.clear_failsafe(OFFBOARD_LOST)
        return result

    # ------------------------------------------------------------------ joystick
    def manual_control(self, msg, wall_s: float) -> None:
        axes = [_stick(v) for v in (msg.y, msg.x, msg.r)]
        throttle = None if msg.z == INT16_MAX else msg.z / STICK_MAX
        if any(a is not None and abs(a) > 1.0 for a in axes) or (throttle is not None and not 0 <= throttle <= 1):
            self._warn("MANUAL_CONTROL: axis out of range (x, y, r ±1000, z 0…1000)")
            return
        roll, pitch, yaw = (0.0 if a is None else a for a in axes)
        self._set_pilot(PilotInput(self.ap.t_us, roll, pitch, yaw, 0.5 if throttle is None else throttle), wall_s)

    def rc_override(self, msg, wall_s: float) -> None:
        raw = (msg.chan1_raw, msg.chan2_raw, msg.chan3_raw, msg.chan4_raw)
        if any(v not in (0, UINT16_MAX) and not RC_MIN_US <= v <= RC_MAX_US for v in raw):
            self._warn("RC_CHANNELS_OVERRIDE: channel outside 800-2200 us")
            return
        for i, v in enumerate(raw):
            if v == 0:
                self._rc[i] = None
            elif v != UINT16_MAX:
                self._rc[i] = (v - 1000) / 1000 if i == 2 else (v - 1500) / 500
        if all(v is None for v in self._rc):
            self.ap.set_pilot_input(None)
            self._pilot_wall_s = None
            return
        roll, pitch, throttle, yaw = (min(1.0, max(-1.0, v)) if v is not None else None for v in self._rc)
        self._set_pilot(PilotInput(self.ap.t_us, roll or 0.0, -(pitch or 0.0), yaw or 0.0,
                                   0.5 if throttle is None else max(0.0, throttle)), wall_s)

    def _set_pilot(self, pilot: PilotInput, wall_s: float) -> None:
        self.ap.clear_failsafe(PILOT_LOST)
        self.ap.set_pilot_input(pilot)
        self._pilot_wall_s = wall_s

    # ------------------------------------------------------------------ timeouts (wall clock)
    def poll(self, wall_s: float) -> None:
        ap = self.ap
        if ap.mode != ap.mode_table.modes.GUIDED:
            self._last_goto = None
            self._held_since_s = None
        if self._stream is not None:
            apply, sent_s, applied_us = self._stream
            timeout_s = ap.params["GUID_TIMEOUT"]
            if ap.mode != ap.mode_table.modes.GUIDED:
                self._stream = None
            elif wall_s - sent_s > timeout_s:
                self._stream = None
                if not ap.landed:
                    ap.goto(ap.state.pos_ned_m.copy())          # setpoints stopped: hold here
                    self._held_since_s = wall_s
                    ap.events.emit(ap.t_us, Severity.WARNING, "Offboard setpoints lost: holding")
            elif ap.t_us - applied_us > REFRESH_FRACTION * timeout_s * 1e6:
                apply()
                self._stream = (apply, sent_s, ap.t_us)
        loss_s = ap.params["COM_OF_LOSS_T"]
        if self._held_since_s is not None and loss_s > 0 and wall_s - self._held_since_s > loss_s:
            self._held_since_s = None
            action = OBL_ACTIONS[int(ap.params["COM_OBL_ACT"])]
            if action is not None:
                ap.trigger_failsafe(OFFBOARD_LOST, action)
        if self._pilot_wall_s is not None and wall_s - self._pilot_wall_s > ap.params["RC_OVERRIDE_TIME"]:
            self._pilot_wall_s = None
            self._rc = [None, None, None, None]
            ap.set_pilot_input(None)
            ap.events.emit(ap.t_us, Severity.WARNING, "Pilot input (MAVLink) lost")
            if ap.mode in ap.mode_table.pilot:
                ap.trigger_failsafe(PILOT_LOST, THR_ACTIONS[int(ap.params["FS_THR_ENABLE"])])
