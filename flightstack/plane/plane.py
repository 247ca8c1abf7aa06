"""The fixed wing: ArduPlane's modes, L1 guidance, TECS and attitude loops to surfaces, land detection.

At the navigation rate (after the shared part, :class:`flightstack.autopilot.Autopilot`): land detector →
the mode's flight task (a :class:`~flightstack.plane.navigation.demand.PlaneDemand`) → L1 guidance (path →
bank) and TECS (height, airspeed → pitch, throttle). Every cycle: the attitude loop (bank, pitch →
aileron, elevator, rudder) or, on the runway, wings level with the rudder and nose wheel holding the
heading, at ATTITUDE_RATE_HZ. Each loop sits in a slot of :attr:`Plane.loops` behind the
:class:`~flightstack.control.loop.ControlLoop` interface (``navigation``, ``energy``, ``attitude``).

Outputs: ``motor[0]`` throttle 0 … 1, ``servo`` (aileron, elevator, rudder) −1 … 1, + = positive body
moment; ArduPlane's output channels 1–4 are aileron, elevator, throttle, rudder.
"""

from __future__ import annotations

import math
from enum import IntEnum

import numpy as np

from flightstack.actuator_command import ActuatorCommand
from flightstack.autopilot import Autopilot
from flightstack.command_result import ACCEPTED, CommandResult, denied, rejected
from flightstack.commander.telemetry_view import NavOutput, OutputChannel, PositionTarget
from flightstack.estimation.estimator import Estimator
from flightstack.events import Severity
from flightstack.frames import quat_to_euler, wrap_pi
from flightstack.navigation.mission import DO_COMMANDS, NAV_COMMANDS
from flightstack.params import ParamStore
from flightstack.plane.control.attitude import PlaneAttitudeControl, PlaneAttitudeGains, lateral_specific_force_mps2
from flightstack.plane.control.l1 import L1Gains, L1Guidance
from flightstack.plane.control.setpoints import LateralDemand, PlaneAttitudeSetpoint, SurfaceCommand
from flightstack.plane.control.tecs import Tecs, TecsGains
from flightstack.plane.land_detector import PlaneLandDetector
from flightstack.plane.modes import PLANE_MODES, PlaneMode
from flightstack.plane.navigation.auto import PlaneAutoTask
from flightstack.plane.navigation.demand import PlaneDemand, PlaneTaskContext
from flightstack.plane.navigation.loiter import GuidedTask, LoiterTask
from flightstack.plane.navigation.pilot_modes import CruiseTask, FbwbTask, ManualTask, StabilizeTask
from flightstack.plane.navigation.rtl import RtlTask
from flightstack.plane.navigation.runway import Runway
from flightstack.plane.navigation.takeoff import TakeoffTask
from flightstack.plane.policy_span import PlanePolicySpan
from flightstack.sensor_sample import SensorSample
from flightstack.vehicle_state import VehicleState

PLANE_LOOP_SLOTS = ("navigation", "energy", "attitude")
ATTITUDE_RATE_HZ = 100         # the attitude loop's rate (ArduPlane's runs at its 50 Hz main loop rate);
                               # the surfaces hold in between — a servo moves 0.25° in 2.5 ms anyway
MIN_TARGET_HEIGHT_M = 30.0     # GUIDED targets below this height above home are raised to it

#: columns of :attr:`Plane.trace`
PLANE_TRACE_COLUMNS = (
    ["sp_roll_rad", "sp_pitch_rad", "sp_throttle", "sp_height_m", "sp_airspeed_mps",
     "nav_xtrack_m", "nav_bearing_rad", "nav_target_bearing_rad", "nav_wp_dist_m", "est_airspeed_mps",
     "out_aileron", "out_elevator", "out_rudder", "out_throttle", "mode", "armed", "landed", "controller",
     "est_lat_force_mps2"])
_SP = slice(0, 5)
_NAV = slice(5, 9)
_OUT = slice(10, 14)                  # out_aileron … out_throttle; _control writes 9 … 18 one by one


