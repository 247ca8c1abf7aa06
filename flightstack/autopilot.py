"""The multicopter autopilot: one control cycle is ``step(SensorSample) → ActuatorCommand``.

Per cycle (the IMU rate, 400 Hz in SITL): estimator → sensor health → [at the navigation rate:
commander checks, land detector, the mode's flight task, position and velocity loops] → attitude
loop → rate loop → mixer. Every loop sits in a slot of :attr:`Autopilot.loops` behind the
:class:`~flightstack.control.loop.ControlLoop` interface and can be replaced in flight.

Commands (arm, modes, takeoff, targets, ...) return a :class:`~flightstack.command_result.CommandResult`
whose code is MAVLink's MAV_RESULT, and every event a pilot must know goes out on :attr:`events`.
"""

from __future__ import annotations

import math

import numpy as np

from flightstack.actuator_command import ActuatorCommand
from flightstack.command_result import ACCEPTED, CommandResult, Result, denied, rejected
from flightstack.commander.arming import prearm_failures
from flightstack.commander.land_detector import LandDetector
from flightstack.commander.modes import POSITION_MODES, CopterMode
from flightstack.commander.sensor_health import SensorHealth
from flightstack.control.attitude import AttitudeP
from flightstack.control.hover_thrust import HoverThrustEstimator
from flightstack.control.loop import LOOP_SLOTS, ControlLoop
from flightstack.control.mixer import QuadMixer
from flightstack.control.position import PositionP
from flightstack.control.rate import RatePid
from flightstack.control.setpoints import AttitudeSetpoint, PositionSetpoint, RateSetpoint
from flightstack.control.velocity import VelocityPid
from flightstack.estimation.estimator import Estimator
from flightstack.events import EventBus, Severity
from flightstack.navigation.auto import AutoTask
from flightstack.navigation.guided import GuidedTask
from flightstack.navigation.land import LandTask
from flightstack.navigation.mission import MissionStore
from flightstack.navigation.pilot_modes import AltHoldTask, LoiterTask, StabilizeTask
from flightstack.navigation.rtl import RtlTask
from flightstack.navigation.task import FlightTask, TaskContext
from flightstack.params import ParamStore
from flightstack.pilot_input import PilotInput
from flightstack.sensor_sample import SensorSample
from flightstack.vehicle_state import VehicleState

NAV_RATE_HZ = 50
BATTERY_FS_PERSIST_S = 5.0
CLIMB_INTENT_M = 0.2

#: columns of :attr:`Autopilot.trace`, the per-cycle record of every loop's setpoint and output
TRACE_COLUMNS = (
    [f"sp_pos_{a}_m" for a in "ned"] + [f"sp_vel_{a}_mps" for a in "ned"]
    + [f"sp_att_q{a}" for a in "xyzw"] + ["sp_thrust"]
    + [f"sp_rate_{a}_radps" for a in "xyz"] + [f"out_torque_{a}_nm" for a in "xyz"]
    + [f"motor_{i}" for i in range(4)]
    + ["mode", "armed", "landed", "hover_thrust"]
)
_TORQUE = slice(TRACE_COLUMNS.index("out_torque_x_nm"), TRACE_COLUMNS.index("out_torque_z_nm") + 1)
_MOTOR = slice(TRACE_COLUMNS.index("motor_0"), TRACE_COLUMNS.index("motor_3") + 1)
_MODE = TRACE_COLUMNS.index("mode")


