"""What every vehicle's autopilot shares; one control cycle is ``step(SensorSample) → ActuatorCommand``.

Per cycle (the IMU rate, 400 Hz in SITL): estimator → sensor health → [at the navigation rate: land
detection, failsafes, auto-disarm, the mode's flight task and the outer loops] → the inner loops and the
actuator outputs. This base owns the estimator, sensor health, arming, the battery and estimator
failsafes, events, parameters, the mission store, home and the command API the MAVLink endpoint calls,
the geofence (:mod:`flightstack.commander.geofence`) and the rally points RTL picks from
(:mod:`flightstack.navigation.rally`); a vehicle (:class:`flightstack.copter.copter.Copter`,
:class:`flightstack.plane.plane.Plane`) adds its modes (:class:`~flightstack.commander.mode_table.ModeTable`),
flight tasks, control cascade, output mixing and land detection.

Commands return a :class:`~flightstack.command_result.CommandResult` whose code is MAVLink's MAV_RESULT,
and every event a pilot must know goes out on :attr:`events`. A command a vehicle does not fly (an
attitude target for a plane, say) is answered UNSUPPORTED.
"""

from __future__ import annotations

import os
from enum import IntEnum
from typing import TYPE_CHECKING

import numpy as np

from flightstack.actuator_command import ActuatorCommand
from flightstack.command_result import ACCEPTED, CommandResult, Result, denied
from flightstack.commander.arming import prearm_failures
from flightstack.commander.geofence import ACTIONS as FENCE_ACTIONS
from flightstack.commander.geofence import GIVE_UP_DISTANCE_M, TYPE_CIRCLE, TYPE_POLYGON, Geofence, breaches
from flightstack.commander.mode_table import ModeTable
from flightstack.commander.sensor_health import SensorHealth
from flightstack.commander.telemetry_view import NavOutput, OutputChannel, PositionTarget
from flightstack.control.loop import ControlLoop
from flightstack.estimation.estimator import Estimator
from flightstack.events import EventBus, Severity
from flightstack.failure_injection import FailureInjector
from flightstack.navigation.mission import Cmd, MissionStore, MissionType
from flightstack.navigation.rally import best_return_point, rally_points_ned_m
from flightstack.params import ParamStore
from flightstack.pilot_input import PilotInput
from flightstack.sensor_sample import SensorSample
from flightstack.vehicle_state import VehicleState

if TYPE_CHECKING:
    from flightstack.policy.policy import Policy

NAV_RATE_HZ = 50
BATTERY_FS_PERSIST_S = 5.0


