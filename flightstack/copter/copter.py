"""The multicopter: modes, flight tasks, the PID cascade, the mixer, land detection (and neural spans,
:mod:`flightstack.copter.policy_spans`).

Per cycle, after the shared part (:class:`flightstack.autopilot.Autopilot`): [at the navigation rate: land
detector, hover-thrust learning, the mode's flight task, position and velocity loops] → attitude loop →
rate loop → mixer. Every loop sits in a slot of :attr:`Copter.loops` behind the
:class:`~flightstack.control.loop.ControlLoop` interface and can be replaced in flight.

A neural policy replaces a span of the cascade (:mod:`flightstack.copter.policy_spans`).
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import TYPE_CHECKING

import numpy as np

from flightstack.actuator_command import ActuatorCommand
from flightstack.autopilot import Autopilot
from flightstack.command_result import ACCEPTED, CommandResult, denied, rejected
from flightstack.commander.telemetry_view import NavOutput, OutputChannel, PositionTarget
from flightstack.control.loop import LOOP_SLOTS
from flightstack.copter.control.attitude import AttitudeP
from flightstack.copter.control.hover_thrust import HoverThrustEstimator
from flightstack.copter.control.mixer import QuadMixer
from flightstack.copter.control.motor_failure import MotorFailureDetector
from flightstack.copter.control.position import PositionP
from flightstack.copter.control.reduced_attitude import ReducedAttitude
from flightstack.copter.control.rate import RatePid
from flightstack.copter.control.setpoints import (AttitudeSetpoint, PositionSetpoint, RateSetpoint,
                                                  TorqueThrustSetpoint, VelocitySetpoint)
from flightstack.copter.control.velocity import VelocityPid
from flightstack.copter.crash_check import CrashCheck
from flightstack.copter.land_detector import LandDetector
from flightstack.copter.modes import COPTER_MODES, CopterMode
from flightstack.copter.navigation.auto import AutoTask
from flightstack.copter.navigation.guided import GuidedTask
from flightstack.copter.navigation.land import LandTask
from flightstack.copter.navigation.pilot_modes import AltHoldTask, LoiterTask, StabilizeTask
from flightstack.copter.navigation.rtl import RtlPhase, RtlTask
from flightstack.copter.navigation.task import TaskContext
from flightstack.copter.policy_spans import PolicySpans
from flightstack.copter.trace import (CONTROLLER, MODE, MOTOR, SP_ATT, SP_POS, SP_QUAT, SP_RATE, SP_THRUST,
                                      SP_VEL, TORQUE, TRACE_COLUMNS)
from flightstack.estimation.estimator import Estimator
from flightstack.events import Severity
from flightstack.frames import quat_rotate, quat_to_euler
from flightstack.navigation.mission import COPTER_MISSION_COMMANDS
from flightstack.params import ParamStore
from flightstack.policy import safety_monitor as monitor
from flightstack.sensor_sample import SensorSample
from flightstack.vehicle_state import VehicleState

if TYPE_CHECKING:
    from flightstack.policy.neural_controller import NeuralController

CLIMB_INTENT_M = 0.2

#: output channel k drives motor MOTOR_OF_CHANNEL[k]: ArduCopter's plus-frame numbering (motor 1 right,
#: 2 left, 3 front, 4 back) over the mixer's (0 front, 1 right, 2 back, 3 left)
MOTOR_OF_CHANNEL = (1, 3, 0, 2)


class Copter(PolicySpans, Autopilot):
    vehicle_type = "quad"
    mode_table = COPTER_MODES
    mission_commands = COPTER_MISSION_COMMANDS
    loop_slots = LOOP_SLOTS
    trace_columns = TRACE_COLUMNS

    def __init__(self, params: ParamStore, estimator: Estimator):
        super().__init__(params, estimator, CopterMode.STABILIZE)
        self.hover = HoverThrustEstimator(params["MOT_THST_HOVER"], learn=bool(params["MOT_HOVER_LEARN"]))
        self.pid_loops = {
            "position": PositionP(params), "velocity": VelocityPid(params, self.hover),
            "attitude": AttitudeP(params), "rate": RatePid(params)}
        self.loops = dict(self.pid_loops)
        self.mixer = QuadMixer(params)
        self.motor_failure = MotorFailureDetector(params)
        self._two_rotor: ReducedAttitude | None = None   # flying on one arm after a motor failure
        self._watching_motors = bool(params["FD_ACT_EN"])
        self.land_detector = LandDetector()
        self.crash_check = CrashCheck()
        self._position_reset_seen = estimator.position_reset_ned_m
        self.tasks = {
            CopterMode.STABILIZE: StabilizeTask(), CopterMode.ALT_HOLD: AltHoldTask(),
            CopterMode.LOITER: LoiterTask(), CopterMode.GUIDED: GuidedTask(),
            CopterMode.LAND: LandTask(), CopterMode.RTL: RtlTask(),
            CopterMode.AUTO: AutoTask(self.missions, lambda: self.estimator.origin, self.set_home)}
        self.trace[:3] = np.nan
        self._att_sp = AttitudeSetpoint(self.state.quat.copy(), 0.0)
        self._rate_sp = RateSetpoint(np.zeros(3), 0.0)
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

    # ---------------------------------------------------------------- vehicle hooks
    @property
    def landed(self) -> bool:
        return self.land_detector.landed

    @property
    def landing(self) -> bool:
        return self.mode == CopterMode.LAND or (
            self.mode == CopterMode.RTL and self.tasks[CopterMode.RTL].phase is RtlPhase.LAND)

    @property
    def _disarms_on_touchdown(self) -> bool:
        return self.mode in (CopterMode.LAND, CopterMode.RTL) or (
            self.mode == CopterMode.AUTO and self.tasks[CopterMode.AUTO].landing)

    def _failsafe_mode(self, action: int) -> IntEnum:
        return CopterMode.RTL if action == 2 and self.estimator.position_valid else CopterMode.LAND

    def _on_arm(self) -> None:
        self.land_detector.reset_on_ground(self.state)
        self.motor_failure.reset()
        self._two_rotor = None
        for slot in LOOP_SLOTS:
            self.loops[slot].reset(self.state)
        if self.nn is not None:
            self.nn.reset()                              # a new flight: the policy starts watching afresh

    def _on_mode_entered(self, mode: IntEnum) -> None:
        if self.nn is not None and self.nn.flying and not self._mode_allows_policy(mode):
            self._fallback(f"mode {mode.name} not in NN_IN_MODES", Severity.WARNING)

    # ---------------------------------------------------------------- what the controllers report
    @property
    def throttle(self) -> float:
        return float(self.trace[SP_THRUST])

    def output_channels(self) -> list[OutputChannel]:
        motors = self.trace[MOTOR]
        return [OutputChannel(float(motors[i])) for i in MOTOR_OF_CHANNEL]

    def _attitude_target(self) -> np.ndarray | None:
        q_sp = self.trace[SP_QUAT]
        return q_sp if np.all(np.isfinite(q_sp)) else None

    def nav_output(self) -> NavOutput:
        q_sp = self._attitude_target()
        roll, pitch, yaw = quat_to_euler(q_sp) if q_sp is not None else (0.0, 0.0, 0.0)
        out = NavOutput(roll, pitch, yaw)
        target, pos = self.trace[SP_POS], self.state.pos_ned_m
        if np.all(np.isfinite(target)):
            d = target - pos
            out.wp_dist_m = math.hypot(d[0], d[1])
            out.target_bearing_rad = math.atan2(d[1], d[0]) if out.wp_dist_m > 0.1 else 0.0
            out.alt_error_m = float(pos[2] - target[2])
        return out

    def position_target(self) -> PositionTarget | None:
        pos, vel = self.trace[SP_POS], self.trace[SP_VEL]
        if not (np.isfinite(pos).any() or np.isfinite(vel).any()):
            return None
        q_sp = self._attitude_target()
        return PositionTarget(pos.copy(), vel.copy(), quat_to_euler(q_sp)[2] if q_sp is not None else None)

    def _context(self) -> TaskContext:
        return TaskContext(self.t_us, self.state, self.params, self.home_ned_m, self.pilot,
                           self.land_detector.landed, self.hover.value, self.return_point_ned_m,
                           self.estimator.position_valid)

    # ---------------------------------------------------------------- the control cycle
    def _control(self, sample: SensorSample, state: VehicleState, dt_s: float) -> ActuatorCommand:
        if not self.armed or (self.land_detector.landed and not self._climb_wanted):
            if self.nn is not None and self.nn.flying:
                self._disengage(state)                   # on the ground: a standing NN_ENABLE 1 re-engages
            if not self.armed:
                motors = np.zeros(4)
            else:
                motors = self.mixer.idle()
                self._rate_sp = RateSetpoint(np.zeros(3), 0.0)
        elif self._two_rotor is not None:
            motors = self._fly_two_rotors(state, dt_s)
        elif self.nn is None:
            motors = self._pid_inner(state, dt_s)
        else:
            motors = self._fly_with_policy(state, dt_s)
        if self.armed and self._watching_motors:
            self._watch_motors(motors, state, dt_s)
        self._record(motors)
        return ActuatorCommand(sample.t_us, self.armed, motors)

    def _pid_inner(self, state: VehicleState, dt_s: float, rate_sp: RateSetpoint | None = None) -> np.ndarray:
        """The 400 Hz PID part of the cascade: attitude → rate → mixer (from ``rate_sp`` when the attitude
        loop has already run this step)."""
        self._rate_sp = self.loops["attitude"].update(self._att_sp, state, dt_s) if rate_sp is None else rate_sp
        out = self._pid_out = self.loops["rate"].update(self._rate_sp, state, dt_s)
        motors = self.mixer.mix(out.thrust, out.torque_frd_nm, in_flight=not self.land_detector.landed)
        self.trace[TORQUE] = out.torque_frd_nm
        return motors

    def _watch_motors(self, motors: np.ndarray, state: VehicleState, dt_s: float) -> None:
        """Motor-failure detection; on a failure, fly on the remaining arm and LAND."""
        hover_n = self.hover.value * 4.0 * self.params["MOT_THST_MAX_N"]
        failed = self.motor_failure.update(motors, state, hover_n, not self.land_detector.landed, dt_s)
        if failed is None:
            return
        self._two_rotor = ReducedAttitude(self.params, failed)
        self.events.emit(self.t_us, Severity.CRITICAL, f"Motor {failed + 1} failed: descending, yaw spinning")
        if self.mode != CopterMode.LAND:
            self._enter_mode(CopterMode.LAND, "motor failure")

    def _fly_two_rotors(self, state: VehicleState, dt_s: float) -> np.ndarray:
        """The thrust vector the outer loops ask for, flown on one arm's rotors with yaw left free."""
        sp = self._att_sp
        thrust_dir_ned = quat_rotate(sp.quat, np.array([0.0, 0.0, -1.0]))
        thrust_n = sp.thrust * 4.0 * self.params["MOT_THST_MAX_N"]
        self._rate_sp = RateSetpoint(np.full(3, np.nan), sp.thrust)
        self.trace[TORQUE] = np.nan
        return self._two_rotor.update(thrust_dir_ned, thrust_n, state.quat, state.rate_frd_radps, dt_s)

    def _detect_landed(self, state: VehicleState, dt_s: float) -> bool:
        return self.land_detector.update(state, self._thrust_demand() if self.armed else 0.0, self.hover.value,
                                         self.armed, self.params["LAND_DET_TIME"], dt_s,
                                         horizontal_valid=self.estimator.position_valid)

    def _check_crash(self, state: VehicleState, dt_s: float) -> None:
        """FS_CRASH_CHECK, while the PID attitude loop holds a setpoint (not on two rotors, whose yaw spins)."""
        q_sp = self._attitude_target()
        if (not self.armed or self.land_detector.landed or self._two_rotor is not None or q_sp is None
                or not self.params["FS_CRASH_CHECK"]):
            self.crash_check.reset()
            return
        if self.crash_check.update(q_sp, state.quat, state.accel_ned_mps2, dt_s):
            self.events.emit(self.t_us, Severity.CRITICAL, f"Crash: Disarming: attitude "
                             f"{self.crash_check.error_deg:.0f}° from its setpoint, not moving")
            self.disarm(force=True, reason="crash")
            self.crash_check.reset()

    def _follow_position_reset(self) -> None:
        """Move the active task's estimate-taken targets by the estimator's position resets since the last cycle."""
        reset = self.estimator.position_reset_ned_m
        if reset == self._position_reset_seen:
            return
        delta = np.subtract(reset, self._position_reset_seen)
        self._position_reset_seen = reset
        shift = getattr(self.tasks[self.mode], "shift", None)
        if shift is not None:
            shift(delta)

    def _fly_task(self, state: VehicleState, dt_s: float) -> None:
        self._check_crash(state, dt_s)
        self._follow_position_reset()
        landed = self.land_detector.landed
        self.hover.update(self._thrust_demand(), state, self.armed and not landed, dt_s)
        self._task_sp = setpoint = self.tasks[self.mode].update(self._context(), dt_s)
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
        t[MOTOR] = motors
        t[MODE:MODE + 4] = (int(self.mode), self.armed, self.land_detector.landed, self.hover.value)
        nn = self.nn
        if nn is None:
            return
        t[CONTROLLER:CONTROLLER + 2] = (nn.flying, not nn.flying and self._loops_running())
        if nn.flying:                                   # setpoints the policy replaced were never computed
            first = nn.span.first
            if first == "position":
                t[SP_VEL] = np.nan
            if first in ("position", "velocity"):
                t[SP_ATT] = np.nan
            if nn.span.output == "torque_thrust" and first != "rate":
                t[SP_RATE] = np.nan
            if nn.span.output == "motors":
                t[SP_RATE] = t[TORQUE] = np.nan

    # ---------------------------------------------------------------- commands (GUIDED)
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

    def land(self) -> CommandResult:
        return self.set_mode(CopterMode.LAND)

    # ---------------------------------------------------------------- loops
    def _on_param_change(self, name: str, value: float) -> None:
        self._nn_state_limits = None                     # read again from the parameters when next needed
        for loop in self.pid_loops.values():
            loop.configure()
        self.mixer.configure()
        if name == "MOT_HOVER_LEARN":
            self.hover.learn = bool(value)
        self._watching_motors = bool(self.params["FD_ACT_EN"])
