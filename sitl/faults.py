"""Fault injection: ArduPilot-style ``SIM_*`` parameters in the vehicle's own parameter table, and PX4's
MAV_CMD_INJECT_FAILURE (the autopilot's :class:`~flightstack.failure_injection.FailureInjector`).

The simulator registers these parameters when it builds the simulation, as ArduPilot SITL's SIM_ set sits
in the vehicle's list, so ``param set SIM_GPS_DISABLE 1`` from MAVProxy or a PARAM_SET from pymavlink
reaches them through the autopilot's parameter service. INJECT_FAILURE sets the same parameters, so the
ground station sees every fault as a parameter value. Faults act on the simulated world, never on the
autopilot: the sensors' outputs, the rotors' thrust, the battery, the wind and the MAVLink links.

==================  ======  =========================================================================
parameter           unit    fault
==================  ======  =========================================================================
SIM_ENGINE_FAIL     mask    motors failed, bit 0 = motor 1 (ArduPilot's mask; the plane has one)
SIM_ENGINE_MUL              thrust (the plane: shaft power) multiplier of the failed motors, 0 dead … 1
SIM_GPS_DISABLE             1: the receiver sends nothing
SIM_GPS_GLITCH_X/Y  deg     latitude / longitude offset of every fix (ArduPilot's degrees)
SIM_GPS_GLITCH_Z    m       altitude offset of every fix
SIM_MAG1_FAIL               1: the compass sends nothing
SIM_MAG_ERROR       deg     heading error: the earth field is rotated by it
SIM_MAG1_OFS_X/Y/Z  mGauss  hard-iron offset added in body FRD
SIM_BARO_DISABLE            1: the barometer sends nothing
SIM_BARO_DRIFT      m/s     barometric altitude drifts up at this rate from when it is set
SIM_BARO_GLITCH     m       barometric altitude offset
SIM_GYR1_RND        deg/s   extra white gyro noise, 1σ per axis per sample
SIM_ACC1_RND        m/s^2   extra white accelerometer noise, 1σ per axis per sample
SIM_BATT_RES_OHM    ohm     extra series resistance (a failing cell or connector): the pack sags under load
SIM_WIND_SPD/DIR    m/s,deg steady wind and the direction it blows from (a step when changed)
SIM_WIND_TURB       m/s     gust 1σ (the turbulence of ``sitl.wind``)
SIM_LINK_LOSS       %       each MAVLink datagram, either way, is lost with this probability
SIM_LINK_DELAY      ms      each MAVLink datagram, either way, is held this long (wall time)
==================  ======  =========================================================================

MAV_CMD_INJECT_FAILURE (param1 FAILURE_UNIT, param2 FAILURE_TYPE, param3 instance, 0 = all; OK clears):
GPS OFF / WRONG (a 50 m jump north), MAG OFF / WRONG (60° heading error), BARO OFF / WRONG (20 m offset),
GYRO and ACCEL GARBAGE (5 °/s, 3 m/s² of noise), BATTERY WRONG (0.4 Ω of sag), MOTOR OFF / WRONG (70 %
thrust; instance = motor number), MAVLINK_SIGNAL OFF (all lost), INTERMITTENT (half lost), DELAYED (0.5 s).
Any other pair is UNSUPPORTED, as PX4 answers a failure its simulator does not model.

SIM_BATT_RES_OHM and SIM_LINK_* have no ArduPilot counterpart; the others follow ArduPilot's meanings
(for SIM_MAG_ERROR and the noise figures, in this simulator's own sensor model). Extra noise draws from
its own generator (the simulation seed's fourth stream), so a run without faults is unchanged by them.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as m

from flightstack.command_result import CommandResult, Result, denied
from flightstack.frames import ned_to_geodetic
from flightstack.params import ParamDef as P
from flightstack.sensor_sample import SensorSample
from sitl.baro import isa_pressure_pa
from sitl.link_faults import LinkFaults
from sitl.vehicle import TruthState

if TYPE_CHECKING:
    from sitl.simulation import Simulation

FAULT_STREAM = 3                      # the seed's spawn key for fault noise (0-2: vehicle, sensors, wind)
MOTOR_DEGRADED_MUL = 0.7              # INJECT_FAILURE motor WRONG: thrust left
GPS_WRONG_JUMP_M = 50.0               # INJECT_FAILURE GPS WRONG: the fix jumps this far north
MAG_WRONG_DEG = 60.0                  # INJECT_FAILURE MAG WRONG: heading error
BARO_WRONG_M = 20.0                   # INJECT_FAILURE BARO WRONG: altitude offset
GYRO_GARBAGE_DPS = 5.0                # INJECT_FAILURE GYRO GARBAGE: extra noise (≈ 30× the sensor's own)
ACCEL_GARBAGE_MPS2 = 3.0              # INJECT_FAILURE ACCEL GARBAGE: extra noise (heavy vibration)
BATTERY_WRONG_OHM = 0.4               # INJECT_FAILURE BATTERY WRONG: sag resistance
LINK_INTERMITTENT_PCT = 50.0
LINK_DELAYED_MS = 500.0
_MOTOR_PARAMS = ("SIM_ENGINE_FAIL", "SIM_ENGINE_MUL")


def sim_params(motor_count: int, wind_speed_mps: float, wind_from_deg: float, gust_mps: float) -> list[P]:
    """The SIM_* set for a vehicle with ``motor_count`` simulated motors (0: no motor faults), the wind
    defaults being the configured wind."""
    motors = [P("SIM_ENGINE_FAIL", 0, 0, 2 ** motor_count - 1, "", "failed motors, bit 0 = motor 1", integer=True),
              P("SIM_ENGINE_MUL", 0.0, 0.0, 1.0, "", "thrust multiplier of the failed motors")] if motor_count else []
    return motors + [
        P("SIM_GPS_DISABLE", 0, 0, 1, "", "1: GPS sends nothing", integer=True),
        P("SIM_GPS_GLITCH_X", 0.0, -1.0, 1.0, "deg", "GPS latitude offset"),
        P("SIM_GPS_GLITCH_Y", 0.0, -1.0, 1.0, "deg", "GPS longitude offset"),
        P("SIM_GPS_GLITCH_Z", 0.0, -1000.0, 1000.0, "m", "GPS altitude offset"),
        P("SIM_MAG1_FAIL", 0, 0, 1, "", "1: compass sends nothing", integer=True),
        P("SIM_MAG_ERROR", 0.0, -180.0, 180.0, "deg", "compass heading error"),
        P("SIM_MAG1_OFS_X", 0.0, -2000.0, 2000.0, "mGauss", "compass hard-iron offset, body forward"),
        P("SIM_MAG1_OFS_Y", 0.0, -2000.0, 2000.0, "mGauss", "compass hard-iron offset, body right"),
        P("SIM_MAG1_OFS_Z", 0.0, -2000.0, 2000.0, "mGauss", "compass hard-iron offset, body down"),
        P("SIM_BARO_DISABLE", 0, 0, 1, "", "1: barometer sends nothing", integer=True),
        P("SIM_BARO_DRIFT", 0.0, -10.0, 10.0, "m/s", "barometric altitude drift rate"),
        P("SIM_BARO_GLITCH", 0.0, -1000.0, 1000.0, "m", "barometric altitude offset"),
        P("SIM_GYR1_RND", 0.0, 0.0, 100.0, "deg/s", "extra gyro white noise, 1 sigma"),
        P("SIM_ACC1_RND", 0.0, 0.0, 50.0, "m/s^2", "extra accelerometer white noise, 1 sigma"),
        P("SIM_BATT_RES_OHM", 0.0, 0.0, 10.0, "ohm", "extra battery series resistance (sag)"),
        P("SIM_WIND_SPD", wind_speed_mps, 0.0, 50.0, "m/s", "steady wind speed"),
        P("SIM_WIND_DIR", wind_from_deg % 360.0, 0.0, 360.0, "deg", "direction the wind blows from"),
        P("SIM_WIND_TURB", gust_mps, 0.0, 20.0, "m/s", "wind gust 1 sigma"),
        P("SIM_LINK_LOSS", 0.0, 0.0, 100.0, "%", "MAVLink datagram loss, both ways"),
        P("SIM_LINK_DELAY", 0.0, 0.0, 10000.0, "ms", "MAVLink datagram latency, both ways"),
    ]


class SimFaults:
    """The SIM_* parameters of one :class:`~sitl.simulation.Simulation`, applied as they change; also the
    autopilot's failure injector. The Simulation builds it once its world and autopilot exist (the values
    may come from the parameter file) and calls :meth:`attach_link` when MAVLink starts."""

    def __init__(self, sim: Simulation):
        self.sim = sim
        self.params = params = sim.params
        self._motor_count = sim.vehicle.motor_count
        w = sim.config.wind
        params.register(sim_params(self._motor_count, w.speed_mps, w.from_dir_deg, w.gust_mps))
        if w.speed_mps or w.gust_mps:                 # a wind given in the config wins over a saved SIM_WIND_*
            for name, value in (("SIM_WIND_SPD", w.speed_mps), ("SIM_WIND_DIR", w.from_dir_deg % 360.0),
                                ("SIM_WIND_TURB", w.gust_mps)):
                params.set(name, value, persist=False)
        self.rng = np.random.default_rng(np.random.SeedSequence(sim.config.seed, spawn_key=(FAULT_STREAM,)))
        self.link = LinkFaults(self.rng)
        self._endpoint = None
        self._home = sim.config.home
        self._base_resistance_ohm = sim.battery.internal_resistance_ohm
        self._base_mag_bias_gauss = sim.sensors.mag.bias_gauss.copy()
        self._baro_drift_m = 0.0              # drift accumulated up to _baro_drift_since_us
        self._baro_drift_since_us = 0
        self._gyro_rnd_radps = self._accel_rnd_mps2 = 0.0
        self._drift_rate_mps = 0.0
        for name in params.names():
            if name.startswith("SIM_"):
                self._changed(name, params[name])
        params.on_change(self._changed)

    # ------------------------------------------------------------------ parameters → the world
    def _changed(self, name: str, value: float) -> None:
        if not name.startswith("SIM_"):
            return
        p, sim = self.params, self.sim
        if name in _MOTOR_PARAMS:
            mask, mul = int(p["SIM_ENGINE_FAIL"]), p["SIM_ENGINE_MUL"]
            sim.vehicle.set_thrust_scale(tuple(mul if mask >> i & 1 else 1.0 for i in range(self._motor_count)))
        elif name.startswith("SIM_WIND_"):
            sim.wind.set(p["SIM_WIND_SPD"], p["SIM_WIND_DIR"], p["SIM_WIND_TURB"])
        elif name == "SIM_BATT_RES_OHM":
            sim.battery.internal_resistance_ohm = self._base_resistance_ohm + value
        elif name == "SIM_MAG_ERROR":
            sim.sensors.mag.inject_heading_bias_deg(value)
        elif name.startswith("SIM_MAG1_OFS_"):
            offset = np.array([p["SIM_MAG1_OFS_X"], p["SIM_MAG1_OFS_Y"], p["SIM_MAG1_OFS_Z"]]) * 1e-3
            sim.sensors.mag.bias_gauss[:] = self._base_mag_bias_gauss + offset
        elif name.startswith("SIM_LINK_"):
            self.link.set(p["SIM_LINK_LOSS"] * 0.01, p["SIM_LINK_DELAY"] * 1e-3)
            self._link_faults_on()
        elif name == "SIM_BARO_DRIFT":
            self._baro_drift_m = self._baro_drift(sim.t_us)
            self._baro_drift_since_us, self._drift_rate_mps = sim.t_us, value
        self._gyro_rnd_radps = math.radians(p["SIM_GYR1_RND"])
        self._accel_rnd_mps2 = p["SIM_ACC1_RND"]
        sensor_faults = (p["SIM_GPS_DISABLE"] or p["SIM_GPS_GLITCH_X"] or p["SIM_GPS_GLITCH_Y"]
                         or p["SIM_GPS_GLITCH_Z"] or p["SIM_MAG1_FAIL"] or p["SIM_BARO_DISABLE"]
                         or self._drift_rate_mps or self._baro_drift_m or p["SIM_BARO_GLITCH"]
                         or self._gyro_rnd_radps or self._accel_rnd_mps2)
        sim.sensors.fault = self._apply if sensor_faults else None

    def _baro_drift(self, t_us: int) -> float:
        return self._baro_drift_m + self._drift_rate_mps * (t_us - self._baro_drift_since_us) * 1e-6

    def _apply(self, s: SensorSample, truth: TruthState) -> None:
        """Edit one sample as the active sensor faults say (SensorSuite.fault)."""
        p = self.params
        if s.gps is not None:
            if p["SIM_GPS_DISABLE"]:
                s.gps = None
            else:
                s.gps.lat_deg += p["SIM_GPS_GLITCH_X"]
                s.gps.lon_deg += p["SIM_GPS_GLITCH_Y"]
                s.gps.alt_m += p["SIM_GPS_GLITCH_Z"]
        if s.mag is not None and p["SIM_MAG1_FAIL"]:
            s.mag = None
        if s.baro is not None:
            if p["SIM_BARO_DISABLE"]:
                s.baro = None
            else:
                alt_m = self._home[2] - float(truth.pos_ned_m[2])
                offset_m = p["SIM_BARO_GLITCH"] + self._baro_drift(s.t_us)
                s.baro.pressure_pa += isa_pressure_pa(alt_m + offset_m) - isa_pressure_pa(alt_m)
        if self._gyro_rnd_radps:
            s.imu.gyro_radps += self.rng.standard_normal(3) * self._gyro_rnd_radps
        if self._accel_rnd_mps2:
            s.imu.accel_mps2 += self.rng.standard_normal(3) * self._accel_rnd_mps2

    def attach_link(self, endpoint) -> None:
        """The endpoint whose links SIM_LINK_* act on; untouched until a link fault is first set."""
        self._endpoint = endpoint
        self._link_faults_on()

    def _link_faults_on(self) -> None:
        """Put the link faults between the endpoint and its sockets, with a step hook that releases held
        datagrams, once a link fault is set (then for good)."""
        if self._endpoint is not None and not self.link.attached and (self.link.loss_frac or self.link.delay_s):
            self.link.attach(self._endpoint)
            self.sim.step_hooks.append(lambda sim: self.link.poll())

    # ------------------------------------------------------------------ MAV_CMD_INJECT_FAILURE
    def inject(self, unit: int, failure_type: int, instance: int) -> CommandResult:
        """PX4's failure units and types, as SIM_* values; the result's reason names the fault."""
        unit_entry, type_entry = m.enums["FAILURE_UNIT"].get(unit), m.enums["FAILURE_TYPE"].get(failure_type)
        if unit_entry is None or type_entry is None:
            return denied("unknown failure unit or type")
        what = f"{unit_entry.name.removeprefix('FAILURE_UNIT_')} {type_entry.name.removeprefix('FAILURE_TYPE_')}"
        if unit == m.FAILURE_UNIT_SYSTEM_MOTOR:
            changes = self._motor_failure(failure_type, instance)
        elif instance > 1:
            return denied(f"one {unit_entry.name.removeprefix('FAILURE_UNIT_')} only (instance 0 or 1)")
        else:
            changes = self._failure_changes(unit, failure_type)
        if isinstance(changes, CommandResult):
            return changes
        if changes is None:
            return CommandResult(Result.UNSUPPORTED, f"{what} not simulated")
        for name, value in changes.items():
            self.params.set(name, value, persist=False)
        return CommandResult(Result.ACCEPTED, what + (f" (motor {instance})" if instance and
                                                      unit == m.FAILURE_UNIT_SYSTEM_MOTOR else ""))

    def _failure_changes(self, unit: int, ftype: int) -> dict[str, float] | None:
        ok, off, wrong = ftype == m.FAILURE_TYPE_OK, ftype == m.FAILURE_TYPE_OFF, ftype == m.FAILURE_TYPE_WRONG
        if unit == m.FAILURE_UNIT_SENSOR_GPS and (ok or off or wrong):
            jump = ned_to_geodetic(np.array([GPS_WRONG_JUMP_M if wrong else 0.0, 0.0, 0.0]), self._home)
            return {"SIM_GPS_DISABLE": float(off), "SIM_GPS_GLITCH_X": jump[0] - self._home[0],
                    "SIM_GPS_GLITCH_Y": 0.0, "SIM_GPS_GLITCH_Z": 0.0}
        if unit == m.FAILURE_UNIT_SENSOR_MAG and (ok or off or wrong):
            return {"SIM_MAG1_FAIL": float(off), "SIM_MAG_ERROR": MAG_WRONG_DEG if wrong else 0.0}
        if unit == m.FAILURE_UNIT_SENSOR_BARO and (ok or off or wrong):
            return {"SIM_BARO_DISABLE": float(off), "SIM_BARO_GLITCH": BARO_WRONG_M if wrong else 0.0,
                    "SIM_BARO_DRIFT": 0.0}
        garbage = ftype == m.FAILURE_TYPE_GARBAGE
        if unit == m.FAILURE_UNIT_SENSOR_GYRO and (ok or garbage):
            return {"SIM_GYR1_RND": GYRO_GARBAGE_DPS if garbage else 0.0}
        if unit == m.FAILURE_UNIT_SENSOR_ACCEL and (ok or garbage):
            return {"SIM_ACC1_RND": ACCEL_GARBAGE_MPS2 if garbage else 0.0}
        if unit == m.FAILURE_UNIT_SYSTEM_BATTERY and (ok or wrong):
            return {"SIM_BATT_RES_OHM": BATTERY_WRONG_OHM if wrong else 0.0}
        if unit == m.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL:
            loss = {m.FAILURE_TYPE_OK: 0.0, m.FAILURE_TYPE_OFF: 100.0,
                    m.FAILURE_TYPE_INTERMITTENT: LINK_INTERMITTENT_PCT, m.FAILURE_TYPE_DELAYED: 0.0}.get(ftype)
            if loss is not None:
                return {"SIM_LINK_LOSS": loss,
                        "SIM_LINK_DELAY": LINK_DELAYED_MS if ftype == m.FAILURE_TYPE_DELAYED else 0.0}
        return None

    def _motor_failure(self, ftype: int, instance: int) -> dict[str, float] | CommandResult | None:
        if not self._motor_count:
            return None
        if instance > self._motor_count:
            return denied(f"motor {instance}: this vehicle has {self._motor_count}")
        bits = (1 << (instance - 1)) if instance else (1 << self._motor_count) - 1
        mask = int(self.params["SIM_ENGINE_FAIL"])
        if ftype == m.FAILURE_TYPE_OK:
            return {"SIM_ENGINE_FAIL": mask & ~bits}
        mul = {m.FAILURE_TYPE_OFF: 0.0, m.FAILURE_TYPE_WRONG: MOTOR_DEGRADED_MUL}.get(ftype)
        return None if mul is None else {"SIM_ENGINE_MUL": mul, "SIM_ENGINE_FAIL": mask | bits}
