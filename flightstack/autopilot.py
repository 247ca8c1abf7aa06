"""The multicopter autopilot: one control cycle is ``step(SensorSample) → ActuatorCommand``.

Per cycle (the IMU rate, 400 Hz in SITL): estimator → sensor health → [at the navigation rate:
commander checks, land detector, the mode's flight task, position and velocity loops] → attitude
loop → rate loop → mixer. Every loop sits in a slot of :attr:`Autopilot.loops` behind the
:class:`~flightstack.control.loop.ControlLoop` interface and can be replaced in flight.

Commands (arm, modes, takeoff, targets, ...) return a :class:`~flightstack.command_result.CommandResult`
whose code is MAVLink's MAV_RESULT, and every event a pilot must know goes out on :attr:`events`.

A neural policy (:meth:`Autopilot.load_policy`) replaces a *span* of the cascade
(:mod:`flightstack.policy.span`): the PID loops above the span feed it, it runs at its own rate holding its
action in between, and the PID loops / mixer below the span take its output. Loaded but not engaged it
runs in shadow (fed, logged, not applied). ``NN_ENABLE`` engages it; the safety monitor
(:mod:`flightstack.policy.safety_monitor`), a mode change to a mode outside ``NN_IN_MODES`` or a failsafe
disengage it, and the step in which that happens is already flown by PID.
"""

from __future__ import annotations

import math
import os
from typing import TYPE_CHECKING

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
from flightstack.control.setpoints import (AttitudeSetpoint, PositionSetpoint, RateSetpoint, TorqueThrustSetpoint,
                                           VelocitySetpoint)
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
from flightstack.policy import safety_monitor as monitor
from flightstack.sensor_sample import SensorSample
from flightstack.vehicle_state import VehicleState