class Autopilot:
    def __init__(self, params: ParamStore, estimator: Estimator, vehicle_type: str = "quad"):
        self.params = params
        self.estimator = estimator
        self.vehicle_type = vehicle_type
        self.events = EventBus()
        self.health = SensorHealth()
        self.hover = HoverThrustEstimator(params["MOT_THST_HOVER"], learn=bool(params["MOT_HOVER_LEARN"]))
        self.pid_loops: dict[str, ControlLoop] = {
            "position": PositionP(params), "velocity": VelocityPid(params, self.hover),
            "attitude": AttitudeP(params), "rate": RatePid(params)}
        self.loops: dict[str, ControlLoop] = dict(self.pid_loops)
        self.mixer = QuadMixer(params)
        self.land_detector = LandDetector()
        self.tasks: dict[CopterMode, FlightTask] = {
            CopterMode.STABILIZE: StabilizeTask(), CopterMode.ALT_HOLD: AltHoldTask(),
            CopterMode.LOITER: LoiterTask(), CopterMode.GUIDED: GuidedTask(),
            CopterMode.LAND: LandTask(), CopterMode.RTL: RtlTask()}
        self.missions = MissionStore()
        self.tasks[CopterMode.AUTO] = AutoTask(self.missions, lambda: self.estimator.origin, self.set_home)
        self.mode = CopterMode.STABILIZE
        self.armed = False
        self.state = VehicleState(valid=False)
        self.home_ned_m = np.zeros(3)
        self.pilot: PilotInput | None = None
        self.t_us = 0
        self.trace = np.zeros(len(TRACE_COLUMNS))
        self.trace[:3] = np.nan
        self._att_sp = AttitudeSetpoint(self.state.quat.copy(), 0.0)
        self._rate_sp = RateSetpoint(np.zeros(3), 0.0)
        self._last_nav_us: int | None = None
        self._last_step_us: int | None = None
        self._climb_wanted = False
        self._armed_at_us = 0
        self._landed_since_us = 0
        self._battery_low_s = 0.0
        self._battery_crit_s = 0.0
        self._battery_level = 0          # 0 ok, 1 low failsafe taken, 2 critical failsafe taken
        self._ekf_failsafe = False
        self._yaw_resets_seen = 0
        self._nav_dt_s = 1.0 / NAV_RATE_HZ
        params.on_change(self._on_param_change)

    # ---------------------------------------------------------------- the control cycle
    def step(self, sample: SensorSample) -> ActuatorCommand:
        dt_s = 0.0 if self._last_step_us is None else (sample.t_us - self._last_step_us) * 1e-6
        self._last_step_us = self.t_us = sample.t_us
        self.health.update(sample)
        self.estimator.in_air = self.armed and not self.land_detector.landed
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
        if not self.armed:
            motors = np.zeros(4)
        elif self.land_detector.landed and not self._climb_wanted:
            motors = self.mixer.idle()
            self._rate_sp = RateSetpoint(np.zeros(3), 0.0)
        else:
            self._rate_sp = self.loops["attitude"].update(self._att_sp, state, dt_s)
            out = self.loops["rate"].update(self._rate_sp, state, dt_s)
            motors = self.mixer.mix(out.thrust, out.torque_frd_nm, in_flight=not self.land_detector.landed)
            self.trace[_TORQUE] = out.torque_frd_nm
        self._record(motors)
        return ActuatorCommand(sample.t_us, self.armed, motors)

    def _navigate(self, state: VehicleState, dt_s: float) -> None:
        p = self.params
        landed_before = self.land_detector.landed
        landed = self.land_detector.update(state, self._att_sp.thrust if self.armed else 0.0, self.hover.value,
                                           self.armed, p["LAND_DET_TIME"], dt_s)
        if landed and not landed_before:
            self._landed_since_us = self.t_us
            self.events.emit(self.t_us, Severity.INFO, "Landed")
            if self.mode in (CopterMode.LAND, CopterMode.RTL) or (
                    self.mode == CopterMode.AUTO and self.tasks[CopterMode.AUTO].landing):
                self.disarm(force=True, reason="land complete")
        elif landed_before and not landed:
            self.events.emit(self.t_us, Severity.INFO, "Airborne")
        self._check_failsafes(state, dt_s)
        self._auto_disarm()
        self.hover.update(self._att_sp.thrust, state, self.armed and not landed, dt_s)
        ctx = self._context()
        setpoint = self.tasks[self.mode].update(ctx, dt_s)
        if isinstance(setpoint, PositionSetpoint):
            self.trace[0:3] = setpoint.pos_ned_m
            vel_sp = self.loops["position"].update(setpoint, state, dt_s)
            self.trace[3:6] = vel_sp.vel_ned_mps
            self._att_sp = self.loops["velocity"].update(vel_sp, state, dt_s)
            climb = ((setpoint.pos_ned_m[2] < state.pos_ned_m[2] - CLIMB_INTENT_M)
                     or (vel_sp.vel_ned_mps[2] < -0.1))
        else:
            self.trace[0:6] = np.nan
            self._att_sp = setpoint
            climb = setpoint.thrust > 0.05
        self._climb_wanted = bool(climb) and self.armed
        if landed and not self._climb_wanted:
            for slot in LOOP_SLOTS:
                self.loops[slot].reset(state)

    def _record(self, motors: np.ndarray) -> None:
        t = self.trace
        t[6:10] = self._att_sp.quat
        t[10] = self._att_sp.thrust
        t[11:14] = self._rate_sp.rate_frd_radps
        t[_MOTOR] = motors
        t[_MODE:_MODE + 4] = (int(self.mode), self.armed, self.land_detector.landed, self.hover.value)

    def _context(self) -> TaskContext:
        return TaskContext(self.t_us, self.state, self.params, self.home_ned_m, self.pilot,
                           self.land_detector.landed, self.hover.value)

    # ---------------------------------------------------------------- failsafes
    def _check_failsafes(self, state: VehicleState, dt_s: float) -> None:
        p = self.params
        volt = self.health.battery_voltage_v
        self._battery_low_s = self._battery_low_s + dt_s if 0 < volt < p["BATT_LOW_VOLT"] else 0.0
        self._battery_crit_s = self._battery_crit_s + dt_s if 0 < volt < p["BATT_CRT_VOLT"] else 0.0
        if not self.armed or self.land_detector.landed:
            return
        if self._battery_crit_s >= BATTERY_FS_PERSIST_S and self._battery_level < 2:
            self._battery_level = 2
            self._failsafe(f"Battery critical {volt:.2f}V", int(p["BATT_FS_CRT_ACT"]))
        elif self._battery_low_s >= BATTERY_FS_PERSIST_S and self._battery_level < 1:
            self._battery_level = 1
            self._failsafe(f"Battery low {volt:.2f}V", int(p["BATT_FS_LOW_ACT"]))
        estimator_bad = not self.estimator.healthy or (
            self.mode in POSITION_MODES and not self.estimator.position_valid)
        if estimator_bad and not self._ekf_failsafe and p["EKF_FS_ACT"]:
            self._ekf_failsafe = True
            self._failsafe("EKF failsafe: position estimate lost", 1)
        elif not estimator_bad:
            self._ekf_failsafe = False

    def _failsafe(self, why: str, action: int) -> None:
        """action: 0 report only, 1 LAND, 2 RTL."""
        self.events.emit(self.t_us, Severity.CRITICAL, f"Failsafe: {why}")
        if action == 2 and self.estimator.position_valid:
            self._enter_mode(CopterMode.RTL, why)
        elif action >= 1:
            self._enter_mode(CopterMode.LAND, why)

    def trigger_failsafe(self, why: str, action: int) -> None:
        """External failsafe (e.g. ground-station link lost), taken only while flying."""
        if self.armed and not self.land_detector.landed:
            self._failsafe(why, action)

    def _auto_disarm(self) -> None:
        delay = self.params["DISARM_DELAY"]
        if (self.armed and delay > 0 and self.land_detector.landed and not self._climb_wanted
                and self.t_us - max(self._landed_since_us, self._armed_at_us) > delay * 1e6):
            self.disarm(force=True, reason="auto-disarm: landed")

    # ---------------------------------------------------------------- commands
    @property
    def landed(self) -> bool:
        return self.land_detector.landed

    def prearm_failures(self) -> list[str]:
        return prearm_failures(self.params, self.health, self.estimator.converged, "", self.mode, self.pilot)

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
        self.land_detector.reset_on_ground(self.state)
        self.home_ned_m = self.state.pos_ned_m.copy()
        for slot in LOOP_SLOTS:
            self.loops[slot].reset(self.state)
        self.tasks[self.mode].activate(self._context())
        self.events.emit(self.t_us, Severity.INFO, "Arming motors" + (" (forced)" if force else ""))
        return ACCEPTED

    def disarm(self, force: bool = False, reason: str = "") -> CommandResult:
        if not self.armed:
            return ACCEPTED
        if not force and not self.land_detector.landed:
            return denied("Disarm refused: vehicle is flying (use force)")
        self.armed = False
        self.events.emit(self.t_us, Severity.INFO, "Disarming motors" + (f" ({reason})" if reason else ""))
        return ACCEPTED

    def terminate(self) -> CommandResult:
        """Flight termination: motors off now, wherever the vehicle is."""
        self.events.emit(self.t_us, Severity.EMERGENCY, "Flight termination")
        self.armed = False
        return ACCEPTED

    def set_mode(self, mode: CopterMode | int) -> CommandResult:
        try:
            mode = CopterMode(mode)
        except ValueError:
            return CommandResult(Result.UNSUPPORTED, f"unknown mode {mode}")
        if mode not in self.tasks:
            return CommandResult(Result.UNSUPPORTED, f"mode {mode.name} not available")
        if mode in POSITION_MODES and not self.estimator.position_valid:
            self.events.emit(self.t_us, Severity.WARNING, f"Mode change to {mode.name} failed: no position estimate")
            return denied("requires a position estimate")
        self._enter_mode(mode)
        return ACCEPTED

    def _enter_mode(self, mode: CopterMode, why: str = "") -> None:
        changed = mode != self.mode
        self.mode = mode
        self.tasks[mode].activate(self._context())
        if changed:
            self.events.emit(self.t_us, Severity.INFO, f"Mode {mode.name}" + (f" ({why})" if why else ""))

    def _guided(self) -> GuidedTask | CommandResult:
        if self.mode != CopterMode.GUIDED:
            return denied("requires GUIDED mode")
        return self.tasks[CopterMode.GUIDED]

    def takeoff(self, height_m: float) -> CommandResult:
        task = self._guided()
        if isinstance(task, CommandResult):
            return task
        if not self.armed:
            return denied("takeoff requires the vehicle to be armed")
        if not self.land_detector.landed:
            return rejected("already flying")
        if not 0.5 <= height_m <= 1000 or not math.isfinite(height_m):
            return denied(f"takeoff height {height_m} m out of range")
        task.takeoff(self._context(), height_m)
        self.events.emit(self.t_us, Severity.INFO, f"Takeoff to {height_m:.1f} m")
        return ACCEPTED

    def goto(self, pos_ned_m: np.ndarray, speed_mps: float | None = None, yaw_rad: float | None = None) -> CommandResult:
        task = self._guided()
        if isinstance(task, CommandResult):
            return task
        pos = np.asarray(pos_ned_m, float)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            return denied("target position must be three finite numbers")
        if self.land_detector.landed:
            return rejected("vehicle is on the ground: take off first")
        task.goto(self._context(), pos, speed_mps, yaw_rad)
        return ACCEPTED

    def set_velocity_target(self, vel_ned_mps: np.ndarray, yaw_rad: float | None = None,
                            yaw_rate_radps: float = 0.0) -> CommandResult:
        task = self._guided()
        if isinstance(task, CommandResult):
            return task
        vel = np.asarray(vel_ned_mps, float)
        if vel.shape != (3,) or not np.all(np.isfinite(vel)):
            return denied("target velocity must be three finite numbers")
        task.set_velocity(self.t_us, vel, yaw_rad, yaw_rate_radps)
        return ACCEPTED

    def set_attitude_target(self, quat: np.ndarray, thrust: float, yaw_rate_radps: float = 0.0) -> CommandResult:
        task = self._guided()
        if isinstance(task, CommandResult):
            return task
        q = np.asarray(quat, float)
        norm = float(np.linalg.norm(q)) if q.shape == (4,) else 0.0
        if not (math.isfinite(norm) and norm > 0.5 and 0.0 <= thrust <= 1.0):
            return denied("attitude target needs a valid quaternion and thrust in [0, 1]")
        task.set_attitude(self.t_us, AttitudeSetpoint(q / norm, float(thrust), yaw_rate_radps))
        return ACCEPTED

    def set_yaw(self, yaw_rad: float) -> CommandResult:
        task = self._guided()
        if isinstance(task, CommandResult):
            return task
        task.set_yaw(yaw_rad)
        return ACCEPTED

    def set_speed(self, speed_mps: float) -> CommandResult:
        if not 0.1 <= speed_mps <= 30:
            return denied("speed out of range")
        self.params.set("WPNAV_SPEED", speed_mps, persist=False)
        if self.mode == CopterMode.GUIDED:
            self.tasks[CopterMode.GUIDED].set_speed(speed_mps)
        return ACCEPTED

    def set_home(self, pos_ned_m: np.ndarray) -> CommandResult:
        pos = np.asarray(pos_ned_m, float)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            return denied("home must be three finite numbers")
        self.home_ned_m = pos.copy()
        self.events.emit(self.t_us, Severity.INFO, "Home position set")
        return ACCEPTED

    def set_pilot_input(self, pilot: PilotInput | None) -> None:
        self.pilot = pilot

    def land(self) -> CommandResult:
        return self.set_mode(CopterMode.LAND)

    def rtl(self) -> CommandResult:
        return self.set_mode(CopterMode.RTL)

    # ---------------------------------------------------------------- loops
    def replace_loop(self, slot: str, loop: ControlLoop) -> None:
        """Swap the implementation in one slot of the cascade, in flight, bumplessly."""
        if slot not in LOOP_SLOTS:
            raise ValueError(f"unknown loop slot {slot!r}; slots are {LOOP_SLOTS}")
        loop.reset(self.state)
        self.loops[slot] = loop
        self.events.emit(self.t_us, Severity.INFO, f"{slot} loop: {loop.name}")

    def restore_pid(self, slot: str) -> None:
        self.replace_loop(slot, self.pid_loops[slot])

    def _on_param_change(self, name: str, value: float) -> None:
        for loop in self.pid_loops.values():
            loop.configure()
        self.mixer.configure()
        if name == "MOT_HOVER_LEARN":
            self.hover.learn = bool(value)

    # ---------------------------------------------------------------- missions (AUTO)
    def mission_start(self, first: int = 0, last: int = 0) -> CommandResult:
        """MAV_CMD_MISSION_START: fly items ``first`` … ``last`` (0: from the start, to the end) in AUTO.
        Armed on the ground, the first NAV item must be a takeoff (as ArduCopter)."""
        task: AutoTask = self.tasks[CopterMode.AUTO]
        if self.armed and self.land_detector.landed and not task.starts_with_takeoff(first):
            self.events.emit(self.t_us, Severity.WARNING, "Auto: Missing Takeoff Cmd")
            return denied("mission must start with a takeoff")
        why = task.start_at(first, last)
        return denied(why) if why else self.set_mode(CopterMode.AUTO)

    def mission_set_current(self, seq: int) -> CommandResult:
        """MISSION_SET_CURRENT: continue the mission at item ``seq`` (at once when in AUTO)."""
        why = self.tasks[CopterMode.AUTO].set_current(seq)
        return denied(why) if why else ACCEPTED

    # ---------------------------------------------------------------- MAVLink endpoint
    @property
    def failsafe_active(self) -> bool:
        """A battery or estimator failsafe has been taken (HEARTBEAT reports MAV_STATE_CRITICAL)."""
        return self._battery_level > 0 or self._ekf_failsafe
