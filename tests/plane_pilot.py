"""A deterministic scripted test pilot for the JSBSim plane. It flies on the ground TRUTH (a test harness,
not the autopilot) with textbook successive loops:

* takeoff roll: full throttle, wings level, nose-wheel/rudder steering on the runway heading; at the
  rotation airspeed the pitch loop takes the nose to the climb attitude;
* climb at full throttle and a fixed pitch until a few metres below the target height;
* hold: altitude → pitch (PD with a slow integral), pitch → elevator (PID), airspeed → throttle (PI),
  heading → bank (P, limited) or a commanded bank, bank → aileron (PD), sideslip → rudder.

Servo convention is the vehicle's: +1 = positive body moment (roll right, nose up, nose right).
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np

from flightstack.actuator_command import ActuatorCommand
from flightstack.frames import quat_to_euler, wrap_pi
from sitl.plane_jsbsim import PlaneJsbsim
from sitl.vehicle import TruthState


def _clip(x: float, limit: float) -> float:
    return max(-limit, min(limit, x))


class ScriptedPilot:
    """Set ``height_m``, ``airspeed_mps`` and either ``heading_deg`` (with ``bank_deg`` None) or
    ``bank_deg`` between calls to :meth:`command`; heights are above the start position."""

    def __init__(self, runway_heading_deg: float = 0.0, height_m: float = 50.0, airspeed_mps: float = 18.0,
                 rotate_airspeed_mps: float = 12.0, climb_pitch_deg: float = 10.0, max_bank_deg: float = 30.0,
                 dt_s: float = 0.0025):
        self.heading_deg = runway_heading_deg
        self.bank_deg: float | None = None
        self.height_m = height_m
        self.airspeed_mps = airspeed_mps
        self.rotate_airspeed_mps = rotate_airspeed_mps
        self.climb_pitch_rad = math.radians(climb_pitch_deg)
        self.max_bank_rad = math.radians(max_bank_deg)
        self.dt_s = dt_s
        self.phase = "roll"                 # roll → climb → hold
        self._start_down_m: float | None = None
        self._pitch_i = 0.0
        self._height_i = 0.0
        self._speed_i = 0.0
        self._cmd = ActuatorCommand(t_us=0, armed=True, motor=np.zeros(1), servo=np.zeros(3))

    def height_of(self, truth: TruthState) -> float:
        return 0.0 if self._start_down_m is None else self._start_down_m - float(truth.pos_ned_m[2])

    def command(self, truth: TruthState) -> ActuatorCommand:
        if self._start_down_m is None:
            self._start_down_m = float(truth.pos_ned_m[2])
        roll, pitch, yaw = quat_to_euler(truth.quat)
        p, q, _ = truth.rate_frd_radps.tolist()
        u_air, v_air, _ = truth.airspeed_frd_mps.tolist()
        airspeed = math.sqrt(u_air * u_air + v_air * v_air)
        height = self.height_of(truth)
        heading_err = wrap_pi(math.radians(self.heading_deg) - yaw)

        if self.phase == "roll" and airspeed >= self.rotate_airspeed_mps:
            self.phase = "climb"
        if self.phase == "climb" and height >= self.height_m - 5.0:
            self.phase = "hold"
            self._speed_i = 0.0

        if self.phase == "hold":
            vd = float(truth.vel_ned_mps[2])
            h_err = self.height_m - height
            self._height_i = _clip(self._height_i + 0.004 * h_err * self.dt_s, 0.1)
            pitch_ref = _clip(0.03 * h_err + 0.06 * vd + self._height_i, 0.3)
            pitch_ref += 0.15 * (1.0 / max(math.cos(roll), 0.5) - 1.0)       # more lift in a turn
            v_err = self.airspeed_mps - airspeed
            self._speed_i = _clip(self._speed_i + 0.05 * v_err * self.dt_s, 0.4)
            throttle = min(1.0, max(0.0, 0.6 + 0.12 * v_err + self._speed_i))
        else:
            pitch_ref = self.climb_pitch_rad if self.phase == "climb" else 0.0
            throttle = 1.0
        if self.bank_deg is not None and self.phase == "hold":
            roll_ref = math.radians(self.bank_deg)
        else:
            roll_ref = _clip(1.0 * heading_err, self.max_bank_rad if self.phase == "hold" else 0.1)

        on_runway = self.phase == "roll"
        if on_runway:
            elevator = 0.0
            self._pitch_i = 0.0
        else:
            self._pitch_i = _clip(self._pitch_i + 1.0 * (pitch_ref - pitch) * self.dt_s, 0.5)
            elevator = 3.0 * (pitch_ref - pitch) - 0.4 * q + self._pitch_i
        aileron = 2.0 * (roll_ref - roll) - 0.2 * p
        beta = math.atan2(v_air, max(u_air, 1.0))
        rudder = 3.0 * heading_err if on_runway else 8.0 * beta
        cmd = self._cmd
        cmd.t_us = truth.t_us
        cmd.motor[0] = throttle
        cmd.servo[0] = _clip(aileron, 1.0)
        cmd.servo[1] = _clip(elevator, 1.0)
        cmd.servo[2] = _clip(rudder, 1.0)
        return cmd


#: (time s, settings) of the scripted pattern: takeoff and climb to 50 m, three 90° turns, a full circle
#: at 25° bank, then speed changes.
PATTERN: tuple[tuple[float, dict], ...] = (
    (0.0, dict(heading_deg=0.0, bank_deg=None, height_m=50.0, airspeed_mps=18.0)),
    (25.0, dict(heading_deg=90.0)),
    (40.0, dict(heading_deg=180.0)),
    (55.0, dict(heading_deg=270.0)),
    (70.0, dict(bank_deg=25.0)),
    (95.0, dict(bank_deg=None, heading_deg=270.0, airspeed_mps=15.0)),
    (105.0, dict(airspeed_mps=22.0)),
    (113.0, dict(airspeed_mps=18.0, heading_deg=0.0)),
)


def fly_pattern(plane: PlaneJsbsim, duration_s: float = 120.0, wind_ned_mps: np.ndarray | None = None,
                pilot: ScriptedPilot | None = None) -> Iterator[tuple[TruthState, ActuatorCommand]]:
    """Fly :data:`PATTERN` (headings relative to the runway) from the plane's current state; yield the
    truth each step sees and the command sent for it, for ``duration_s`` of sim time."""
    runway = plane.runway_heading_deg
    pilot = pilot or ScriptedPilot(runway, dt_s=plane.physics_dt_us * 1e-6)
    wind = np.zeros(3) if wind_ned_mps is None else np.asarray(wind_ned_mps, float)
    schedule = list(PATTERN)
    t0_us = plane.truth().t_us
    for _ in range(round(duration_s * 1e6 / plane.physics_dt_us)):
        truth = plane.truth()
        while schedule and (truth.t_us - t0_us) * 1e-6 >= schedule[0][0]:
            for key, value in schedule.pop(0)[1].items():
                setattr(pilot, key, value + runway if key == "heading_deg" else value)
        cmd = pilot.command(truth)
        yield truth, cmd
        plane.step(cmd, wind)
