"""The identification manoeuvre: motion that makes every figure ``flightstack sysid`` fits observable.

From where the vehicle hovers (GUIDED, airborne), on its own estimate:

1. ``STEPS``: position steps with yaw turns and climbs, each held ``STEP_HOLD_S`` — thrust changes
   (mass-normalised k_f, motor lags), body velocities (rotor drag) and yaw torque (I_zz / k_m);
2. ``SWEEP_S`` of rolling and pitching (±20° at 0.9 and 1.3 Hz) while yawing at 1.5 rad/s, the thrust
   varied ±25 % at 0.7 Hz through ``set_attitude_target`` — roll/pitch inertia against the known arm, and
   I_zz through the gyroscopic terms ω_x ω_y, ω_y ω_z (yaw alone fixes only I_zz / k_m);
3. ``HOLD_S`` of hover where the sweep ended.

The corpus's identification flights (:mod:`sitl.corpus`) and the identification tests fly this one
implementation. It lasts ``MANOEUVRE_S`` of sim time; the lowest step is 1.5 m below the start.
"""

from __future__ import annotations

import math

import numpy as np

from flightstack.frames import quat_from_euler, quat_to_euler

#: (north, east, down) offsets in m from the starting point, and the yaw in rad, flown in turn
STEPS = ((4.0, 0.0, 0.0, 1.5), (0.0, 0.0, -2.0, 0.0), (0.0, 4.0, 0.0, -1.5), (0.0, 0.0, 1.5, 0.5),
         (-3.0, 2.0, -1.0, 2.5), (0.0, 0.0, 0.0, 0.0))
STEP_HOLD_S = 2.5
STEP_SPEED_MPS = 3.0
SWEEP_S = 7.0
SWEEP_TILT_RAD = math.radians(20.0)
ROLL_HZ, PITCH_HZ, THRUST_HZ = 0.9, 1.3, 0.7
PITCH_PHASE_RAD = 1.0
THRUST_SWING = 0.25                # ± fraction of the tilt-compensated hover thrust
SWEEP_YAW_RATE_RADPS = 1.5
HOLD_S = 2.0
MANOEUVRE_S = len(STEPS) * STEP_HOLD_S + SWEEP_S + HOLD_S
LOWEST_STEP_M = max(step[2] for step in STEPS)


def excite(sim) -> None:
    """Fly the manoeuvre in ``sim`` (a :class:`sitl.simulation.Simulation`, airborne in GUIDED). Raises
    RuntimeError when the autopilot refuses a command."""
    ap = sim.autopilot
    start = ap.state.pos_ned_m.copy()
    for dn, de, dd, yaw in STEPS:
        _ok(ap.goto(start + np.array([dn, de, dd]), STEP_SPEED_MPS, yaw))
        sim.run_for(STEP_HOLD_S)
    hover = ap.hover.value
    dt_s = sim.dt_us * 1e-6
    for i in range(round(SWEEP_S / dt_s)):
        t = i * dt_s
        roll = SWEEP_TILT_RAD * math.sin(2 * math.pi * ROLL_HZ * t)
        pitch = SWEEP_TILT_RAD * math.sin(2 * math.pi * PITCH_HZ * t + PITCH_PHASE_RAD)
        thrust = hover / (math.cos(roll) * math.cos(pitch)) * (1 + THRUST_SWING * math.sin(2 * math.pi * THRUST_HZ * t))
        yaw = quat_to_euler(ap.state.quat)[2]
        _ok(ap.set_attitude_target(quat_from_euler(roll, pitch, yaw), thrust, SWEEP_YAW_RATE_RADPS))
        sim.step()
    _ok(ap.goto(ap.state.pos_ned_m.copy()))
    sim.run_for(HOLD_S)


def _ok(result) -> None:
    if not result.ok:
        raise RuntimeError(f"identification manoeuvre: the autopilot refused a command: {result.reason}")