class Autopilot:
    """The vehicle-independent autopilot; subclasses set the class attributes and the abstract hooks."""

    vehicle_type: str                      # "quad", "plane": policy files and HEARTBEAT name it
    mode_table: ModeTable
    mission_commands: frozenset[Cmd]       # what the vehicle flies in a mission
    trace_columns: tuple[str, ...] | list[str]   # the per-cycle record in :attr:`trace`
    loop_slots: tuple[str, ...]            # the slots of :attr:`loops`, outermost first

    def __init__(self, params: ParamStore, estimator: Estimator, initial_mode: IntEnum):
        self.params = params
        self.estimator = estimator
        self.events = EventBus()
        self.health = SensorHealth()
        self.missions = MissionStore(self.mission_commands)
        self.tasks: dict = {}                # mode → flight task, filled by the vehicle
        self.pid_loops: dict[str, ControlLoop] = {}   # slot → the vehicle's own loop, filled by the vehicle
        self.loops: dict[str, ControlLoop] = {}       # slot → the loop flying now
        self.mode = initial_mode
        self.armed = False
        self.state = VehicleState(valid=False)
        self.home_ned_m = np.zeros(3)
        self.pilot: PilotInput | None = None
        self.t_us = 0
        self.trace = np.zeros(len(self.trace_columns))
        self.nn = None                       # a loaded neural controller (vehicles that fly policies)
        self.failure_injector: FailureInjector | None = None   # a simulator's; None on a real vehicle
        self._last_nav_us: int | None = None
        self._last_step_us: int | None = None
        self._nav_dt_s = 1.0 / NAV_RATE_HZ
        self._climb_wanted = False           # commanded to leave (or stay off) the ground
        self._armed_at_us = 0
        self._landed_since_us = 0
        self._battery_low_s = 0.0
        self._battery_crit_s = 0.0
        self._battery_level = 0              # 0 ok, 1 low failsafe taken, 2 critical failsafe taken
        self._ekf_failsafe = False
        self._yaw_resets_seen = 0
        self.geofence = Geofence()
        self.external_failsafes: set[str] = set()   # taken by trigger_failsafe, until cleared or the next arming
        self._rally_key: tuple | None = None
        self._rally_ned_m = np.zeros((0, 3))

    # ---------------------------------------------------------------- vehicle hooks
    @property
    def landed(self) -> bool:
        """On the ground, as the vehicle's land detector says."""
        raise NotImplementedError

    @property
    def landing(self) -> bool:
        """Descending to land (a landing mode or the landing phase of RTL / AUTO)."""
        raise NotImplementedError

    @property
    def _disarms_on_touchdown(self) -> bool:
        """A touchdown now completes a landing the mode asked for: disarm."""
        raise NotImplementedError

    def _detect_landed(self, state: VehicleState, dt_s: float) -> bool:
        """Run the land detector at the navigation rate; the landed flag it gives."""
        raise NotImplementedError

    def _fly_task(self, state: VehicleState, dt_s: float) -> None:
        """At the navigation rate: the mode's flight task and the outer loops."""
        raise NotImplementedError

    def _control(self, sample: SensorSample, state: VehicleState, dt_s: float) -> ActuatorCommand:
        """Every cycle: the inner loops and the actuator outputs (all zero while disarmed)."""
        raise NotImplementedError

    def _context(self):
        """What a flight task reads (the vehicle's TaskContext)."""
        raise NotImplementedError

    def _failsafe_mode(self, action: int) -> IntEnum | None:
        """The mode a failsafe action (1 land, 2 RTL) flies: None to only report it."""
        raise NotImplementedError

    def _on_arm(self) -> None:
        """Reset the vehicle's loops and detectors for a new flight."""

    # ---------------------------------------------------------------- what the controllers report
    @property
    def throttle(self) -> float:
        """Throttle (collective thrust) demanded, 0 … 1 (VFR_HUD)."""
        raise NotImplementedError

    def output_channels(self) -> list[OutputChannel]:
        """The actuator outputs in ArduPilot's output-channel order (SERVO_OUTPUT_RAW)."""
        raise NotImplementedError

    def nav_output(self) -> NavOutput:
        raise NotImplementedError

    def position_target(self) -> PositionTarget | None:
        """The position controller's setpoint; None while none runs."""
        return None

    def _on_mode_entered(self, mode: IntEnum) -> None:
        """After a mode change (a flying policy may have to hand back to PID)."""

    # ---------------------------------------------------------------- the control cycle
    def step(self, sample: SensorSample) -> ActuatorCommand:
        dt_s = 0.0 if self._last_step_us is None else (sample.t_us - self._last_step_us) * 1e-6
        self._last_step_us = self.t_us = sample.t_us
        self.health.update(sample)
        self.estimator.in_air = self.armed and not self.landed
        self.state = state = self.estimator.update(sample)
        if self.estimator.yaw_resets != self._yaw_resets_seen:
            if self.estimator.yaw_resets > self._yaw_resets_seen:
                self.events.emit(self.t_us, Severity.WARNING,
                                 "EKF yaw reset from GPS: compass inconsistent, not used until landed")
            self._yaw_resets_seen = self.estimator.yaw_resets
        if self._last_nav_us is None or sample.t_us - self._last_nav_us >= 1e6 / NAV_RATE_HZ - 1:
            nav_dt = self._nav_dt_s if self._last_nav_us is None else (sample.t_us - self._last_nav_us) * 1e-6
            self._last_nav_us = sample.t_us
            self._navigate(state, nav_dt)
        return self._control(sample, state, dt_s)

    def _navigate(self, state: VehicleState, dt_s: float) -> None:
        landed_before = self.landed
        landed = self._detect_landed(state, dt_s)
        if landed and not landed_before:
            self._landed_since_us = self.t_us
            self.events.emit(self.t_us, Severity.INFO, "Landed")
            if self._disarms_on_touchdown:
                self.disarm(force=True, reason="land complete")
        elif landed_before and not landed:
            self.events.emit(self.t_us, Severity.INFO, "Airborne")
        self._check_failsafes(state, dt_s)
        self._auto_disarm()
        self._fly_task(state, dt_s)

    # ---------------------------------------------------------------- failsafes
    def _check_failsafes(self, state: VehicleState, dt_s: float) -> None:
        p = self.params
        volt = self.health.battery_voltage_v
        self._battery_low_s = self._battery_low_s + dt_s if 0 < volt < p["BATT_LOW_VOLT"] else 0.0
        self._battery_crit_s = self._battery_crit_s + dt_s if 0 < volt < p["BATT_CRT_VOLT"] else 0.0
        if not self.armed or self.landed:
            return
        if self._battery_crit_s >= BATTERY_FS_PERSIST_S and self._battery_level < 2:
            self._battery_level = 2
            self._failsafe(f"Battery critical {volt:.2f}V", int(p["BATT_FS_CRT_ACT"]))
        elif self._battery_low_s >= BATTERY_FS_PERSIST_S and self._battery_level < 1:
            self._battery_level = 1
            self._failsafe(f"Battery low {volt:.2f}V", int(p["BATT_FS_LOW_ACT"]))
        estimator_bad = not self.estimator.healthy or (
            self.mode in self.mode_table.position and not self.estimator.position_valid)
        if estimator_bad and not self._ekf_failsafe and p["EKF_FS_ACT"]:
            self._ekf_failsafe = True
            self._failsafe("EKF failsafe: position estimate lost", 1)
        elif not estimator_bad:
            self._ekf_failsafe = False
        self._check_fence(state)

    # ---------------------------------------------------------------- geofence and rally points
    def fence_distances(self, state: VehicleState) -> dict[str, float]:
        """How far outside each enabled fence the vehicle is, metres
        (:func:`~flightstack.commander.geofence.breaches`)."""
        p, m = self.params, self.missions
        shapes = self.geofence.shapes(m.items(MissionType.FENCE), m.version(MissionType.FENCE), self.estimator.origin)
        return breaches(state.pos_ned_m, self.home_ned_m, int(p["FENCE_TYPE"]), p["FENCE_ALT_MAX"],
                        p["FENCE_RADIUS"], shapes, horizontal=self.estimator.position_valid)

    def _check_fence(self, state: VehicleState) -> None:
        p = self.params
        if not p["FENCE_ENABLE"]:
            self.geofence.clear()
            return
        new = self.geofence.update(self.fence_distances(state), p["FENCE_MARGIN"])
        if not new:
            return
        action = FENCE_ACTIONS[int(p["FENCE_ACTION"])]
        if action == 2 and max(new.values()) > GIVE_UP_DISTANCE_M:
            action = 1
        self.events.emit(self.t_us, Severity.CRITICAL,
                         "Fence breach: " + ", ".join(f"{k} {d:.1f} m outside" for k, d in new.items()))
        mode = self._failsafe_mode(action) if action >= 1 else None
        if mode is not None:
            self._enter_mode(mode, "fence breach")

    def fence_status(self) -> tuple[bool, bool, bool]:
        """SYS_STATUS's MAV_SYS_STATUS_GEOFENCE bit: (present, enabled, healthy = not breached)."""
        enabled = bool(self.params["FENCE_ENABLE"])
        present = enabled or self.missions.count(MissionType.FENCE) > 0
        return present, enabled, not (enabled and self.geofence.breached)

    def return_point_ned_m(self) -> np.ndarray:
        """Where RTL goes: home, or the best rally point (:func:`~flightstack.navigation.rally.best_return_point`)."""
        m, origin = self.missions, self.estimator.origin
        if origin is None or m.count(MissionType.RALLY) == 0:
            return self.home_ned_m
        key = (m.version(MissionType.RALLY), origin, tuple(self.home_ned_m))
        if key != self._rally_key:
            self._rally_key = key
            self._rally_ned_m = rally_points_ned_m(m.items(MissionType.RALLY), origin, self.home_ned_m)
        p = self.params
        return best_return_point(self.state.pos_ned_m, self.home_ned_m, self._rally_ned_m, p["RALLY_LIMIT_KM"],
                                 bool(p["RALLY_INCL_HOME"]))

    def _failsafe(self, why: str, action: int) -> None:
        """action: 0 report only, 1 land, 2 RTL (the vehicle says which mode flies each)."""
        self.events.emit(self.t_us, Severity.CRITICAL, f"Failsafe: {why}")
        mode = self._failsafe_mode(action) if action >= 1 else None
        if mode is not None:
            self._enter_mode(mode, why)

    def trigger_failsafe(self, why: str, action: int) -> None:
        """External failsafe (ground-station link, pilot input or offboard setpoints lost), taken only while
        flying; it stays in :attr:`failsafe_active` until :meth:`clear_failsafe` or the next arming."""
        if self.armed and not self.landed:
            self.external_failsafes.add(why)
            self._failsafe(why, action)

    def clear_failsafe(self, why: str) -> None:
        """What :meth:`trigger_failsafe` reported is over (the link or the input is back)."""
        self.external_failsafes.discard(why)

    def _auto_disarm(self) -> None:
        delay = self.params["DISARM_DELAY"]
        if (self.armed and delay > 0 and self.landed and not self._climb_wanted
                and self.t_us - max(self._landed_since_us, self._armed_at_us) > delay * 1e6):
            self.disarm(force=True, reason="auto-disarm: landed")

    @property
    def failsafe_active(self) -> bool:
        """A battery, estimator, fence or external failsafe has been taken (HEARTBEAT: MAV_STATE_CRITICAL)."""
        return (self._battery_level > 0 or self._ekf_failsafe or bool(self.geofence.breached)
                or bool(self.external_failsafes))

    # ---------------------------------------------------------------- arming and modes
    def prearm_failures(self) -> list[str]:
        fails = prearm_failures(self.params, self.health, self.estimator.converged, "", self.mode_table,
                                self.mode, self.pilot)
        if self.params["FENCE_ENABLE"] and self.params["ARMING_CHECK"]:
            fails += self._fence_prearm()
        return fails

    def _fence_prearm(self) -> list[str]:
        """ArduPilot's fence pre-arm checks, at the position the vehicle would arm at (its home to be)."""
        m = self.missions
        shapes = self.geofence.shapes(m.items(MissionType.FENCE), m.version(MissionType.FENCE), self.estimator.origin)
        fails = [f"Fence: {why}" for why in shapes.problems]
        if int(self.params["FENCE_TYPE"]) & (TYPE_CIRCLE | TYPE_POLYGON) and not self.estimator.position_valid:
            fails.append("Fence requires position")
        here = self.state.pos_ned_m
        outside = breaches(here, here, int(self.params["FENCE_TYPE"]), self.params["FENCE_ALT_MAX"],
                           self.params["FENCE_RADIUS"], shapes, horizontal=self.estimator.position_valid)
        fails += [f"Vehicle breaching {name} fence" for name, d in outside.items() if d > 0]
        return fails

    def arm(self, force: bool = False) -> CommandResult:
        if self.armed:
            return ACCEPTED
        if not force:
            fails = self.prearm_failures()
            if fails:
                for why in fails:
                    self.events.emit(self.t_us, Severity.CRITICAL, f"PreArm: {why}")
                return denied("; ".join(fails))
        self.armed = True
        self._armed_at_us = self.t_us
        self._battery_level = 0
        self.geofence.clear()
        self.external_failsafes.clear()
        self.home_ned_m = self.state.pos_ned_m.copy()
        self._on_arm()
        self.tasks[self.mode].activate(self._context())
        self.events.emit(self.t_us, Severity.INFO, "Arming motors" + (" (forced)" if force else ""))
        return ACCEPTED

    def disarm(self, force: bool = False, reason: str = "") -> CommandResult:
        if not self.armed:
            return ACCEPTED
        if not force and not self.landed:
            return denied("Disarm refused: vehicle is flying (use force)")
        self.armed = False
        self.events.emit(self.t_us, Severity.INFO, "Disarming motors" + (f" ({reason})" if reason else ""))
        return ACCEPTED

    def terminate(self) -> CommandResult:
        """Flight termination: motors off now, wherever the vehicle is."""
        self.events.emit(self.t_us, Severity.EMERGENCY, "Flight termination")
        self.armed = False
        return ACCEPTED

    def set_mode(self, mode: IntEnum | int | str) -> CommandResult:
        try:
            mode = self.mode_table.parse(mode)
        except ValueError:
            return CommandResult(Result.UNSUPPORTED, f"unknown mode {mode}")
        if mode not in self.tasks:
            return CommandResult(Result.UNSUPPORTED, f"mode {mode.name} not available")
        if mode in self.mode_table.position and not self.estimator.position_valid:
            self.events.emit(self.t_us, Severity.WARNING, f"Mode change to {mode.name} failed: no position estimate")
            return denied("requires a position estimate")
        self._enter_mode(mode)
        return ACCEPTED

    def _enter_mode(self, mode: IntEnum, why: str = "") -> None:
        changed = mode != self.mode
        self.mode = mode
        self.tasks[mode].activate(self._context())
        if changed:
            self.events.emit(self.t_us, Severity.INFO, f"Mode {mode.name}" + (f" ({why})" if why else ""))
        self._on_mode_entered(mode)

    def land(self) -> CommandResult:
        return CommandResult(Result.UNSUPPORTED, "no land mode on this vehicle")

    def rtl(self) -> CommandResult:
        return self.set_mode(self.mode_table.modes.RTL)

    # ---------------------------------------------------------------- loops
    def replace_loop(self, slot: str, loop: ControlLoop) -> None:
        """Swap the implementation in one slot of the cascade, in flight, bumplessly."""
        if slot not in self.loop_slots:
            raise ValueError(f"unknown loop slot {slot!r}; slots are {self.loop_slots}")
        loop.reset(self.state)
        self.loops[slot] = loop
        self.events.emit(self.t_us, Severity.INFO, f"{slot} loop: {loop.name}")

    def restore_pid(self, slot: str) -> None:
        self.replace_loop(slot, self.pid_loops[slot])

    # ---------------------------------------------------------------- targets (GUIDED)
    def takeoff(self, height_m: float) -> CommandResult:
        return CommandResult(Result.UNSUPPORTED, "takeoff not supported")

    def goto(self, pos_ned_m: np.ndarray, speed_mps: float | None = None, yaw_rad: float | None = None) -> CommandResult:
        return CommandResult(Result.UNSUPPORTED, "position targets not supported")

    def set_velocity_target(self, vel_ned_mps: np.ndarray, yaw_rad: float | None = None,
                            yaw_rate_radps: float = 0.0) -> CommandResult:
        return CommandResult(Result.UNSUPPORTED, f"velocity targets not supported by a {self.vehicle_type}")

    def set_attitude_target(self, quat: np.ndarray, thrust: float, yaw_rate_radps: float = 0.0) -> CommandResult:
        return CommandResult(Result.UNSUPPORTED, f"attitude targets not supported by a {self.vehicle_type}")

    def set_yaw(self, yaw_rad: float) -> CommandResult:
        return CommandResult(Result.UNSUPPORTED, f"yaw targets not supported by a {self.vehicle_type}")

    def set_speed(self, speed_mps: float) -> CommandResult:
        return CommandResult(Result.UNSUPPORTED, "speed change not supported")

    def set_home(self, pos_ned_m: np.ndarray) -> CommandResult:
        pos = np.asarray(pos_ned_m, float)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            return denied("home must be three finite numbers")
        self.home_ned_m = pos.copy()
        self.events.emit(self.t_us, Severity.INFO, "Home position set")
        return ACCEPTED

    def set_pilot_input(self, pilot: PilotInput | None) -> None:
        self.pilot = pilot

    # ---------------------------------------------------------------- missions (AUTO)
    @property
    def auto(self):
        """The AUTO task: the mission being flown (MISSION_CURRENT, MISSION_ITEM_REACHED)."""
        return self.tasks[self.mode_table.modes.AUTO]

    def mission_start(self, first: int = 0, last: int = 0) -> CommandResult:
        """MAV_CMD_MISSION_START: fly items ``first`` … ``last`` (0: from the start, to the end) in AUTO.
        Armed on the ground, the first NAV item must be a takeoff (as ArduPilot)."""
        task = self.auto
        if self.armed and self.landed and not task.starts_with_takeoff(first):
            self.events.emit(self.t_us, Severity.WARNING, "Auto: Missing Takeoff Cmd")
            return denied("mission must start with a takeoff")
        why = task.start_at(first, last)
        return denied(why) if why else self.set_mode(self.mode_table.modes.AUTO)

    def mission_set_current(self, seq: int) -> CommandResult:
        """MISSION_SET_CURRENT: continue the mission at item ``seq`` (at once when in AUTO)."""
        why = self.auto.set_current(seq)
        return denied(why) if why else ACCEPTED

    # ---------------------------------------------------------------- failure injection
    def inject_failure(self, unit: int, failure_type: int, instance: int) -> CommandResult:
        """MAV_CMD_INJECT_FAILURE: DENIED unless ``SYS_FAILURE_EN``, UNSUPPORTED without a simulator."""
        if not self.params["SYS_FAILURE_EN"]:
            self.events.emit(self.t_us, Severity.WARNING, "Failure injection disabled (SYS_FAILURE_EN 0)")
            return denied("failure injection disabled (SYS_FAILURE_EN)")
        if self.failure_injector is None:
            return CommandResult(Result.UNSUPPORTED, "no failure injection on this vehicle")
        result = self.failure_injector.inject(unit, failure_type, instance)
        if result.ok:
            self.events.emit(self.t_us, Severity.WARNING, f"Failure injected: {result.reason}")
        return result

    # ---------------------------------------------------------------- neural policy
    @property
    def controller(self) -> str:
        """Which controller flies: ``"neural"`` while a policy is engaged, else ``"pid"``."""
        return "neural" if self.nn is not None and self.nn.flying else "pid"

    def load_policy(self, policy: Policy | str | os.PathLike, span: str | None = None) -> CommandResult:
        self.events.emit(self.t_us, Severity.WARNING, f"Policy load refused: no policy spans on a {self.vehicle_type}")
        return denied(f"no policy spans on a {self.vehicle_type}")
