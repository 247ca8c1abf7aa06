"""Total energy control (TECS, after Lambregts' total energy control system as ArduPlane's AP_TECS uses it):
height and airspeed → pitch and throttle.

Specific (per unit mass) potential and kinetic energies ``SPE = g·h``, ``SKE = ½V²``. The throttle controls
the total ``STE = SPE + SKE`` (its demanded rate → thrust), the pitch the balance
``SEB = w_spe·SPE − w_ske·SKE`` (pitching trades one energy for the other). The speed weight
``TECS_SPDWEIGHT`` (0..2) sets the balance: 1 both alike, 2 pitch controls airspeed only, 0 height only.

Protection: the airspeed demand is clamped to ``[AIRSPEED_MIN, AIRSPEED_MAX]``; below ``0.9·AIRSPEED_MIN``
the controller enters *underspeed* (full throttle, speed weight 2: the pitch goes down until the speed
is back above the minimum), above ``AIRSPEED_MAX`` *overspeed* (throttle cut, speed weight 2: the pitch
goes up). ``EnergySetpoint.takeoff`` flies the climb-out the same way as underspeed: full throttle, pitch
holding the airspeed. The height demand approaches the setpoint over ``TECS_HDEM_TCONST`` plus the
setpoint's own rate (``EnergySetpoint.height_rate_mps``, a glide slope's sink: without it a first-order
approach lags a ramp by rate × time constant), at most at ``TECS_CLMB_MAX`` up and ``TECS_SINK_MAX`` down,
its rate changing at most ``TECS_VERT_ACC``; the pitch demand stays within the pitch limits.

Airspeed is the state's true airspeed through a complementary filter with the acceleration along the
body x axis. Without one (NaN) TECS controls height only (speed weight 0), the kinetic energy taken as
demanded, and the speed protections are off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from flightstack.frames import GRAVITY_MPS2, quat_to_euler
from flightstack.plane.control.anti_windup import integrate_within
from flightstack.plane.control.gains import ParamGains
from flightstack.plane.control.setpoints import EnergySetpoint, PitchThrottle
from flightstack.vehicle_state import VehicleState

UNDERSPEED_ENTRY = 0.9      # of AIRSPEED_MIN
OVERSPEED_EXIT = 0.95       # of AIRSPEED_MAX
MIN_SPEED_MPS = 3.0         # floor of the speed in the energy→pitch gain


@dataclass(frozen=True, slots=True)
class TecsGains(ParamGains):
    TECS_CLMB_MAX: float = 5.0       # m/s, climb rate at full throttle and cruise speed
    TECS_SINK_MIN: float = 2.0       # m/s, sink rate at idle and cruise speed
    TECS_SINK_MAX: float = 5.0       # m/s, fastest descent demanded
    TECS_TIME_CONST: float = 3.0     # s, of the energy loops
    TECS_HDEM_TCONST: float = 3.0    # s, of the height demand's approach to a new height
    TECS_THR_DAMP: float = 0.5       # throttle damping on the total energy rate error
    TECS_PTCH_DAMP: float = 1.0      # pitch damping on the energy balance rate error
    TECS_INTEG_GAIN: float = 0.4     # 1/s, both integrators
    TECS_SPDWEIGHT: float = 1.0      # 0 (height only) .. 2 (airspeed only)
    TECS_RLL2THR: float = 10.0       # m²/s³ of total energy rate per unit of (1/cos(roll) − 1)
    TECS_VERT_ACC: float = 7.0       # m/s², limit on the height-rate demand's change and pitch rate·V
    TECS_SPD_OMEGA: float = 8.0      # rad/s, airspeed complementary filter crossover
    AIRSPEED_MIN: float = 13.0       # m/s
    AIRSPEED_MAX: float = 25.0       # m/s
    LIM_PITCH_MAX: float = 2000.0    # centidegrees
    LIM_PITCH_MIN: float = -2500.0   # centidegrees
    THR_MAX: float = 100.0           # %
    THR_MIN: float = 0.0             # %
    TRIM_THROTTLE: float = 55.0      # %, level flight at cruise airspeed


def speed_weights(spd_weight: float) -> tuple[float, float]:
    """(potential, kinetic) energy weights of the balance for a speed weight 0..2."""
    w = max(0.0, min(2.0, spd_weight))
    return min(1.0, 2.0 - w), min(1.0, w)


class Tecs:
    """Height and airspeed → pitch and throttle, a :class:`~flightstack.control.loop.ControlLoop`
    returning :class:`PitchThrottle`. Diagnostics after each update: ``height_demand_m``,
    ``airspeed_demand_mps``, ``airspeed_mps`` (filtered), ``underspeed``, ``overspeed``."""

    name = "tecs"

    def __init__(self, gains: TecsGains = TecsGains()):
        self.gains = gains
        self._started = False
        self.underspeed = False
        self.overspeed = False
        self.height_demand_m = 0.0
        self.height_rate_demand_mps = 0.0
        self.airspeed_demand_mps = 0.0
        self.airspeed_mps = 0.0
        self._pitch_integ_rad = 0.0
        self._throttle_integ = 0.0
        self._pitch_rad = 0.0

    def reset(self, state: VehicleState) -> None:
        """Start from the current height, airspeed and pitch (the pitch integrator takes up the angle
        of attack); the throttle integrator starts at zero."""
        speed = _measured_airspeed(state)
        _, pitch, _ = quat_to_euler(state.quat)
        climb_angle = math.atan2(-float(state.vel_ned_mps[2]), max(speed, MIN_SPEED_MPS))
        self.height_demand_m = -float(state.pos_ned_m[2])
        self.height_rate_demand_mps = -float(state.vel_ned_mps[2])
        self.airspeed_demand_mps = self.airspeed_mps = speed
        self._pitch_integ_rad = pitch - climb_angle
        self._throttle_integ = 0.0
        self._pitch_rad = pitch
        self.underspeed = self.overspeed = False
        self._started = True

    def update(self, setpoint: EnergySetpoint, state: VehicleState, dt_s: float) -> PitchThrottle:
        if not self._started:
            self.reset(state)
        g = self.gains
        grav = GRAVITY_MPS2
        roll, pitch, _ = quat_to_euler(state.quat)
        height, climb = -float(state.pos_ned_m[2]), -float(state.vel_ned_mps[2])

        # Airspeed: complementary filter with the acceleration along the nose.
        has_airspeed = state.airspeed_mps == state.airspeed_mps
        if has_airspeed:
            speed_accel = _accel_along_nose_mps2(state)
            rate = speed_accel + g.TECS_SPD_OMEGA * (float(state.airspeed_mps) - self.airspeed_mps)
            self.airspeed_mps = max(0.0, self.airspeed_mps + rate * dt_s)

        ste_rate_max = g.TECS_CLMB_MAX * grav
        ste_rate_min = -(g.TECS_SINK_MAX if setpoint.landing else g.TECS_SINK_MIN) * grav
        v_min, v_max = g.AIRSPEED_MIN, g.AIRSPEED_MAX

        # Airspeed demand: clamped, moving at the acceleration half the energy rate range allows.
        v = max(self.airspeed_mps, MIN_SPEED_MPS)
        target = max(v_min, min(v_max, setpoint.airspeed_mps))
        accel_up, accel_down = 0.5 * ste_rate_max / v, 0.5 * ste_rate_min / v
        previous = max(v_min, min(v_max, self.airspeed_demand_mps))
        step = max(accel_down * dt_s, min(accel_up * dt_s, target - previous))
        self.airspeed_demand_mps = previous + step
        speed_rate_demand = step / dt_s if dt_s > 0 else 0.0
        if not has_airspeed:               # no airspeed: the kinetic energy taken as demanded, height only
            self.airspeed_mps, speed_accel = self.airspeed_demand_mps, speed_rate_demand
        speed = self.airspeed_mps
        v = max(speed, MIN_SPEED_MPS)
        self.underspeed = has_airspeed and speed < (v_min if self.underspeed else UNDERSPEED_ENTRY * v_min)
        self.overspeed = has_airspeed and speed > (OVERSPEED_EXIT * v_max if self.overspeed else v_max)

        # Height demand: approaching the setpoint within the climb/sink rates and the vertical acceleration.
        rate_target = max(-g.TECS_SINK_MAX, min(g.TECS_CLMB_MAX, setpoint.height_rate_mps + (
            setpoint.height_m - self.height_demand_m) / g.TECS_HDEM_TCONST))
        dv = g.TECS_VERT_ACC * dt_s
        self.height_rate_demand_mps += max(-dv, min(dv, rate_target - self.height_rate_demand_mps))
        self.height_demand_m += self.height_rate_demand_mps * dt_s

        spe_dem, spe = grav * self.height_demand_m, grav * height
        spe_rate_dem, spe_rate = grav * self.height_rate_demand_mps, grav * climb
        ske_dem, ske = 0.5 * self.airspeed_demand_mps ** 2, 0.5 * speed * speed
        ske_rate_dem, ske_rate = self.airspeed_demand_mps * speed_rate_demand, speed * speed_accel
        tau = g.TECS_TIME_CONST

        # Throttle from the total energy.
        thr_min, thr_max = 0.01 * g.THR_MIN, 0.01 * g.THR_MAX
        rate_per_throttle = (ste_rate_max - ste_rate_min) / max(thr_max - thr_min, 1e-3)
        if self.underspeed or setpoint.takeoff:
            throttle = thr_max
        elif self.overspeed:
            throttle = thr_min
        else:
            ste_err = (spe_dem - spe) + (ske_dem - ske)
            wanted = spe_rate_dem + ske_rate_dem + ste_err / tau
            ste_rate_dem = max(ste_rate_min, min(ste_rate_max, wanted))
            ste_rate_dem += g.TECS_RLL2THR * (1.0 / max(math.cos(roll), 0.1) - 1.0)
            unintegrated = 0.01 * g.TRIM_THROTTLE + (
                ste_rate_dem + g.TECS_THR_DAMP * (ste_rate_dem - (spe_rate + ske_rate))) / rate_per_throttle
            if ste_rate_min < wanted < ste_rate_max:   # beyond the throttle's reach the error is not trim
                self._throttle_integ = integrate_within(
                    self._throttle_integ, g.TECS_INTEG_GAIN * ste_err / (tau * rate_per_throttle) * dt_s,
                    unintegrated, thr_min - thr_max, thr_max - thr_min)
            throttle = max(thr_min, min(thr_max, unintegrated + self._throttle_integ))

        # Pitch from the energy balance.
        if not has_airspeed:
            weight = 0.0
        elif self.underspeed or self.overspeed or setpoint.takeoff:
            weight = 2.0
        else:
            weight = g.TECS_SPDWEIGHT if setpoint.speed_weight is None else setpoint.speed_weight
        w_spe, w_ske = speed_weights(weight)
        seb_err = (w_spe * spe_dem - w_ske * ske_dem) - (w_spe * spe - w_ske * ske)
        seb_rate_dem = w_spe * spe_rate_dem - w_ske * ske_rate_dem + seb_err / tau
        seb_rate = w_spe * spe_rate - w_ske * ske_rate
        pitch_max, pitch_min = math.radians(0.01 * g.LIM_PITCH_MAX), math.radians(0.01 * g.LIM_PITCH_MIN)
        unintegrated = (seb_rate_dem + g.TECS_PTCH_DAMP * (seb_rate_dem - seb_rate)) / (grav * v)
        self._pitch_integ_rad = integrate_within(
            self._pitch_integ_rad, g.TECS_INTEG_GAIN * seb_err / (grav * v * tau) * dt_s,
            unintegrated, pitch_min, pitch_max)
        pitch_dem = max(pitch_min, min(pitch_max, unintegrated + self._pitch_integ_rad))
        max_step = g.TECS_VERT_ACC / v * dt_s
        self._pitch_rad += max(-max_step, min(max_step, pitch_dem - self._pitch_rad))
        return PitchThrottle(self._pitch_rad, throttle)


def _measured_airspeed(state: VehicleState) -> float:
    """The true airspeed, or the groundspeed where there is none (NaN)."""
    speed = state.airspeed_mps
    if speed != speed:
        return math.hypot(float(state.vel_ned_mps[0]), float(state.vel_ned_mps[1]))
    return float(speed)


def _accel_along_nose_mps2(state: VehicleState) -> float:
    x, y, z, w = state.quat.tolist()
    an, ae, ad = state.accel_ned_mps2.tolist()
    return (1 - 2 * (y * y + z * z)) * an + 2 * (x * y + w * z) * ae + 2 * (x * z - w * y) * ad
