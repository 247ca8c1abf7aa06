"""Mission sequencing every vehicle's AUTO shares: items run in order, DO items act when reached.

A NAV item runs as a *step* (the vehicle's: a copter's leg or landing, a plane's leg, loiter or landing)
until it completes; DO items (change speed, set home, jump, land start) act at once when reached, then the
next item starts — PX4's and QGC's reading of a plan ("after waypoint N, change speed"), which MAVSDK's
mission plugin also assumes. Item 0 is home and never flown.

Completed nav items are queued in :attr:`MissionRunner.reached` for MISSION_ITEM_REACHED;
:attr:`current_seq` is the item under way (MISSION_CURRENT). Entering AUTO resumes at :attr:`current_seq`;
a new or finished mission starts again from item 1. When the last item is done the vehicle holds (a copter
its position, a plane a loiter circle; on the ground after a final landing).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from enum import IntEnum
from typing import Any, Protocol

import numpy as np

from flightstack.frames import geodetic_to_ned
from flightstack.navigation.camera_trigger import CameraTrigger
from flightstack.navigation.mission import NAV_COMMANDS, RELATIVE_FRAMES, Cmd, MissionItem, MissionStore

Origin = tuple[float, float, float]
SPEED_KEYS = {0: "horizontal", 1: "horizontal", 2: "up", 3: "down"}   # DO_CHANGE_SPEED param1 (0 airspeed)


class MissionState(IntEnum):
    """MAVLink MISSION_STATE (PAUSED is the MAVLink edge's to report: started, but not in AUTO)."""
    NO_MISSION = 1
    NOT_STARTED = 2
    ACTIVE = 3
    PAUSED = 4
    COMPLETE = 5


class MissionStep(Protocol):
    """One NAV item under way."""
    lands: bool                    # a landing: done once on the ground, and the mission ends there

    @property
    def arrived(self) -> bool:
        """The item's location is reached (MISSION_ITEM_REACHED)."""

    @property
    def descending(self) -> bool:
        """In the final descent of a landing (the vehicle disarms at touchdown)."""

    @property
    def hold_point(self) -> np.ndarray | None:
        """Where the next item's leg starts (None: where the vehicle is)."""

    def done(self, t_us: int) -> bool:
        """The item is complete; the next one starts."""

    def update(self, ctx: Any, dt_s: float) -> Any:
        """The setpoint for this cycle."""


class MissionRunner:
    """The AUTO flight task's sequencing; a vehicle adds :meth:`_nav_step` and :meth:`_hold_here`."""
    name = "auto"

    def __init__(self, missions: MissionStore, origin: Callable[[], Origin | None],
                 set_home: Callable[[np.ndarray], object]):
        """``origin()`` gives the geodetic NED origin (the estimator's); ``set_home(ned)`` is DO_SET_HOME."""
        self.missions = missions
        self._origin = origin
        self._set_home = set_home
        self.reached: deque[int] = deque(maxlen=256)
        self.current_seq = 1
        self.last_seq = 0                      # 0: run to the end
        self.started = False
        self.complete = False
        self._version = missions.version()
        self._items: tuple[MissionItem, ...] = missions.items()
        self._step: MissionStep | None = None
        self._step_seq = 0
        self._reported = False
        self._hold: Callable[[Any, float], Any] | None = None
        self._jumps: dict[int, int] = {}
        self._speeds: dict[str, float] = {}
        self._restart = False
        self.camera = CameraTrigger()          # DO_SET_CAM_TRIGG_DIST; photos are taken while in AUTO

    # ---------------------------------------------------------------- control (any thread)
    @property
    def done(self) -> bool:
        return self.complete

    @property
    def landing(self) -> bool:
        """In the final descent of a landing item (ArduPilot disarms at touchdown)."""
        step = self._step
        return step is not None and step.lands and step.descending

    @property
    def mission_changed(self) -> bool:
        """The stored mission was replaced since this task last looked (it adopts it when next run)."""
        return self.missions.version() != self._version

    @property
    def state(self) -> MissionState:
        if self.missions.count() <= 1:
            return MissionState.NO_MISSION
        if self.complete:
            return MissionState.COMPLETE
        return MissionState.ACTIVE if self.started else MissionState.NOT_STARTED

    def start_at(self, first: int, last: int = 0) -> str:
        """Make the next activation run items ``first`` … ``last`` (0: to the end) afresh.
        Returns why not, or "" when accepted."""
        count = self.missions.count()
        if count <= 1:
            return "no mission"
        first = max(first, 1)
        if first >= count or last < 0 or (last and last < first):
            return f"items {first}..{last} not in the mission (1..{count - 1})"
        self._sync_version()
        self.current_seq, self.last_seq = first, (0 if last >= count - 1 else last)
        self.complete = self.started = False
        self._jumps.clear()
        self._speeds.clear()
        return ""

    def set_current(self, seq: int) -> str:
        """Continue from ``seq`` (0 restarts at 1); in AUTO the vehicle turns towards it at once."""
        count = self.missions.count()
        if not 0 <= seq < count:
            return f"item {seq} not in the mission (0..{count - 1})"
        self._sync_version()
        self.current_seq = max(seq, 1)
        self.complete = False
        self._restart = True
        return ""

    def starts_with_takeoff(self, first: int) -> bool:
        """Whether the first NAV item from ``first`` on (DO items skipped) is a takeoff."""
        for item in self.missions.items()[max(first, 1):]:
            if item.command in NAV_COMMANDS:
                return item.command == Cmd.NAV_TAKEOFF
        return False

    # ---------------------------------------------------------------- flight task
    def activate(self, ctx: Any) -> None:
        self._restart = False
        if self._sync_version() or self.complete or self.current_seq >= self.missions.count():
            self.current_seq, self.last_seq, self.complete = 1, 0, False
            self._jumps.clear()
            self._speeds.clear()
        self._on_activate(ctx)
        self._begin(ctx)

    def update(self, ctx: Any, dt_s: float) -> Any:
        replaced = self._sync_version()
        if self._restart or (replaced and not self.complete):   # replaced in flight: go on at the same index
            self._restart = False
            self._begin(ctx)
        step = self._step
        if step is None:
            if self._hold is None:
                self._hold = self._hold_here(ctx)
            return self._hold(ctx, dt_s)
        setpoint = step.update(ctx, dt_s)
        self.camera.update(ctx.t_us, ctx.state.pos_ned_m)
        if step.arrived and not self._reported:
            self._reported = True
            self.reached.append(self._step_seq)
        if not self.complete and step.done(ctx.t_us):
            self._run_from(ctx, self._step_seq + 1, step.hold_point,
                           grounded=ctx.landed and step.lands)
        return setpoint

    # ---------------------------------------------------------------- sequencing
    def _sync_version(self) -> bool:
        """Adopt the stored mission's version; True if it changed (jump counters then start over)."""
        version = self.missions.version()
        if version == self._version:
            return False
        self._version = version
        self._jumps.clear()
        return True

    def _begin(self, ctx: Any) -> None:
        self._items = self.missions.items()
        self._step, self._hold = None, None
        self._run_from(ctx, self.current_seq, ctx.state.pos_ned_m.copy(), grounded=ctx.landed, starting=True)

    def _run_from(self, ctx: Any, seq: int, ref_ned_m: np.ndarray | None, grounded: bool,
                  starting: bool = False) -> None:
        """Execute DO items from ``seq`` up to the next NAV item and start that one; past the end the
        mission is complete. On the ground (``grounded``) only a takeoff can follow: starting, AUTO waits
        for one; after a landing, the mission ends there."""
        items = self._items
        if ref_ned_m is None:
            ref_ned_m = ctx.state.pos_ned_m.copy()
        for _ in range(2 * len(items) + 2):                   # a DO_JUMP loop without NAV items ends here
            if seq >= len(items) or (self.last_seq and seq > self.last_seq):
                break
            item = items[seq]
            if item.command in NAV_COMMANDS:
                if grounded and item.command != Cmd.NAV_TAKEOFF:
                    if starting:
                        self.started = False
                        self._hold = self._hold_here(ctx)
                        return
                    break
                self.current_seq = self._step_seq = seq
                self.started, self._reported = True, False
                self._step = self._nav_step(ctx, item, ref_ned_m)
                return
            seq = self._do(ctx, item, seq)
        self.complete = True

    def _do(self, ctx: Any, item: MissionItem, seq: int) -> int:
        """Act on a DO item; return the next item's index."""
        if item.command == Cmd.DO_JUMP:
            done = self._jumps.get(seq, 0)
            if item.param2 < 0 or done < item.param2:
                self._jumps[seq] = done + 1
                return int(item.param1)
        elif item.command == Cmd.DO_CHANGE_SPEED and item.param2 > 0:
            self._speeds[SPEED_KEYS[int(item.param1)]] = item.param2
        elif item.command == Cmd.DO_SET_HOME:
            here = ctx.state.pos_ned_m.copy()
            self._set_home(here if item.param1 == 1 else self._target(ctx, item, ctx.home_ned_m))
        elif item.command == Cmd.DO_SET_CAM_TRIGG_DIST:
            self.camera.set_distance(item.param1, ctx.t_us, ctx.state.pos_ned_m, item.param3 == 1)
        else:
            self._do_vehicle(ctx, item)
        return seq + 1

    # ---------------------------------------------------------------- vehicle hooks
    def _on_activate(self, ctx: Any) -> None:
        """Entering AUTO: capture what the vehicle's steps start from."""

    def _do_vehicle(self, ctx: Any, item: MissionItem) -> None:
        """A DO item only this vehicle acts on (ignored by default)."""

    def _hold_here(self, ctx: Any) -> Callable[[Any, float], Any]:
        """What the vehicle flies with no item under way: ``(ctx, dt_s) → setpoint``."""
        raise NotImplementedError

    def _nav_step(self, ctx: Any, item: MissionItem, ref_ned_m: np.ndarray) -> MissionStep:
        raise NotImplementedError

    def _target(self, ctx: Any, item: MissionItem, default_ned_m: np.ndarray) -> np.ndarray:
        """NED of an item's location; lat = lon = 0 and altitude 0 take ``default_ned_m``'s."""
        target = np.array(default_ned_m, float)
        origin = self._origin()
        if origin is None:
            return target
        if item.has_latlon:
            target[:2] = geodetic_to_ned(item.lat_deg, item.lon_deg, origin[2], origin)[:2]
        if item.z != 0:
            target[2] = ctx.home_ned_m[2] - item.z if item.frame in RELATIVE_FRAMES else origin[2] - item.z
        return target
