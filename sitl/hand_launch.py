"""A thrower's hand for the JSBSim plane: it holds the aircraft still at shoulder height, waits a while
after the autopilot arms, then pushes it along the launch line for a fraction of a second and lets go.

The hand is a force at the CG (``external_reactions/hand`` in ``models/plane/plane.xml``), so the IMU
senses the hold (1 g up, nothing else) and the push (a few g forward) as it would a real throw; it holds
no moment. While holding, a stiff spring-damper keeps the aircraft on a point and its weight carried;
while pushing, it drives the aircraft along a constant-acceleration trajectory up the launch line to
``release_speed_mps`` in ``push_s``; then it is gone.

    throw = draw_hand_throw(rng)
    hand = Hand(throw, hold_ned_m, heading_rad, mass_kg)
    force_ned_n = hand.force_ned_n(t_s, armed, pos_ned_m, vel_ned_mps, gravity_mps2)   # every step
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

HOLD_HEIGHT_M = 1.8                       # CG above the ground while held (an overhand throw)
GRIP_KP, GRIP_KD = 400.0, 40.0            # 1/s², 1/s per unit mass: ω_n 20 rad/s, critically damped


@dataclass(frozen=True, slots=True)
class HandThrow:
    wait_after_arm_s: float               # the thrower waits this long after arming (motor off, safe)
    push_s: float                         # how long the push lasts
    release_speed_mps: float              # speed along the launch line when let go
    climb_angle_rad: float                # the launch line's elevation above the horizon
    pitch_rad: float                      # the aircraft's nose-up pitch in the hand


def draw_hand_throw(rng: np.random.Generator) -> HandThrow:
    """A firm overhand throw: 11 ± 0.75 m/s in 0.25 … 0.35 s (3–5 g), 5 … 10° up, nose 3 … 8° up."""
    return HandThrow(wait_after_arm_s=float(rng.uniform(1.0, 2.0)), push_s=float(rng.uniform(0.25, 0.35)),
                     release_speed_mps=float(rng.uniform(10.25, 11.75)),
                     climb_angle_rad=math.radians(float(rng.uniform(5.0, 10.0))),
                     pitch_rad=math.radians(float(rng.uniform(3.0, 8.0))))


class HandPhase(Enum):
    HOLD = "hold"
    PUSH = "push"
    RELEASED = "released"


class Hand:
    """The hand's force on the aircraft, phase by phase; ``release_s`` is the sim time it let go."""

    def __init__(self, throw: HandThrow, hold_ned_m: tuple[float, float, float], heading_rad: float,
                 mass_kg: float):
        self.throw = throw
        self.hold_ned_m = hold_ned_m
        self.mass_kg = mass_kg
        c = math.cos(throw.climb_angle_rad)
        self.line_ned = (c * math.cos(heading_rad), c * math.sin(heading_rad), -math.sin(throw.climb_angle_rad))
        self.accel_mps2 = throw.release_speed_mps / throw.push_s
        self.phase = HandPhase.HOLD
        self.armed_s: float | None = None
        self.push_s: float | None = None
        self.release_s: float | None = None

    def force_ned_n(self, t_s: float, armed: bool, pos_ned_m: tuple[float, float, float],
                    vel_ned_mps: tuple[float, float, float], gravity_mps2: float) -> tuple[float, float, float]:
        th = self.throw
        if self.phase is HandPhase.HOLD:
            if armed and self.armed_s is None:
                self.armed_s = t_s
            if self.armed_s is not None and t_s - self.armed_s >= th.wait_after_arm_s:
                self.phase, self.push_s = HandPhase.PUSH, t_s
        if self.phase is HandPhase.PUSH and t_s - self.push_s >= th.push_s:
            self.phase, self.release_s = HandPhase.RELEASED, t_s
        if self.phase is HandPhase.RELEASED:
            return 0.0, 0.0, 0.0
        tau = t_s - self.push_s if self.phase is HandPhase.PUSH else 0.0
        a = self.accel_mps2 if self.phase is HandPhase.PUSH else 0.0
        along, speed = 0.5 * self.accel_mps2 * tau * tau, self.accel_mps2 * tau
        m = self.mass_kg
        force = []
        for i in range(3):
            ref_p = self.hold_ned_m[i] + along * self.line_ned[i]
            ref_v = speed * self.line_ned[i]
            force.append(m * (a * self.line_ned[i] + GRIP_KP * (ref_p - pos_ned_m[i])
                              + GRIP_KD * (ref_v - vel_ned_mps[i])))
        force[2] -= m * gravity_mps2                 # carries the weight
        return force[0], force[1], force[2]
