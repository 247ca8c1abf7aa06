"""The fixed wing's neural-policy span: loading an ``attitude..surfaces`` policy into the attitude slot,
engagement and the hand-back to PID — methods of :class:`flightstack.plane.plane.Plane` in their own file,
as :mod:`flightstack.copter.policy_spans` is for the copter.

A loaded policy runs in shadow in the attitude slot (:class:`~flightstack.plane.control.attitude_policy.
PlaneAttitudePolicy`, the PID loop inside it). It flies while ``NN_ENABLE`` is 1, the mode is in
``NN_IN_MODES`` and the plane is airborne (not landed, not on its take-off or landing roll, where the rudder
steers on the ground); the ground phases are PID's. A safety-monitor fallback sets ``NN_ENABLE`` back to 0;
``NN_ENABLE 1`` without a policy is refused.
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

from flightstack.command_result import ACCEPTED, CommandResult, denied
from flightstack.events import Severity

if TYPE_CHECKING:
    from flightstack.policy.policy import Policy

PLANE_SPAN = "attitude..surfaces"


class PlanePolicySpan:
    def load_policy(self, policy: Policy | str | os.PathLike, span: str | None = None) -> CommandResult:
        """Load an ``attitude..surfaces`` policy (a :class:`~flightstack.policy.policy.Policy` or a file)
        into the attitude slot, in shadow. Refused, with a STATUSTEXT, for a bad file, another vehicle or
        span, or while a policy is flying."""
        from flightstack.plane.control.attitude_policy import PlaneAttitudePolicy
        from flightstack.policy.neural_controller import NeuralController
        from flightstack.policy.policy import Policy
        from flightstack.policy.policy_file import PolicyFileError, load_policy
        try:
            if self.nn is not None and self.nn.flying:
                raise PolicyFileError("a policy is flying: set NN_ENABLE 0 first")
            if not isinstance(policy, Policy):
                policy = load_policy(policy, vehicle=self.vehicle_type, span=span or PLANE_SPAN)
            elif policy.vehicle != self.vehicle_type:
                raise PolicyFileError(f"policy {policy.name} is for vehicle {policy.vehicle!r}, "
                                      f"this vehicle is {self.vehicle_type!r}")
            elif str(policy.span) != (span or PLANE_SPAN):
                raise PolicyFileError(f"policy {policy.name} spans {policy.span}, expected {span or PLANE_SPAN}")
        except (PolicyFileError, ValueError) as exc:
            self.events.emit(self.t_us, Severity.WARNING, f"Policy load refused: {exc}")
            return denied(str(exc))
        self.nn = NeuralController(policy)
        self.replace_loop("attitude", PlaneAttitudePolicy(self.nn, self.pid_loops["attitude"], self.params,
                                                          self._policy_fallback))
        self.events.emit(self.t_us, Severity.INFO, f"Policy {policy.name} loaded: {policy.span} → "
                         f"{policy.span.output} at {policy.rate_hz:g} Hz, in shadow")
        return ACCEPTED

    def _guard_nn_enable(self, value: float) -> str | None:
        """Refuse ``NN_ENABLE 1`` without a policy (with one, it engages when the plane is airborne)."""
        if value == 1 and self.nn is None:
            self.events.emit(self.t_us, Severity.WARNING, "NN_ENABLE refused: no policy loaded")
            return "no policy loaded"
        return None

    def _policy_wanted(self) -> bool:
        p = self.params
        return (p["NN_ENABLE"] == 1 and bool(int(p["NN_IN_MODES"]) >> int(self.mode) & 1)
                and not self.land_detector.landed and not self.demand.ground and self.demand.manual is None)

    def _gate_policy(self) -> None:
        """Engage or disengage the loaded policy for this attitude step."""
        nn = self.nn
        want = self._policy_wanted()
        if want and not nn.flying:
            if self.loops["attitude"].state_problem(self.state) is None:
                nn.flying = True
                nn.timer.reset()
                self.events.emit(self.t_us, Severity.INFO, f"Controller: neural {nn.policy.name}")
        elif nn.flying and not want:
            nn.flying = False
            self.events.emit(self.t_us, Severity.INFO, "Controller: PID")

    def _policy_fallback(self, reason: str) -> None:
        self.events.emit(self.t_us, Severity.CRITICAL, f"NN fallback: {reason}")
        self.nn.flying = False
        self.events.emit(self.t_us, Severity.INFO, "Controller: PID")
        try:
            self.params.set("NN_ENABLE", 0)
        except OSError:                  # the value is set; only saving the parameter file failed
            pass