if TYPE_CHECKING:
    from flightstack.policy.neural_controller import NeuralController
    from flightstack.policy.policy import Policy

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
    + ["controller", "nn_shadow"]     # 0 PID / 1 neural flew this step; 1: a loaded policy ran in shadow
)
_TORQUE = slice(TRACE_COLUMNS.index("out_torque_x_nm"), TRACE_COLUMNS.index("out_torque_z_nm") + 1)
_MOTOR = slice(TRACE_COLUMNS.index("motor_0"), TRACE_COLUMNS.index("motor_3") + 1)
_MODE = TRACE_COLUMNS.index("mode")
_SP_VEL = slice(TRACE_COLUMNS.index("sp_vel_n_mps"), TRACE_COLUMNS.index("sp_vel_d_mps") + 1)
_SP_ATT = slice(TRACE_COLUMNS.index("sp_att_qx"), TRACE_COLUMNS.index("sp_thrust") + 1)
_SP_RATE = slice(TRACE_COLUMNS.index("sp_rate_x_radps"), TRACE_COLUMNS.index("sp_rate_z_radps") + 1)
_CONTROLLER = TRACE_COLUMNS.index("controller")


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
        self._task_sp: PositionSetpoint | AttitudeSetpoint | None = None
        self._vel_sp: VelocitySetpoint | None = None
        self._pid_out = TorqueThrustSetpoint(np.zeros(3), 0.0)
        self.nn: NeuralController | None = None          # the loaded policy, shadow or flying
        self._nn_prev = np.zeros(4)                      # command applied at the policy's output level
        self._nn_state_limits: monitor.StateLimits | None = None   # from the parameters; None: recompute
        self._nav_stale = False                          # nav-rate PID loops must run before the next mix
        params.set("NN_ENABLE", 0, persist=False)        # always boots on PID, whatever the file says
        params.on_change(self._on_param_change)
        params.guard("NN_ENABLE", self._guard_nn_enable)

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
        if not self.armed or (self.land_detector.landed and not self._climb_wanted):
            if self.nn is not None and self.nn.flying:
                self._disengage(state)                   # on the ground: a standing NN_ENABLE 1 re-engages
            if not self.armed:
                motors = np.zeros(4)
            else:
                motors = self.mixer.idle()
                self._rate_sp = RateSetpoint(np.zeros(3), 0.0)
        elif self.nn is None:
            motors = self._pid_inner(state, dt_s)
        else:
            motors = self._fly_with_policy(state, dt_s)
        self._record(motors)
        return ActuatorCommand(sample.t_us, self.armed, motors)

    def _pid_inner(self, state: VehicleState, dt_s: float, rate_sp: RateSetpoint | None = None) -> np.ndarray:
        """The 400 Hz PID part of the cascade: attitude → rate → mixer (from ``rate_sp`` when the attitude
        loop has already run this step)."""
        self._rate_sp = self.loops["attitude"].update(self._att_sp, state, dt_s) if rate_sp is None else rate_sp
        out = self._pid_out = self.loops["rate"].update(self._rate_sp, state, dt_s)
        motors = self.mixer.mix(out.thrust, out.torque_frd_nm, in_flight=not self.land_detector.landed)
        self.trace[_TORQUE] = out.torque_frd_nm
        return motors

    def _navigate(self, state: VehicleState, dt_s: float) -> None:
        p = self.params
        landed_before = self.land_detector.landed
        landed = self.land_detector.update(state, self._thrust_demand() if self.armed else 0.0, self.hover.value,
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
        self.hover.update(self._thrust_demand(), state, self.armed and not landed, dt_s)
        ctx = self._context()
        self._task_sp = setpoint = self.tasks[self.mode].update(ctx, dt_s)
        self._nav_loops(setpoint, state, dt_s)
        if landed and not self._climb_wanted:
            for slot in LOOP_SLOTS:
                self.loops[slot].reset(state)

    def _nav_loops(self, setpoint: PositionSetpoint | AttitudeSetpoint, state: VehicleState, dt_s: float) -> None:
        """Position and velocity loops (those a flying policy does not replace) on the task's setpoint."""
        self._nav_stale = False
        replaced = self.nn.span.replaced if self.nn is not None and self.nn.flying else ()
        if isinstance(setpoint, PositionSetpoint):
            self.trace[0:3] = setpoint.pos_ned_m
            if "position" in replaced:
                self._vel_sp = None
                self.trace[3:6] = np.nan
                climb_mps = setpoint.vel_ff_ned_mps[2]
            else:
                self._vel_sp = vel_sp = self.loops["position"].update(setpoint, state, dt_s)
                self.trace[3:6] = vel_sp.vel_ned_mps
                if "velocity" not in replaced:
                    self._att_sp = self.loops["velocity"].update(vel_sp, state, dt_s)
                climb_mps = vel_sp.vel_ned_mps[2]
            climb = (setpoint.pos_ned_m[2] < state.pos_ned_m[2] - CLIMB_INTENT_M) or (climb_mps < -0.1)
        else:
            self.trace[0:6] = np.nan
            self._vel_sp = None
            self._att_sp = setpoint
            climb = setpoint.thrust > 0.05
        self._climb_wanted = bool(climb) and self.armed

    def _record(self, motors: np.ndarray) -> None:
        t = self.trace
        t[6:10] = self._att_sp.quat
        t[10] = self._att_sp.thrust
        t[11:14] = self._rate_sp.rate_frd_radps
        t[_MOTOR] = motors
        t[_MODE:_MODE + 4] = (int(self.mode), self.armed, self.land_detector.landed, self.hover.value)
        nn = self.nn
        if nn is None:
            return
        t[_CONTROLLER:_CONTROLLER + 2] = (nn.flying, not nn.flying and self._loops_running())
        if nn.flying:                                   # setpoints the policy replaced were never computed
            first = nn.span.first
            if first == "position":
                t[_SP_VEL] = np.nan
            if first in ("position", "velocity"):
                t[_SP_ATT] = np.nan
            if nn.span.output == "torque_thrust" and first != "rate":
                t[_SP_RATE] = np.nan
            if nn.span.output == "motors":
                t[_SP_RATE] = t[_TORQUE] = np.nan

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
        if self.nn is not None:
            self.nn.reset()                              # a new flight: the policy starts watching afresh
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
        if self.nn is not None and self.nn.flying and not self._mode_allows_policy(mode):
            self._fallback(f"mode {mode.name} not in NN_IN_MODES", Severity.WARNING)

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
        self._nn_state_limits = None                     # read again from the parameters when next needed
        for loop in self.pid_loops.values():
            loop.configure()
        self.mixer.configure()
        if name == "MOT_HOVER_LEARN":
            self.hover.learn = bool(value)

    # ---------------------------------------------------------------- neural policy
    @property
    def controller(self) -> str:
        """Which controller flies: ``"neural"`` while a policy is engaged, else ``"pid"``."""
        return "neural" if self.nn is not None and self.nn.flying else "pid"

    def load_policy(self, policy: Policy | str | os.PathLike, span: str | None = None) -> CommandResult:
        """Load a policy (a :class:`~flightstack.policy.policy.Policy` or a policy file) to run in shadow;
        ``NN_ENABLE`` engages it. Refused, with a STATUSTEXT, for a bad file, another vehicle or span
        (``span``: the one expected, e.g. ``"attitude..rate"``), or while a policy is flying."""
        # imported here, not at the top: torch loads only when a policy does
        from flightstack.policy.neural_controller import NeuralController
        from flightstack.policy.policy import Policy
        from flightstack.policy.policy_file import PolicyFileError, load_policy
        from flightstack.policy.span import parse_span_name
        try:
            if self.nn is not None and self.nn.flying:
                raise PolicyFileError("a policy is flying: set NN_ENABLE 0 first")
            if not isinstance(policy, Policy):
                policy = load_policy(policy, vehicle=self.vehicle_type, span=span)
            elif policy.vehicle != self.vehicle_type:
                raise PolicyFileError(f"policy {policy.name} is for vehicle {policy.vehicle!r}, "
                                      f"this vehicle is {self.vehicle_type!r}")
            elif span is not None and not policy.span.same_slots(*parse_span_name(span)):
                raise PolicyFileError(f"policy {policy.name} spans {policy.span}, expected {span}")
        except (PolicyFileError, ValueError) as exc:
            self.events.emit(self.t_us, Severity.WARNING, f"Policy load refused: {exc}")
            return denied(str(exc))
        self.nn = NeuralController(policy)
        self.nn.reset()
        self._nn_prev = np.zeros(policy.action_size)
        self.events.emit(self.t_us, Severity.INFO, f"Policy {policy.name} loaded: {policy.span} → "
                         f"{policy.span.output} at {policy.rate_hz:g} Hz, in shadow")
        return ACCEPTED

    def _mode_allows_policy(self, mode: CopterMode) -> bool:
        return bool(int(self.params["NN_IN_MODES"]) >> int(mode) & 1)

    def _thrust_demand(self) -> float:
        """Collective thrust commanded (land detector, hover learning): the policy's while it flies."""
        nn = self.nn
        if nn is not None and nn.flying:
            return monitor.collective_thrust(nn.span, nn.action)
        return self._att_sp.thrust

    def _loops_running(self) -> bool:
        return self.armed and not (self.land_detector.landed and not self._climb_wanted)

    def _guard_nn_enable(self, value: float) -> str | None:
        """Refuse ``NN_ENABLE 1`` without a policy, or in flight outside the policy's envelope."""
        if value != 1:
            return None
        why = None
        if self.nn is None:
            why = "no policy loaded"
        elif self._loops_running():
            why = self._engage_blocker(self.state)
        if why:
            self.events.emit(self.t_us, Severity.WARNING, f"NN_ENABLE refused: {why}")
        return why

    def _engage_blocker(self, state: VehicleState) -> str | None:
        nn = self.nn
        if not self._mode_allows_policy(self.mode):
            return f"mode {self.mode.name} not in NN_IN_MODES"
        if nn.timer.overruns >= monitor.OVERRUNS_TO_TRIP:
            return f"inference too slow in shadow ({nn.inference_s * 1e3:.1f} ms)"
        return self._span_input_problem() or self._state_problem(state)

    def _span_input_problem(self) -> str | None:
        first = self.nn.span.first
        if first in ("position", "velocity") and not isinstance(self._task_sp, PositionSetpoint):
            return f"mode {self.mode.name} gives no position setpoint"
        return None

    def _state_problem(self, state: VehicleState) -> str | None:
        nn = self.nn
        task_sp = self._task_sp
        limits = self._nn_state_limits
        if limits is None:
            limits = self._nn_state_limits = monitor.StateLimits.from_params(self.params)
        if nn.span.first in ("attitude", "rate"):
            att_err = monitor.attitude_error_angle_rad(state.quat, self._att_sp.quat)
        else:
            att_err = monitor.tilt_excess_rad(state.quat, limits.tilt_max_rad)
        pos_err = task_sp.pos_ned_m - state.pos_ned_m if isinstance(task_sp, PositionSetpoint) else None
        valid = state.valid and self.estimator.healthy
        return monitor.check_state(valid, att_err, state.rate_frd_radps, pos_err, limits)

    def _fly_with_policy(self, state: VehicleState, dt_s: float) -> np.ndarray:
        nn = self.nn
        if nn.flying and self.params["NN_ENABLE"] != 1:
            self._disengage(state)
        elif not nn.flying and self.params["NN_ENABLE"] == 1:
            why = self._engage_blocker(state)
            if why:
                self.events.emit(self.t_us, Severity.WARNING, f"NN not engaged: {why}")
                self._clear_nn_enable()
            else:
                self._engage(state)
        rate_sp = None
        if nn.flying:
            motors = self._policy_step(state, dt_s)
            if motors is not None:
                return motors
            if nn.span.first == "rate":
                rate_sp = self._rate_sp                  # the attitude loop above the span ran this step
        if self._nav_stale:
            self._nav_loops(self._task_sp, state, self._nav_dt_s)
        motors = self._pid_inner(state, dt_s, rate_sp)
        self._shadow(state)
        self._store_pid_command(motors)
        return motors

    def _store_pid_command(self, motors: np.ndarray) -> None:
        """The PID's command of this step at the policy's output level into ``_nn_prev`` (the policy's
        "previous action" in shadow); written in place, as it runs every step."""
        prev, out = self._nn_prev, self.nn.span.output
        if out == "torque_thrust":
            prev[:3] = self._pid_out.torque_frd_nm
            prev[3] = self._pid_out.thrust
        elif out == "rate_setpoint":
            prev[:3] = self._rate_sp.rate_frd_radps
            prev[3] = self._rate_sp.thrust
        else:
            prev[:] = motors

    def _span_input(self):
        return {"position": self._task_sp, "velocity": self._vel_sp, "attitude": self._att_sp,
                "rate": self._rate_sp}[self.nn.span.first]

    def _shadow(self, state: VehicleState) -> None:
        """Feed the policy the setpoint the PID cascade gives its first slot; its action is only logged."""
        nn = self.nn
        if not nn.due(self.t_us):
            return
        setpoint = self._span_input()
        if not isinstance(setpoint, nn.policy.builder.setpoint_type):
            nn.obs[:] = np.nan
            nn.action[:] = np.nan
            return
        try:
            nn.run(self.t_us, state, setpoint, self._nn_prev)
        except Exception:                # noqa: BLE001 — a policy that raises in shadow is only not run
            nn.action[:] = np.nan
            return
        nn.timer.check(nn.inference_s, self._time_budget_s())

    def _time_budget_s(self) -> float:
        return self.params["NN_TIME_BUDGET"] * self.nn.period_us * 1e-6

    def _engage(self, state: VehicleState) -> None:
        nn = self.nn
        nn.flying = True
        nn.schedule_now()
        nn.timer.reset()
        for slot in nn.span.below:
            self.loops[slot].reset(state)
        self.events.emit(self.t_us, Severity.INFO, f"Controller: neural {nn.policy.name}")

    def _disengage(self, state: VehicleState) -> None:
        """Hand the cascade back to PID: the loops the policy replaced and those below it start afresh."""
        nn = self.nn
        nn.flying = False
        for slot in (*nn.span.replaced, *nn.span.below):
            self.loops[slot].reset(state)
        self._nav_stale = nn.span.first in ("position", "velocity")
        self.events.emit(self.t_us, Severity.INFO, "Controller: PID")

    def _fallback(self, reason: str, severity: Severity = Severity.CRITICAL) -> None:
        self.events.emit(self.t_us, severity, f"NN fallback: {reason}")
        self._disengage(self.state)
        self._clear_nn_enable()

    def _clear_nn_enable(self) -> None:
        try:
            self.params.set("NN_ENABLE", 0)
        except OSError:                  # the value is set; only saving the parameter file failed
            pass

    def _policy_step(self, state: VehicleState, dt_s: float) -> np.ndarray | None:
        """One control step flown by the policy; None when the monitor hands this step to PID."""
        nn = self.nn
        span = nn.span
        why = self._span_input_problem()
        if why is None and span.first == "rate":
            self._rate_sp = self.loops["attitude"].update(self._att_sp, state, dt_s)
        if why is None and nn.due(self.t_us):
            try:
                action = nn.run(self.t_us, state, self._span_input(), self._nn_prev)
            except Exception as exc:     # noqa: BLE001 — any failure of the policy is a fallback
                nn.action[:] = np.nan
                why = f"policy raised {type(exc).__name__}: {exc}"
            else:
                why = (monitor.check_action(span, action, monitor.action_limits(self.params, span, self.hover.value))
                       or nn.timer.check(nn.inference_s, self._time_budget_s()))
        why = why or self._state_problem(state)
        if why:
            self._fallback(why)
            return None
        action = nn.action
        if span.output == "motors":
            motors = action.copy()
        else:
            thrust, vec = float(action[3]), action[:3].copy()
            if span.output == "rate_setpoint":
                self._rate_sp = RateSetpoint(vec, thrust)
                out = self.loops["rate"].update(self._rate_sp, state, dt_s)
                thrust, vec = out.thrust, out.torque_frd_nm
            motors = self.mixer.mix(thrust, vec, in_flight=not self.land_detector.landed)
            self.trace[_TORQUE] = vec
        self._nn_prev[:] = action
        return motors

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
