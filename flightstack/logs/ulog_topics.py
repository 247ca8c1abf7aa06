"""The PX4 uORB topics and fields that carry a flight log's learning columns, both ways: what
``flightstack log export --to ulog`` writes and what :mod:`flightstack.learning.ulog_import` reads.

Field names, types and frames are PX4's (``msg/*.msg``): quaternions scalar-first FRD→NED, local position
and setpoints NED in metres from the EKF origin, body rates and IMU in FRD, ``actuator_motors.control`` each
motor's normalised thrust 0..1 (NaN: unused), ``vehicle_status.arming_state`` 2 when armed. A flightstack
motor command is a fraction of top rotor speed and thrust goes as speed², so ``control = motor²`` going out
and ``motor = √control`` coming in (:func:`thrust_from_motor`, :func:`motor_from_thrust`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

ARMING_STATE_ARMED = 2
ARMING_STATE_DISARMED = 1
PX4_MOTOR_SLOTS = 12


@dataclass(frozen=True, slots=True)
class Field:
    """A ULog field (``name`` or ``name[i]`` for element i of an array) and the flight-log column it holds."""
    name: str
    type: str                  # ULog type: float, uint8_t, uint64_t, ...
    size: int                  # array length; 0 for a scalar
    columns: tuple[str, ...]   # one column per element (a scalar: one); "" where the log has none


@dataclass(frozen=True, slots=True)
class Topic:
    name: str
    fields: tuple[Field, ...]


def _vec(stem: str, axes: str, unit: str) -> tuple[str, ...]:
    return tuple(f"{stem}_{a}_{unit}" for a in axes)


TOPICS: tuple[Topic, ...] = (
    Topic("vehicle_attitude", (Field("q", "float", 4, ("est_qw", "est_qx", "est_qy", "est_qz")),)),
    Topic("vehicle_angular_velocity", (Field("xyz", "float", 3, _vec("est_rate", "xyz", "radps")),)),
    Topic("vehicle_local_position", tuple(Field(f, "float", 0, (c,)) for f, c in zip(
        ("x", "y", "z", "vx", "vy", "vz"), _vec("est_pos", "ned", "m") + _vec("est_vel", "ned", "mps")))),
    Topic("sensor_combined", (Field("gyro_rad", "float", 3, _vec("imu_gyro", "xyz", "radps")),
                              Field("accelerometer_m_s2", "float", 3, _vec("imu_accel", "xyz", "mps2")))),
    Topic("actuator_motors", (Field("control", "float", PX4_MOTOR_SLOTS,
                                    tuple(f"motor_{i}" for i in range(4)) + ("",) * (PX4_MOTOR_SLOTS - 4)),)),
    Topic("trajectory_setpoint", (Field("position", "float", 3, _vec("sp_pos", "ned", "m")),
                                  Field("velocity", "float", 3, _vec("sp_vel", "ned", "mps")))),
    Topic("vehicle_status", (Field("arming_state", "uint8_t", 0, ("armed",)),)),
)


def thrust_from_motor(motor: np.ndarray) -> np.ndarray:
    """flightstack motor commands (fraction of top rotor speed) → PX4 normalised thrust."""
    return np.square(motor)


def motor_from_thrust(thrust: np.ndarray) -> np.ndarray:
    """PX4 normalised thrust (negative: reversed, not flown here; clipped to 0) → fraction of top rotor speed."""
    return np.sqrt(np.clip(thrust, 0.0, 1.0))
