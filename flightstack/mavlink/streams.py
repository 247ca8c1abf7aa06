"""Telemetry stream rates: defaults, ArduPilot's REQUEST_DATA_STREAM groups, and the per-link schedule.

Streams are scheduled in *sim* time, as in ArduPilot SITL: at ``--speedup 10`` a 4 Hz stream arrives 40
times per wall second, and a tlog holds the same telemetry at the same sim times in every run. Due
times sit on a fixed grid of each stream's interval, so they do not drift with when the link appeared.
Each link has its own rates (SET_MESSAGE_INTERVAL and REQUEST_DATA_STREAM act on the link they arrive on).
"""

from __future__ import annotations

from pymavlink.dialects.v20 import ardupilotmega as m

#: default rate (Hz, sim time) of every streamed message
DEFAULT_RATES_HZ: dict[int, float] = {
    m.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    m.MAVLINK_MSG_ID_SYS_STATUS: 2.0,
    m.MAVLINK_MSG_ID_ATTITUDE: 10.0,
    m.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
    m.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 5.0,
    m.MAVLINK_MSG_ID_GPS_RAW_INT: 2.0,
    m.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    m.MAVLINK_MSG_ID_BATTERY_STATUS: 1.0,
    m.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    m.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1.0,
    m.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: 2.0,
    m.MAVLINK_MSG_ID_RAW_IMU: 2.0,
    m.MAVLINK_MSG_ID_SCALED_PRESSURE: 2.0,
    m.MAVLINK_MSG_ID_EKF_STATUS_REPORT: 1.0,
    m.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: 2.0,
    m.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 4.0,   # only while a position or velocity setpoint is flown
    m.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    m.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    m.MAVLINK_MSG_ID_SIM_STATE: 4.0,
    m.MAVLINK_MSG_ID_NAMED_VALUE_INT: 1.0,        # NN_ACTIVE, only while a policy is loaded
}

#: REQUEST_DATA_STREAM groups, as ArduPilot's GCS_MAVLINK stream lists assign them
STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    m.MAV_DATA_STREAM_RAW_SENSORS: (m.MAVLINK_MSG_ID_RAW_IMU, m.MAVLINK_MSG_ID_SCALED_PRESSURE),
    m.MAV_DATA_STREAM_EXTENDED_STATUS: (m.MAVLINK_MSG_ID_SYS_STATUS, m.MAVLINK_MSG_ID_MISSION_CURRENT,
                                        m.MAVLINK_MSG_ID_GPS_RAW_INT, m.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT,
                                        m.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
                                        m.MAVLINK_MSG_ID_EXTENDED_SYS_STATE),
    m.MAV_DATA_STREAM_RC_CHANNELS: (m.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,),
    m.MAV_DATA_STREAM_POSITION: (m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, m.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    m.MAV_DATA_STREAM_EXTRA1: (m.MAVLINK_MSG_ID_ATTITUDE, m.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
                               m.MAVLINK_MSG_ID_SIM_STATE),
    m.MAV_DATA_STREAM_EXTRA2: (m.MAVLINK_MSG_ID_VFR_HUD,),
    m.MAV_DATA_STREAM_EXTRA3: (m.MAVLINK_MSG_ID_SYSTEM_TIME, m.MAVLINK_MSG_ID_BATTERY_STATUS,
                               m.MAVLINK_MSG_ID_EKF_STATUS_REPORT, m.MAVLINK_MSG_ID_HOME_POSITION),
}
MIN_INTERVAL_US = 2_500          # one physics step: no stream can go faster than the loop
MAX_INTERVAL_US = 3_600_000_000


def interval_us(rate_hz: float) -> int:
    return 0 if rate_hz <= 0 else max(MIN_INTERVAL_US, round(1e6 / rate_hz))


def group_members(stream_id: int) -> tuple[int, ...]:
    """Messages of a REQUEST_DATA_STREAM group (MAV_DATA_STREAM_ALL: every group)."""
    if stream_id == m.MAV_DATA_STREAM_ALL:
        return tuple(mid for members in STREAM_GROUPS.values() for mid in members)
    return STREAM_GROUPS.get(stream_id, ())


class StreamSchedule:
    """Which messages one link receives and when. Interval 0 = off."""

    def __init__(self, defaults_us: dict[int, int], available: frozenset[int]):
        self._defaults = defaults_us
        self.available = available            # message ids a builder exists for
        self.interval_us: dict[int, int] = {k: v for k, v in defaults_us.items() if v > 0}
        self._next_us: dict[int, int] = {}
        self.next_due_us = 0

    def set_interval(self, msg_id: int, requested_us: float, now_us: int) -> bool:
        """MAVLink semantics: -1 off, 0 default, > 0 interval in µs. False if the message cannot stream."""
        if msg_id not in self.available:
            return False
        if requested_us == 0:
            value = self._defaults.get(msg_id, 0)
        elif requested_us < 0:
            value = 0
        else:
            value = int(min(max(requested_us, MIN_INTERVAL_US), MAX_INTERVAL_US))
        if value > 0:
            self.interval_us[msg_id] = value
            self._next_us[msg_id] = (now_us // value + 1) * value
        else:
            self.interval_us.pop(msg_id, None)
            self._next_us.pop(msg_id, None)
        self.next_due_us = min(self._next_us.values(), default=now_us)
        return True

    def interval_of(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL semantics: µs, -1 disabled, 0 not available."""
        if msg_id not in self.available:
            return 0
        return self.interval_us.get(msg_id, -1)

    def due(self, now_us: int) -> list[int]:
        """Ids due at ``now_us`` (each advanced to its next grid slot after now)."""
        out = []
        nxt = self._next_us
        for msg_id, every in self.interval_us.items():
            t = nxt.get(msg_id, 0)
            if t <= now_us:
                out.append(msg_id)
                nxt[msg_id] = (now_us // every + 1) * every
        self.next_due_us = min(nxt.values(), default=now_us + MAX_INTERVAL_US)
        return out
