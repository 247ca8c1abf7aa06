"""COMMAND_LONG / COMMAND_INT: each supported MAV_CMD mapped onto the autopilot, answered with its result.

Semantics follow ArduCopter where MAVLink leaves room: NAV_TAKEOFF's param7 is the altitude above home
(copter, GUIDED); DO_SET_MODE needs MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and takes the ArduCopter mode number
in param2; DO_REPOSITION flies to a global position in GUIDED (its MAV_DO_REPOSITION_FLAGS_CHANGE_MODE bit
switches to GUIDED first; its yaw, param4, is ignored as ArduCopter does — clients disagree on its unit);
DO_SET_HOME param1 = 1 uses the current position; INJECT_FAILURE (PX4's: unit, type, instance) goes to the
autopilot's failure injector, a simulator's. COMMAND_LONG location parameters are degrees and metres
AMSL; COMMAND_INT ones are degrees × 1e7 in the message's frame. Anything else is UNSUPPORTED.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import ardupilotmega as m

from flightstack.command_result import ACCEPTED, CommandResult, Result, denied, rejected
from flightstack.frames import geodetic_to_ned, wrap_pi
from flightstack.copter.navigation.task import heading_rad

if TYPE_CHECKING:
    from flightstack.mavlink.endpoint import MavlinkEndpoint
    from flightstack.mavlink.link import Link

FORCE_MAGIC = 21196                 # COMPONENT_ARM_DISARM param2: arm/disarm regardless of checks
INT32_MAX = 2**31 - 1
AMSL_FRAMES = frozenset({m.MAV_FRAME_GLOBAL, m.MAV_FRAME_GLOBAL_INT})
RELATIVE_FRAMES = frozenset({m.MAV_FRAME_GLOBAL_RELATIVE_ALT, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
TERRAIN_FRAMES = frozenset({m.MAV_FRAME_GLOBAL_TERRAIN_ALT, m.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT})
UNSUPPORTED = CommandResult(Result.UNSUPPORTED, "command not supported")


def command_name(command: int) -> str:
    entry = m.enums["MAV_CMD"].get(command)
    return entry.name.removeprefix("MAV_CMD_") if entry is not None else str(command)


@dataclass(frozen=True, slots=True)
class Command:
    """A COMMAND_LONG or COMMAND_INT, normalised. ``frame`` is None for COMMAND_LONG."""
    command: int
    p1: float
    p2: float
    p3: float
    p4: float
    x: float
    y: float
    z: float
    frame: int | None = None

    @staticmethod
    def from_msg(msg) -> "Command":
        if msg.get_type() == "COMMAND_INT":
            return Command(msg.command, msg.param1, msg.param2, msg.param3, msg.param4,
                           float(msg.x), float(msg.y), msg.z, msg.frame)
        return Command(msg.command, msg.param1, msg.param2, msg.param3, msg.param4,
                       msg.param5, msg.param6, msg.param7)

    def location(self) -> tuple[float, float, float, bool] | CommandResult:
        """(lat_deg, lon_deg, alt_m, alt_is_relative); NaN (or INT32_MAX) marks a coordinate "unchanged"."""
        if self.frame is None:
            return self.x, self.y, self.z, False
        if self.frame in TERRAIN_FRAMES:
            return denied("terrain-relative altitude is not supported")
        if self.frame not in AMSL_FRAMES | RELATIVE_FRAMES:
            return denied(f"frame {self.frame} is not a global frame")
        lat = math.nan if self.x == INT32_MAX else self.x * 1e-7
        lon = math.nan if self.y == INT32_MAX else self.y * 1e-7
        return lat, lon, self.z, self.frame in RELATIVE_FRAMES


class CommandService:
    """Executes commands against the autopilot; needs the endpoint for replies, streams and the mission."""

    def __init__(self, endpoint: "MavlinkEndpoint"):
        self.ep = endpoint
        self.ap = endpoint.autopilot
        self._handlers: dict[int, Callable[[Command, "Link"], CommandResult]] = {
            m.MAV_CMD_COMPONENT_ARM_DISARM: self._arm_disarm,
            m.MAV_CMD_NAV_TAKEOFF: self._takeoff,
            m.MAV_CMD_NAV_LAND: lambda c, link: self.ap.land(),
            m.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda c, link: self.ap.rtl(),
            m.MAV_CMD_DO_SET_MODE: lambda c, link: self.set_mode(c.p1, c.p2),
            m.MAV_CMD_MISSION_START: self._mission_start,
            m.MAV_CMD_DO_SET_MISSION_CURRENT: self._mission_set_current,
            m.MAV_CMD_DO_REPOSITION: self._reposition,
            m.MAV_CMD_DO_CHANGE_SPEED: self._change_speed,
            m.MAV_CMD_CONDITION_YAW: self._condition_yaw,
            m.MAV_CMD_DO_SET_HOME: self._set_home,
            m.MAV_CMD_DO_FLIGHTTERMINATION: self._terminate,
            m.MAV_CMD_INJECT_FAILURE: self._inject_failure,
            m.MAV_CMD_SET_MESSAGE_INTERVAL: self._set_message_interval,
            m.MAV_CMD_GET_MESSAGE_INTERVAL: self._get_message_interval,
            m.MAV_CMD_REQUEST_MESSAGE: self._request_message,
            m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._request_capabilities,
        }

    def execute(self, cmd: Command, link: "Link") -> CommandResult:
        handler = self._handlers.get(cmd.command)
        if handler is None:
            return UNSUPPORTED
        if not all(math.isfinite(v) or math.isnan(v) for v in (cmd.p1, cmd.p2, cmd.p3, cmd.p4, cmd.x, cmd.y, cmd.z)):
            return denied("parameters must be finite")
        return handler(cmd, link)

    # ------------------------------------------------------------------ vehicle commands
    def set_mode(self, base_mode: float, custom_mode: float) -> CommandResult:
        """DO_SET_MODE and the SET_MODE message: ArduPilot custom mode numbers only."""
        if not math.isfinite(base_mode) or not int(base_mode) & m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return CommandResult(Result.UNSUPPORTED, "set modes by custom mode (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)")
        if not math.isfinite(custom_mode) or custom_mode != int(custom_mode):
            return denied("custom mode must be an integer")
        result = self.ap.set_mode(int(custom_mode))
        if result.ok:
            self.ep.offboard.reset()
        return result

    def _arm_disarm(self, c: Command, link: "Link") -> CommandResult:
        force = c.p2 == FORCE_MAGIC
        if c.p1 == 1:
            return self.ap.arm(force)
        if c.p1 == 0:
            return self.ap.disarm(force, reason="MAVLink command" if force else "")
        return denied("param1 must be 1 (arm) or 0 (disarm)")

    def _takeoff(self, c: Command, link: "Link") -> CommandResult:
        ap = self.ap
        alt_above_home = c.z
        if not math.isfinite(alt_above_home):
            return denied("takeoff altitude (param7) missing")
        target_down = ap.home_ned_m[2] - alt_above_home
        result = ap.takeoff(float(ap.state.pos_ned_m[2] - target_down))
        if result.ok:
            self.ep.offboard.reset()
            self.ep.telemetry.takeoff_down_m = float(target_down)
        return result

    def _mission_start(self, c: Command, link: "Link") -> CommandResult:
        mission = self.ep.mission
        if mission is None:
            return UNSUPPORTED
        first = int(c.p1) if math.isfinite(c.p1) else 0
        last = int(c.p2) if math.isfinite(c.p2) else 0
        return mission.start(first, last)

    def _mission_set_current(self, c: Command, link: "Link") -> CommandResult:
        mission = self.ep.mission
        if mission is None:
            return UNSUPPORTED
        if not math.isfinite(c.p1) or c.p1 < 0:
            return denied("mission sequence number must be ≥ 0")
        return mission.set_current(int(c.p1))

    def _location_and_origin(self, c: Command) -> tuple[float, float, float, bool, tuple] | CommandResult:
        """The command's global location and the estimator origin it converts against, or the refusal."""
        loc = c.location()
        if isinstance(loc, CommandResult):
            return loc
        origin = self.ap.estimator.origin
        if origin is None:
            return rejected("no position estimate yet")
        return (*loc, origin)

    def _reposition(self, c: Command, link: "Link") -> CommandResult:
        ap = self.ap
        loc = self._location_and_origin(c)
        if isinstance(loc, CommandResult):
            return loc
        lat, lon, alt, relative, origin = loc
        here = ap.state.pos_ned_m
        target = geodetic_to_ned(0.0 if math.isnan(lat) else lat, 0.0 if math.isnan(lon) else lon,
                                 0.0 if math.isnan(alt) else alt, origin)
        if math.isnan(lat) or math.isnan(lon):
            target[0], target[1] = here[0], here[1]
        if math.isnan(alt):
            target[2] = here[2]
        elif relative:
            target[2] = ap.home_ned_m[2] - alt
        if ap.mode != ap.mode_table.modes.GUIDED:
            if not math.isfinite(c.p2) or not int(c.p2) & m.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:
                return denied("requires GUIDED mode (or the change-mode flag)")
            result = ap.set_mode(ap.mode_table.modes.GUIDED)
            if not result.ok:
                return result
        speed = c.p1 if math.isfinite(c.p1) and c.p1 > 0 else None
        result = ap.goto(target, speed)
        if result.ok:
            self.ep.offboard.reset()
        return result

    def _change_speed(self, c: Command, link: "Link") -> CommandResult:
        if c.p1 not in (0, 1):
            return CommandResult(Result.UNSUPPORTED, "only air/ground speed (param1 0 or 1) can be changed")
        if c.p2 == -1 or math.isnan(c.p2):
            return ACCEPTED                          # "-1: no change"
        return self.ap.set_speed(c.p2)

    def _condition_yaw(self, c: Command, link: "Link") -> CommandResult:
        if not math.isfinite(c.p1):
            return denied("yaw angle must be finite")
        angle = math.radians(c.p1)
        if c.p4 == 1:
            yaw = heading_rad(self.ap.state) + (-angle if c.p3 == -1 else angle)
        else:
            yaw = angle
        return self.ap.set_yaw(wrap_pi(yaw))

    def _set_home(self, c: Command, link: "Link") -> CommandResult:
        ap = self.ap
        if c.p1 == 1:
            return ap.set_home(ap.state.pos_ned_m.copy())
        loc = self._location_and_origin(c)
        if isinstance(loc, CommandResult):
            return loc
        lat, lon, alt, relative, origin = loc
        if not all(math.isfinite(v) for v in (lat, lon, alt)) or relative:
            return denied("home needs latitude, longitude and an AMSL altitude")
        return ap.set_home(geodetic_to_ned(lat, lon, alt, origin))

    def _terminate(self, c: Command, link: "Link") -> CommandResult:
        return self.ap.terminate() if c.p1 > 0.5 else ACCEPTED

    def _inject_failure(self, c: Command, link: "Link") -> CommandResult:
        if not all(math.isfinite(v) and v == int(v) and v >= 0 for v in (c.p1, c.p2, c.p3)):
            return denied("failure unit, type and instance must be whole numbers ≥ 0")
        return self.ap.inject_failure(int(c.p1), int(c.p2), int(c.p3))

    # ------------------------------------------------------------------ telemetry commands
    def _set_message_interval(self, c: Command, link: "Link") -> CommandResult:
        if not math.isfinite(c.p1) or not math.isfinite(c.p2):
            return denied("message id and interval must be finite")
        if link.schedule.set_interval(int(c.p1), c.p2, self.ap.t_us):
            return ACCEPTED
        return CommandResult(Result.UNSUPPORTED, f"message {int(c.p1)} cannot be streamed")

    def _get_message_interval(self, c: Command, link: "Link") -> CommandResult:
        if not math.isfinite(c.p1):
            return denied("message id must be finite")
        msg_id = int(c.p1)
        self.ep.reply(link, m.MAVLink_message_interval_message(msg_id, link.schedule.interval_of(msg_id)))
        return ACCEPTED

    def _request_message(self, c: Command, link: "Link") -> CommandResult:
        if not math.isfinite(c.p1):
            return denied("message id must be finite")
        msg_id = int(c.p1)
        if msg_id == m.MAVLINK_MSG_ID_PARAM_VALUE:
            return CommandResult(Result.UNSUPPORTED, "use PARAM_REQUEST_READ")
        builder = self.ep.telemetry.builders.get(msg_id)
        if builder is None:
            return CommandResult(Result.UNSUPPORTED, f"message {msg_id} not available")
        msg = builder()
        if msg is None:
            return rejected(f"message {msg_id} has no data yet")
        self.ep.reply_after_ack(link, msg)
        return ACCEPTED

    def _request_capabilities(self, c: Command, link: "Link") -> CommandResult:
        if c.p1 != 1:
            return ACCEPTED
        self.ep.reply_after_ack(link, self.ep.telemetry.autopilot_version())
        return ACCEPTED

