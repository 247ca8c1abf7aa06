"""One loaded policy inside the cascade: its rate schedule, observation, timed inference and held action.

The autopilot owns the cascade (which loops run, what is applied, fallback); this class owns the policy's
side of it. It runs the policy at the card's ``rate_hz`` on the control loop's clock (due when a period
of sim time has passed since its last call) and holds the action in between. The same object serves
both roles: in *shadow* (loaded, PID flying) it is fed the very setpoint the PID cascade gives the
policy's first slot and the PID's command as previous action, and its action is only logged; *flying*,
its held action is applied. Inference is timed with ``time.perf_counter`` (wall time). A policy whose
span starts at the position slot gets the setpoint trim (:mod:`~flightstack.copter.control.position_trim`)
kept here, restarted on engagement; the vehicle applies it while the policy flies.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import torch

from flightstack.copter.control.position_trim import PositionTrim
from flightstack.policy.policy import Policy
from flightstack.policy.safety_monitor import InferenceTimer
from flightstack.vehicle_state import VehicleState


class NeuralController:
    def __init__(self, policy: Policy):
        torch.set_num_threads(1)          # a multi-threaded matmul of this size is slower and jittery
        self.policy = policy
        self.span = policy.span
        self.period_us = 1e6 / policy.rate_hz
        self.flying = False
        self.timer = InferenceTimer()
        self.obs = np.full(policy.obs_size, np.nan)
        self.action = np.full(policy.action_size, np.nan)   # last output of the policy (held)
        self.inference_s = 0.0
        self.ran_at_us: int | None = None                   # control step of the last call
        self.trim = PositionTrim() if self.span.first == "position" else None

    def reset(self) -> None:
        """Start watching a new flight: clear the policy's internal state, the trim and the schedule."""
        self.policy.reset()
        if self.trim is not None:
            self.trim.reset()
        self.timer.reset()
        self.ran_at_us = None
        self.action[:] = np.nan

    def due(self, t_us: int) -> bool:
        return self.ran_at_us is None or t_us - self.ran_at_us >= self.period_us - 1

    def run(self, t_us: int, state: VehicleState, setpoint: Any, prev_action: np.ndarray) -> np.ndarray:
        """Build the observation and call the policy; returns (and holds) its action."""
        self.ran_at_us = t_us
        self.obs = self.policy.builder.build(state, setpoint, prev_action)
        t0 = time.perf_counter()
        action = self.policy.act(self.obs)
        self.inference_s = time.perf_counter() - t0
        self.action = np.asarray(action, dtype=float).reshape(self.policy.action_size)
        return self.action

    def schedule_now(self) -> None:
        """Make the next step a policy step (on engagement, so that it starts from a fresh action), the trim
        at zero."""
        self.ran_at_us = None
        if self.trim is not None:
            self.trim.reset()
