"""A neural policy in the fixed wing's attitude slot (span ``attitude..surfaces``), the PID attitude loop
beside it as the fallback.

A :class:`~flightstack.control.loop.ControlLoop` like :class:`~flightstack.plane.control.attitude.
PlaneAttitudeControl`, which it wraps: every step the PID loop runs (its integrators stay warm, so a
hand-back is bumpless) and the policy is fed the same setpoint with the error integrals that are its
memory (:mod:`flightstack.plane.control.error_integrals`; ``plane_attitude_v1`` observation,
:mod:`flightstack.policy.observations`). In shadow (``nn.flying`` False) the PID's surfaces are applied
and the policy's only logged; flying, the policy's aileron, elevator and rudder are applied (the throttle
passes through), unless the safety monitor (:mod:`flightstack.plane.policy_monitor`) finds a reason —
output not finite or beyond ±1, an exception, inference over budget, the state outside the envelope —
and then that very step is flown by the PID and ``on_fallback(reason)`` hands the vehicle back.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from flightstack.frames import quat_to_euler
from flightstack.params import ParamStore
from flightstack.plane.control.attitude import PlaneAttitudeControl
from flightstack.plane.control.error_integrals import ErrorIntegrals
from flightstack.plane.control.setpoints import PlaneAttitudeSetpoint, SurfaceCommand
from flightstack.plane.policy_monitor import check_attitude, check_surfaces
from flightstack.policy.neural_controller import NeuralController
from flightstack.vehicle_state import VehicleState


class PlaneAttitudePolicy:
    name = "attitude_policy"

    def __init__(self, nn: NeuralController, pid: PlaneAttitudeControl, params: ParamStore,
                 on_fallback: Callable[[str], None]):
        self.nn, self.pid, self.params, self.on_fallback = nn, pid, params, on_fallback
        self._prev = np.zeros(3)            # the surfaces applied on the previous step (the policy's input)
        self.integrals = ErrorIntegrals(pid.gains.SCALING_SPEED)

    def reset(self, state: VehicleState) -> None:
        self.pid.reset(state)
        self.nn.reset()
        self.integrals.reset()
        self._prev[:] = 0.0

    def update(self, setpoint: PlaneAttitudeSetpoint, state: VehicleState, dt_s: float) -> SurfaceCommand:
        pid = self.pid.update(setpoint, state, dt_s)
        inp = self.integrals.update(setpoint, state, dt_s)
        nn = self.nn
        why = None
        try:
            action = nn.run(state.t_us, state, inp, self._prev)
        except Exception as exc:          # noqa: BLE001 — any failure of the policy is a fallback
            nn.action[:] = math.nan
            action = nn.action
            why = f"policy raised {type(exc).__name__}: {exc}"
        late = nn.timer.check(nn.inference_s, self.params["NN_TIME_BUDGET"] * nn.period_us * 1e-6)
        if nn.flying:
            why = why or check_surfaces(action) or late or self.state_problem(state)
            if why is None:
                self._prev[:] = action
                return SurfaceCommand(float(action[0]), float(action[1]), float(action[2]), pid.throttle)
            self.on_fallback(why)
        self._prev[:] = (pid.aileron, pid.elevator, pid.rudder)
        return pid

    def state_problem(self, state: VehicleState) -> str | None:
        """The safety envelope's verdict on ``state`` (None: the policy may fly it)."""
        roll, pitch, _ = quat_to_euler(state.quat)
        p = self.params
        margin = p["NN_MAX_ATT_ERR"]
        return check_attitude(state.valid, roll, pitch, state.rate_frd_radps.tolist(),
                              math.radians(p["LIM_ROLL_CD"] * 0.01 + margin),
                              math.radians(p["LIM_PITCH_MIN"] * 0.01 - margin),
                              math.radians(p["LIM_PITCH_MAX"] * 0.01 + margin), math.radians(p["NN_MAX_RATE"]))
