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
``raptor_v1``      position     RAPTOR's own layout, in its FLU axes: position relative to the     22
                                setpoint (m), rotation matrix world←body (9), velocity relative
                                to the feed-forward (m/s), body rate (rad/s)
``plane_attitude   attitude     fixed wing (``prev_`` × 3: aileron, elevator, rudder): roll and     17
_v1``                           pitch error (rad), roll, pitch (rad), body rate FRD (rad/s),
                                airspeed (m/s; the groundspeed without one), lateral specific
                                force (m/s², what the PID's slip term reads), throttle setpoint,
                                yaw-rate setpoint (rad/s), the integrals of the roll and pitch
                                errors (rad·s) and of the lateral force (m/s) (its input is a
                                :class:`~flightstack.plane.control.error_integrals.PolicyInput`)
=================  ===========  ================================================================  ====

``raptor_v1`` (:mod:`flightstack.policy.raptor`) breaks two of these conventions on purpose, as it is the
observation the RAPTOR foundation policy was trained on (l2f's ``Position``, ``OrientationRotationMatrix``,
``LinearVelocity``, ``AngularVelocity``, ``ActionHistory(1)``): position and velocity are estimate −
setpoint (the vehicle relative to its target, which RAPTOR knows as the origin), and the axes are FLU
(x forward, y left, z up). The Hummingbird is a plus frame and RAPTOR flies an X frame, so the body it
sees is FRD yawed by :data:`RAPTOR_BODY_YAW_RAD` (−45°, its nose between rotors 0 and 3): rotors 0, 1, 2,
3 (front, right, back, left) then sit front-right, back-right, back-left, front-left, RAPTOR's motor
order. Its world is that presented body's heading frame at the setpoint heading, turned to FLU (x along
the presented nose, y to its left, z up), so that "level, on the setpoint heading" is its identity
attitude and it holds the heading the mode asks for.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from flightstack.copter.control.attitude import attitude_error_rotvec
from flightstack.copter.control.setpoints import AttitudeSetpoint, PositionSetpoint, RateSetpoint, VelocitySetpoint
from flightstack.frames import quat_to_dcm, quat_to_euler
from flightstack.plane.control.attitude import lateral_specific_force_mps2
from flightstack.plane.control.error_integrals import PolicyInput
from flightstack.vehicle_state import VehicleState

Features = Callable[[VehicleState, Any], np.ndarray]


@dataclass(frozen=True, slots=True)
class ObservationBuilder:
    name: str
    first_slot: str                       # the span's first slot: which setpoint type it reads
    setpoint_type: type
    feature_names: tuple[str, ...]
    features: Features
    vehicle: str = "quad"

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


def _nan_to_zero(v: np.ndarray) -> np.ndarray:
    """NaN components (an uncontrolled setpoint axis) → 0; ``np.where`` runs in a quarter of
    ``np.nan_to_num``'s time on a 3-vector, which counts at the policy's call rate."""
    return np.where(v == v, v, 0.0)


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
    vel_err = _nan_to_zero(sp.vel_ned_mps - state.vel_ned_mps)
    return np.concatenate((att.ravel(), to_heading @ vel_err, state.rate_frd_radps))


def position_features(state: VehicleState, sp: PositionSetpoint) -> np.ndarray:
    to_heading, att = _heading_view(state, sp.yaw_rad)
    pos_err = _nan_to_zero(sp.pos_ned_m - state.pos_ned_m)
    vel_err = _nan_to_zero(sp.vel_ff_ned_mps - state.vel_ned_mps)
    return np.concatenate((att.ravel(), to_heading @ pos_err, to_heading @ vel_err, state.rate_frd_radps))


#: yaw of the body RAPTOR sees relative to FRD (about down): the plus frame presented as an X frame
RAPTOR_BODY_YAW_RAD = -math.pi / 4
_FLU = np.diag([1.0, -1.0, -1.0])      # FRD ↔ FLU, and NED-like ↔ (x, y, z up): its own inverse
_RAPTOR_BODY = heading_matrix(RAPTOR_BODY_YAW_RAD)          # presented body → FRD
_PRESENTED_FLU = _RAPTOR_BODY @ _FLU                       # presented body, FLU axes → FRD (FLU: exact sign flips)
_FRD_TO_PRESENTED_FLU = _FLU @ _RAPTOR_BODY.T


def raptor_features(state: VehicleState, sp: PositionSetpoint) -> np.ndarray:
    to_world = _FLU @ heading_matrix(sp.yaw_rad + RAPTOR_BODY_YAW_RAD).T      # NED → RAPTOR's world (FLU)
    att = to_world @ quat_to_dcm(state.quat) @ _PRESENTED_FLU
    pos = to_world @ _nan_to_zero(state.pos_ned_m - sp.pos_ned_m)
    vel = to_world @ _nan_to_zero(state.vel_ned_mps - sp.vel_ff_ned_mps)
    rate = _FRD_TO_PRESENTED_FLU @ state.rate_frd_radps
    return np.concatenate((pos, att.ravel(), vel, rate))


def plane_attitude_features(state: VehicleState, inp: PolicyInput) -> np.ndarray:
    sp = inp.setpoint
    roll, pitch, _ = quat_to_euler(state.quat)
    p, q, r = state.rate_frd_radps.tolist()
    speed = state.airspeed_mps
    if speed != speed:
        speed = math.hypot(float(state.vel_ned_mps[0]), float(state.vel_ned_mps[1]))
    return np.array((sp.roll_rad - roll, sp.pitch_rad - pitch, roll, pitch, p, q, r, speed,
                     lateral_specific_force_mps2(state), sp.throttle, sp.yaw_rate_radps,
                     inp.roll_err_int_rad_s, inp.pitch_err_int_rad_s, inp.lateral_force_int_mps))


BUILDERS: dict[str, ObservationBuilder] = {b.name: b for b in (
    ObservationBuilder("rate_v1", "rate", RateSetpoint,
                       (*_axes("rate_err", "radps"), *_RATE, "thrust_sp"), rate_features),
    ObservationBuilder("attitude_v1", "attitude", AttitudeSetpoint,
                       (*_axes("att_err", "rad"), *_RATE, "thrust_sp", "yaw_rate_ff_radps"), attitude_features),
    ObservationBuilder("velocity_v1", "velocity", VelocitySetpoint,
                       (*_MATRIX, *_axes("vel_err", "mps"), *_RATE), velocity_features),
    ObservationBuilder("position_v1", "position", PositionSetpoint,
                       (*_MATRIX, *_axes("pos_err", "m"), *_axes("vel_err", "mps"), *_RATE), position_features),
    ObservationBuilder("raptor_v1", "position", PositionSetpoint,
                       (*_axes("pos_rel_flu", "m"), *_MATRIX, *_axes("vel_rel_flu", "mps"),
                        *_axes("rate_flu", "radps")), raptor_features),
    ObservationBuilder("plane_attitude_v1", "attitude", PolicyInput,
                       ("roll_err_rad", "pitch_err_rad", "roll_rad", "pitch_rad", *_RATE, "airspeed_mps",
                        "lateral_force_mps2", "throttle_sp", "yaw_rate_sp_radps", "roll_err_int_rad_s",
                        "pitch_err_int_rad_s", "lateral_force_int_mps"), plane_attitude_features, "plane"),
)}

#: the builder a new policy of each first slot uses unless its card names another
DEFAULT_BUILDER = {"rate": "rate_v1", "attitude": "attitude_v1", "velocity": "velocity_v1", "position": "position_v1"}
#: the fixed wing's builder (its one span, ``attitude..surfaces``)
PLANE_BUILDER = "plane_attitude_v1"