class Plane(PlanePolicySpan, Autopilot):
    vehicle_type = "plane"
    mode_table = PLANE_MODES
    mission_commands = NAV_COMMANDS | DO_COMMANDS
    trace_columns = PLANE_TRACE_COLUMNS
    loop_slots = PLANE_LOOP_SLOTS

    def __init__(self, params: ParamStore, estimator: Estimator):
        super().__init__(params, estimator, PlaneMode.MANUAL)
        self.pid_loops = {
            "navigation": L1Guidance(L1Gains.from_params(params)), "energy": Tecs(TecsGains.from_params(params)),
            "attitude": PlaneAttitudeControl(PlaneAttitudeGains.from_params(params))}
        self.loops = dict(self.pid_loops)
        self.land_detector = PlaneLandDetector()
        self.tasks = {
            PlaneMode.MANUAL: ManualTask(), PlaneMode.STABILIZE: StabilizeTask(), PlaneMode.FBWA: StabilizeTask(),
            PlaneMode.FBWB: FbwbTask(), PlaneMode.CRUISE: CruiseTask(), PlaneMode.CIRCLE: LoiterTask(),
            PlaneMode.LOITER: LoiterTask(), PlaneMode.GUIDED: GuidedTask(), PlaneMode.RTL: RtlTask(),
            PlaneMode.TAKEOFF: TakeoffTask(self._inform),
            PlaneMode.AUTO: PlaneAutoTask(self.missions, lambda: self.estimator.origin, self.set_home,
                                          lambda: self.runway, self._warn, self._inform)}
        self.runway: Runway | None = None          # where the last take-off from the ground started
        self.demand = PlaneDemand()
        self.lateral: LateralDemand | None = None
        self._att_sp = PlaneAttitudeSetpoint(0.0, 0.0, 0.0)
        self._energy_on = False
        self._surfaces = SurfaceCommand(0.0, 0.0, 0.0, 0.0)
        self._motor, self._servo = np.zeros(1), np.zeros(3)    # the command's arrays, written in place
        self._last_attitude_us: int | None = None
        params.on_change(self._on_param_change)
        params.set("NN_ENABLE", 0, persist=False)        # always boots on PID, whatever the file says
        params.guard("NN_ENABLE", self._guard_nn_enable)

    # ---------------------------------------------------------------- vehicle hooks
    @property
    def landed(self) -> bool:
        return self.land_detector.landed

    @property
    def landing(self) -> bool:
        return self.mode == PlaneMode.AUTO and self.auto.landing

    @property
    def _disarms_on_touchdown(self) -> bool:
        """Landed (the roll-out has stopped) at the end of a mission's landing."""
        return self.landing

    def _failsafe_mode(self, action: int) -> IntEnum:
        return PlaneMode.RTL if self.estimator.position_valid else PlaneMode.CIRCLE

    def _warn(self, text: str) -> None:
        self.events.emit(self.t_us, Severity.WARNING, text)

    def _inform(self, text: str) -> None:
        self.events.emit(self.t_us, Severity.INFO, text)

    def _on_arm(self) -> None:
        if self.land_detector.landed:
            p = self.params
            self.runway = Runway((float(self.home_ned_m[0]), float(self.home_ned_m[1])),
                                 quat_to_euler(self.state.quat)[2], p["LAND_RWY_LEN"], p["LAND_RWY_WIDTH"])
        self.land_detector.reset_on_ground()
        for loop in self.loops.values():
            loop.reset(self.state)

    def _context(self) -> PlaneTaskContext:
        return PlaneTaskContext(self.t_us, self.state, self.params, self.home_ned_m, self.pilot,
                                self.land_detector.landed, self.land_detector.jolted(self.t_us),
                                self.return_point_ned_m)

    def _on_param_change(self, name: str, value: float) -> None:
        if name in L1Gains.param_names():
            self.pid_loops["navigation"].gains = L1Gains.from_params(self.params)
        elif name in TecsGains.param_names():
            self.pid_loops["energy"].gains = TecsGains.from_params(self.params)
        elif name in PlaneAttitudeGains.param_names():
            self.pid_loops["attitude"].gains = PlaneAttitudeGains.from_params(self.params)

    # ---------------------------------------------------------------- navigation rate
    def _detect_landed(self, state: VehicleState, dt_s: float) -> bool:
        return self.land_detector.update(state, float(self.home_ned_m[2]), self.params["LAND_DET_TIME"], dt_s)

    def _fly_task(self, state: VehicleState, dt_s: float) -> None:
        demand = self.demand = self.tasks[self.mode].update(self._context(), dt_s)
        roll, pitch, throttle = demand.roll_rad, demand.pitch_rad, demand.throttle
        self.lateral = None
        if demand.path is not None:
            self.lateral = self.loops["navigation"].update(demand.path, state, dt_s)
            roll = self.lateral.roll_rad
        if demand.energy is not None:
            if not self._energy_on:
                self.loops["energy"].reset(state)
            pitch, throttle = self.loops["energy"].update(demand.energy, state, dt_s)
            pitch = max(pitch, demand.pitch_min_rad)
        self._energy_on = demand.energy is not None
        if demand.ground:
            roll = 0.0
        self._att_sp = PlaneAttitudeSetpoint(roll, pitch, throttle)
        self._climb_wanted = self.armed and (throttle > 0.05 or demand.energy is not None or demand.launch)
        t = self.trace
        energy = demand.energy
        t[_SP] = (roll, pitch, throttle, energy.height_m if energy else math.nan,
                  energy.airspeed_mps if energy else math.nan)
        lat = self.lateral
        t[_NAV] = ((lat.crosstrack_m, lat.nav_bearing_rad, lat.target_bearing_rad, lat.wp_distance_m)
                   if lat is not None else math.nan)

    # ---------------------------------------------------------------- every cycle
    def _control(self, sample: SensorSample, state: VehicleState, dt_s: float) -> ActuatorCommand:
        demand = self.demand
        self.land_detector.sense(sample.imu.accel_mps2, sample.t_us)
        if not self.armed:
            out = SurfaceCommand(0.0, 0.0, 0.0, 0.0)
        elif demand.manual is not None:
            out = demand.manual
        elif self._last_attitude_us is None or sample.t_us - self._last_attitude_us >= 1e6 / ATTITUDE_RATE_HZ - 1:
            period_s = 1.0 / ATTITUDE_RATE_HZ if self._last_attitude_us is None else min(
                (sample.t_us - self._last_attitude_us) * 1e-6, 2.0 / ATTITUDE_RATE_HZ)   # not a gap's length
            self._last_attitude_us = sample.t_us
            if self.nn is not None:
                self._gate_policy()
            out = self.loops["attitude"].update(self._att_sp, state, period_s)
            self.trace[18] = lateral_specific_force_mps2(state)  # the slip input, which the log lacks else
            if demand.ground:
                out = SurfaceCommand(out.aileron, out.elevator, self._ground_steer(state, demand.heading_rad),
                                     out.throttle)
            self._surfaces = out
        else:
            out = self._surfaces
        # the hot path: Python floats into arrays held from the start (np.clip and new arrays cost µs)
        motor, servo, t = self._motor, self._servo, self.trace
        motor[0] = t[13] = min(1.0, max(0.0, out.throttle)) if self.armed else 0.0
        servo[0] = t[10] = min(1.0, max(-1.0, out.aileron))
        servo[1] = t[11] = min(1.0, max(-1.0, out.elevator))
        servo[2] = t[12] = min(1.0, max(-1.0, out.rudder))
        t[9] = state.airspeed_mps
        t[14], t[15], t[16] = int(self.mode), self.armed, self.land_detector.landed
        t[17] = self.nn is not None and self.nn.flying          # 1: a policy flies the surfaces
        return ActuatorCommand(sample.t_us, self.armed, motor, servo)

    def _ground_steer(self, state: VehicleState, heading_rad: float) -> float:
        """Rudder (and nose wheel) holding ``heading_rad`` on the runway."""
        err = wrap_pi(heading_rad - quat_to_euler(state.quat)[2])
        p = self.params
        return float(np.clip(p["STEER2SRV_P"] * err - p["STEER2SRV_D"] * state.rate_frd_radps[2], -1.0, 1.0))

    # ---------------------------------------------------------------- what the controllers report
    @property
    def throttle(self) -> float:
        return float(self.trace[_OUT][3])

    def output_channels(self) -> list[OutputChannel]:
        ail, ele, rud, thr = self.trace[_OUT]
        return [OutputChannel(float(ail), True), OutputChannel(float(ele), True), OutputChannel(float(thr)),
                OutputChannel(float(rud), True)]

    def nav_output(self) -> NavOutput:
        t = self.trace
        out = NavOutput(float(t[0]), float(t[1]))
        lat = self.lateral
        if lat is not None:
            out.nav_bearing_rad, out.target_bearing_rad = lat.nav_bearing_rad, lat.target_bearing_rad
            out.wp_dist_m, out.xtrack_error_m = lat.wp_distance_m, lat.crosstrack_m
        energy = self.demand.energy
        if energy is not None:
            out.alt_error_m = energy.height_m + float(self.state.pos_ned_m[2])
            if math.isfinite(self.state.airspeed_mps):
                out.aspd_error_mps = energy.airspeed_mps - self.state.airspeed_mps
        return out

    def position_target(self) -> PositionTarget | None:
        return None

    # ---------------------------------------------------------------- commands
    def takeoff(self, height_m: float) -> CommandResult:
        """MAV_CMD_NAV_TAKEOFF outside a mission: TAKEOFF mode to ``height_m`` above here."""
        if not self.armed:
            return denied("takeoff requires the vehicle to be armed")
        if not self.land_detector.landed:
            return rejected("already flying")
        if not 5.0 <= height_m <= 1000 or not math.isfinite(height_m):
            return denied(f"takeoff height {height_m} m out of range (5 … 1000)")
        self.params.set("TKOFF_ALT", height_m, persist=False)
        result = self.set_mode(PlaneMode.TAKEOFF)
        if result.ok:
            self.events.emit(self.t_us, Severity.INFO, f"Takeoff to {height_m:.1f} m")
        return result

    def goto(self, pos_ned_m: np.ndarray, speed_mps: float | None = None, yaw_rad: float | None = None) -> CommandResult:
        """GUIDED: circle ``pos_ned_m`` (DO_REPOSITION, SET_POSITION_TARGET_GLOBAL_INT); a target below
        MIN_TARGET_HEIGHT_M above home is raised to it, with a STATUSTEXT."""
        if self.mode != PlaneMode.GUIDED:
            return denied("requires GUIDED mode")
        pos = np.asarray(pos_ned_m, float)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            return denied("target position must be three finite numbers")
        if self.land_detector.landed:
            return rejected("vehicle is on the ground: take off first")
        height = -float(pos[2])
        floor = -float(self.home_ned_m[2]) + MIN_TARGET_HEIGHT_M
        if height < floor:
            self.events.emit(self.t_us, Severity.WARNING,
                             f"Target altitude raised to {MIN_TARGET_HEIGHT_M:.0f} m above home")
            height = floor
        airspeed = None
        if speed_mps is not None:
            airspeed = self._clamp_airspeed(speed_mps)
        self.tasks[PlaneMode.GUIDED].goto((float(pos[0]), float(pos[1])), height, airspeed)
        return ACCEPTED

    def set_speed(self, speed_mps: float) -> CommandResult:
        """DO_CHANGE_SPEED: the cruise airspeed, clamped to AIRSPEED_MIN … AIRSPEED_MAX."""
        if not math.isfinite(speed_mps) or speed_mps <= 0:
            return denied("speed out of range")
        self.params.set("TRIM_ARSPD_CM", self._clamp_airspeed(speed_mps) * 100.0, persist=False)
        return ACCEPTED

    def _clamp_airspeed(self, speed_mps: float) -> float:
        lo, hi = self.params["AIRSPEED_MIN"], self.params["AIRSPEED_MAX"]
        if not lo <= speed_mps <= hi:
            self.events.emit(self.t_us, Severity.WARNING,
                             f"Airspeed {speed_mps:.1f} m/s clamped to {lo:.0f}-{hi:.0f} m/s")
        return min(hi, max(lo, speed_mps))
