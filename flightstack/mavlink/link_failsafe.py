"""The ground-station link-loss failsafe (FS_GCS_ENABLE, FS_GCS_TIMEOUT), on the wall clock.

A GCS heartbeat is any HEARTBEAT of type MAV_TYPE_GCS, from any system id (MAVProxy, QGC and MAVSDK all
send one; ArduPilot would only listen to SYSID_MYGCS, but MAVSDK's default id 245 is not ArduPilot's 255).
Once one has been seen, silence on every link for FS_GCS_TIMEOUT seconds *of wall time* is a link loss:
the GCS sends in wall time, so at ``--speedup 10`` a 1 Hz GCS must not look like a 0.1 Hz one. Scripts
that never send a GCS heartbeat never trigger it.

On a loss (reported once, as ArduCopter): while armed and flying, RTL or LAND by FS_GCS_ENABLE (an AUTO
mission continues with FS_GCS_ENABLE = 2); armed on the ground, disarm; disarmed, only the report. The
loss is latched until a heartbeat returns, so arming later does not fire it.
"""

from __future__ import annotations

from flightstack.autopilot import Autopilot
from flightstack.events import Severity

LAND_ACTIONS = frozenset({4, 5})
CONTINUE_AUTO = 2
ACTION_LAND, ACTION_RTL = 1, 2           # Autopilot.trigger_failsafe numbering
LOST = "GCS link lost"                   # the failsafe's reason, cleared when heartbeats return


class GcsFailsafe:
    def __init__(self, autopilot: Autopilot):
        self.ap = autopilot
        self._last_heartbeat_s: float | None = None
        self.lost = False

    def heartbeat(self, wall_s: float) -> None:
        self._last_heartbeat_s = wall_s
        if self.lost:
            self.lost = False
            self.ap.clear_failsafe(LOST)
            self.ap.events.emit(self.ap.t_us, Severity.INFO, "GCS link regained")

    def poll(self, wall_s: float) -> None:
        ap = self.ap
        action = int(ap.params["FS_GCS_ENABLE"])
        if (action == 0 or self.lost or self._last_heartbeat_s is None
                or wall_s - self._last_heartbeat_s < ap.params["FS_GCS_TIMEOUT"]):
            return
        self.lost = True
        if not ap.armed:
            ap.events.emit(ap.t_us, Severity.WARNING, "GCS link lost")
        elif ap.landed:
            ap.events.emit(ap.t_us, Severity.WARNING, "GCS link lost")
            ap.disarm(reason="GCS failsafe")
        elif action == CONTINUE_AUTO and ap.mode == ap.mode_table.modes.AUTO:
            ap.events.emit(ap.t_us, Severity.CRITICAL, "Failsafe: GCS link lost, mission continues")
        else:
            ap.trigger_failsafe(LOST, ACTION_LAND if action in LAND_ACTIONS else ACTION_RTL)
