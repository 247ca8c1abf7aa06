"""Observation builders: what a policy sees, one documented builder per span, shared by training and flight.

A builder is a pure function of the estimator's state (never ground truth), the setpoint entering the
policy's first slot, and the previous action; its output is the raw (un-normalised) observation, float64,
in SI units. The policy card's ``obs_mean`` / ``obs_std`` normalise it (:class:`~flightstack.policy.mlp.
PolicyNet`). The same functions build the training data set (from a flight log or a simulator) and feed the
policy in flight, so the two cannot drift apart.

Conventions, for every builder:

* *error* = setpoint − estimate (the sign a PID uses);
* the *previous action* is the command applied at the policy's output level on the previous control step
  (the policy's own held action while it flies; in shadow, the PID's command expressed in the policy's
  action space), in the physical units of :data:`~flightstack.policy.span.ACTION_NAMES`;
* builders above the attitude loop present the world in the *heading frame*: NED turned by the yaw
  setpoint about down (x along the setpoint heading, y to its right, z down). The policy then sees its
  attitude relative to where it should point, and one policy flies every heading. A NaN (uncontrolled)
  setpoint axis contributes a zero error on that axis.

=================  ===========  ================================================================  ====
builder            first slot   features (then ``prev_<action name>`` × 4)                        size
=================  ===========  ================================================================  ====
``rate_v1``        rate         rate error FRD (rad/s), body rate FRD (rad/s), thrust setpoint    11
``attitude_v1``    attitude     attitude error FRD (rotation vector, rad), body rate, thrust sp,  12
                                yaw-rate feed-forward (rad/s)
``velocity_v1``    velocity     attitude as rotation matrix heading←body (9, row-major), velocity  19
                                error (heading frame, m/s), body rate
``position_v1``    position     rotation matrix heading←body (9), position error (heading frame,   22
                                m), velocity error w.r.t. the feed-forward (heading frame, m/s),
                                body rate (Hwangbo et al. 2017; PX4 mc_nn_control)
=================  ===========  ================================================================  ====
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from flightstack.control.attitude import attitude_error_rotvec
from flightstack.control.setpoints import AttitudeSetpoint, PositionSetpoint, RateSetpoint, VelocitySetpoint
from flightstack.frames import quat_to_dcm
from flightstack.vehicle_state import VehicleState

Features = Callable[[VehicleState, Any], np.ndarray]


@dataclass(frozen=True, slots=True)
class ObservationBuilder:
    name: str
    first_slot: str                       # the span's first slot: which setpoint type it reads
    setpoint_type: type
    feature_names: tuple[str, ...]
    features: Features

    def names(self, action_names: Sequence[str]) -> list[str]:
        return [*self.feature_names, *(f"prev_{a}" for a in action_names)]

    def size(self, action_size: int) -> int:
        return len(self.feature_names) + action_size

    def build(self, state: VehicleState, setpoint: Any, prev_action: np.ndarray) -> np.ndarray:
        """Raw observation: the features, then the previous action."""
        return np.concatenate((self.features(state, setpoint), prev_action))


def heading_matrix(yaw_rad: float) -> np.ndarray:
    """Rotation heading frame → NED (a turn by ``yaw_rad`` about down)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _axes(prefix: str, unit: str, axes: str = "xyz") -> tuple[str, ...]:
    return tuple(f"{prefix}_{a}_{unit}" for a in axes)


_RATE = _axes("rate", "radps")
_MATRIX = tuple(f"att_r{i}{j}" for i in range(3) for j in range(3))


def rate_features(state: VehicleState, sp: RateSetpoint) -> np.ndarray:
    rate = state.rate_frd_radps
    return np.concatenate((sp.rate_frd_radps - rate, rate, (sp.thrust,)))


def attitude_features(state: VehicleState, sp: AttitudeSetpoint) -> np.ndarray:
    return np.concatenate((attitude_error_rotvec(state.quat, sp.quat), state.rate_frd_radps,
                           (sp.thrust, sp.yaw_rate_ff_radps)))


def _heading_view(state: VehicleState, yaw_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """(heading←NED rotation, heading←body attitude matrix)."""
    to_heading = heading_matrix(yaw_rad).T
    return to_heading, to_heading @ quat_to_dcm(state.quat)


def velocity_features(state: VehicleState, sp: VelocitySetpoint) -> np.ndarray:
    to_heading, att = _heading_view(state, sp.yaw_rad)
    vel_err = np.nan_to_num(sp.vel_ned_mps - state.vel_ned_mps, nan=0.0)
    return np.concatenate((att.ravel(), to_heading @ vel_err, state.rate_frd_radps))


def position_features(state: VehicleState, sp: PositionSetpoint) -> np.ndarray:
    to_heading, att = _heading_view(state, sp.yaw_rad)
    pos_err = np.nan_to_num(sp.pos_ned_m - state.pos_ned_m, nan=0.0)
    vel_err = np.nan_to_num(sp.vel_ff_ned_mps - state.vel_ned_mps, nan=0.0)
    return np.concatenate((att.ravel(), to_heading @ pos_err, to_heading @ vel_err, state.rate_frd_radps))


BUILDERS: dict[str, ObservationBuilder] = {b.name: b for b in (
    ObservationBuilder("rate_v1", "rate", RateSetpoint,
                       (*_axes("rate_err", "radps"), *_RATE, "thrust_sp"), rate_features),
    ObservationBuilder("attitude_v1", "attitude", AttitudeSetpoint,
                       (*_axes("att_err", "rad"), *_RATE, "thrust_sp", "yaw_rate_ff_radps"), attitude_features),
    ObservationBuilder("velocity_v1", "velocity", VelocitySetpoint,
                       (*_MATRIX, *_axes("vel_err", "mps"), *_RATE), velocity_features),
    ObservationBuilder("position_v1", "position", PositionSetpoint,
                       (*_MATRIX, *_axes("pos_err", "m"), *_axes("vel_err", "mps"), *_RATE), position_features),
)}

#: the builder a new policy of each first slot uses unless its card names another
DEFAULT_BUILDER = {b.first_slot: b.name for b in BUILDERS.values()}
