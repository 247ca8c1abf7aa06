"""The copter's neural-policy spans: loading a policy, shadow runs, engagement, the safety monitor's checks
and the fallback to PID — methods of :class:`flightstack.copter.copter.Copter` kept in their own file (as
ArduPilot spreads one vehicle class over files), reading the cascade's state (``loops``, ``mixer``, the
setpoints) that ``Copter`` owns.

A policy (:meth:`PolicySpans.load_policy`) replaces a *span* of the cascade (:mod:`flightstack.policy.span`):
the PID loops above the span feed it, it runs at its own rate holding its action in between, and the PID
loops / mixer below the span take its output. Loaded but not engaged it runs in shadow (fed, logged, not
applied). ``NN_ENABLE`` engages it; the safety monitor (:mod:`flightstack.policy.safety_monitor`), a mode
change to a mode outside ``NN_IN_MODES`` or a failsafe disengage it, and the step in which that happens is
already flown by PID.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

import numpy as np

from flightstack.command_result import ACCEPTED, CommandResult, denied
from flightstack.copter.control.setpoints import PositionSetpoint, RateSetpoint
from flightstack.copter.modes import CopterMode
from flightstack.copter.trace import TORQUE
from flightstack.events import Severity
from flightstack.policy import safety_monitor as monitor
from flightstack.vehicle_state import VehicleState

if TYPE_CHECKING:
    from flightstack.policy.policy import Policy


class PolicySpans:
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

    def _flown_input(self, state: VehicleState):
        """The span's input while the policy flies: a position setpoint moved by the trim."""
        sp, nn = self._span_input(), self.nn
        if nn.trim is None:
            return sp
        return nn.trim.update(sp, state, self.params["NN_POS_I"], self.params["NN_POS_IMAX"], 1.0 / nn.policy.rate_hz)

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
                action = nn.run(self.t_us, state, self._flown_input(state), self._nn_prev)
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
            self.trace[TORQUE] = vec
        self._nn_prev[:] = action
        return motors
