"""All simulated sensors of one vehicle, sampled every physics step into a :class:`SensorSample`.

The IMU reads every step; baro, mag, airspeed and the battery monitor read on their own fixed-rate
schedules (the first reading at the first step); the GPS keeps its own epoch and latency clock. Each sensor
draws from its own Generator, spawned from the caller's in a fixed order, so adding or enabling one sensor
never changes another's noise.
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from flightstack.sensor_sample import BatterySample, SensorSample
from sitl.airspeed import AirspeedConfig, AirspeedSensor
from sitl.baro import Baro, BaroConfig
from sitl.gps import Gps, GpsConfig
from sitl.imu import Imu, ImuConfig
from sitl.mag import Mag, MagConfig
from sitl.vehicle import TruthState

_NEVER_US = sys.maxsize


class BatteryReading(Protocol):
    """What the battery model exposes (duck-typed: any object with these attributes)."""
    voltage_v: float
    current_a: float
    consumed_mah: float


@dataclass(slots=True)
class BatteryMonitorConfig:
    """Power-module (voltage divider + shunt/Hall current sensor) figures, assumed: ±10 mV and ±50 mA 1σ
    noise; the consumed charge is passed through from the battery model."""
    rate_hz: float = 10.0            # Hz
    voltage_noise_v: float = 0.01    # V, white, 1σ
    current_noise_a: float = 0.05    # A, white, 1σ

    def __post_init__(self) -> None:
        if self.rate_hz <= 0 or self.voltage_noise_v < 0 or self.current_noise_a < 0:
            raise ValueError("BatteryMonitorConfig: rate_hz must be > 0, noises >= 0")


class BatteryMonitor:
    """One reading per :meth:`measure` call."""

    __slots__ = ("config", "period_us", "_rng")

    def __init__(self, config: BatteryMonitorConfig, rng: np.random.Generator):
        self.config = config
        self.period_us = round(1e6 / config.rate_hz)
        self._rng = rng

    def measure(self, battery: BatteryReading) -> BatterySample:
        n_v, n_a = self._rng.standard_normal(2).tolist()
        return BatterySample(battery.voltage_v + self.config.voltage_noise_v * n_v,
                             battery.current_a + self.config.current_noise_a * n_a, battery.consumed_mah)


@dataclass(slots=True)
class SensorConfig:
    """Every sensor figure and rate of the suite; change any field before building a :class:`SensorSuite`
    (the sensors derive their constants once, at construction). The IMU rate is the physics rate."""
    imu: ImuConfig = field(default_factory=ImuConfig)
    gps: GpsConfig = field(default_factory=GpsConfig)
    baro: BaroConfig = field(default_factory=BaroConfig)
    mag: MagConfig = field(default_factory=MagConfig)
    airspeed: AirspeedConfig = field(default_factory=AirspeedConfig)
    battery: BatteryMonitorConfig = field(default_factory=BatteryMonitorConfig)


def next_due_us(due_us: int, period_us: int, t_us: int) -> int:
    """One period after the last due time, re-phased to ``t_us`` if the caller skipped more than a period
    (a run resumed late), so a sensor never bursts to catch up."""
    due_us += period_us
    return due_us if due_us > t_us else t_us + period_us


class SensorSuite:
    """Sensors of one vehicle. ``imu``, ``gps``, ``baro``, ``mag``, ``airspeed`` and ``battery`` are exposed
    for fault injection (e.g. ``suite.gps.inject_glitch(...)``, ``suite.mag.bias_gauss[:] = ...``);
    ``fault``, when set, edits every sample before it is returned (``sitl.faults``' SIM_* sensor faults)."""

    __slots__ = ("config", "imu", "gps", "baro", "mag", "airspeed", "battery", "fault",
                 "_baro_due_us", "_mag_due_us", "_airspeed_due_us", "_battery_due_us")

    def __init__(self, config: SensorConfig, home: tuple[float, float, float], rng: np.random.Generator,
                 physics_dt_us: int):
        self.config = config
        # Fixed spawn order: append new sensors at the end so existing streams stay the same.
        imu_rng, gps_rng, baro_rng, mag_rng, airspeed_rng, battery_rng = rng.spawn(6)
        home_alt_m = home[2]
        self.imu = Imu(config.imu, imu_rng, physics_dt_us)
        self.gps = Gps(config.gps, home, gps_rng)
        self.baro = Baro(config.baro, home_alt_m, baro_rng)
        self.mag = Mag(config.mag, mag_rng)
        self.airspeed = AirspeedSensor(config.airspeed, home_alt_m, airspeed_rng)
        self.battery = BatteryMonitor(config.battery, battery_rng)
        self.fault: Callable[[SensorSample, TruthState], None] | None = None
        self._baro_due_us = 0
        self._mag_due_us = 0
        self._airspeed_due_us = 0 if config.airspeed.enabled else _NEVER_US
        self._battery_due_us = 0

    def sample(self, t_us: int, truth: TruthState, battery: BatteryReading | None) -> SensorSample:
        """Readings for the physics step at ``t_us``: IMU always, the others when due (else None).
        ``battery`` None (no battery model) gives no battery readings."""
        baro = mag = gps = airspeed = battery_sample = None
        if t_us >= self._baro_due_us:
            self._baro_due_us = next_due_us(self._baro_due_us, self.baro.period_us, t_us)
            baro = self.baro.measure(truth)
        if t_us >= self._mag_due_us:
            self._mag_due_us = next_due_us(self._mag_due_us, self.mag.period_us, t_us)
            mag = self.mag.measure(truth)
        if t_us >= self.gps.due_us:
            gps = self.gps.read(t_us, truth)
        if t_us >= self._airspeed_due_us:
            self._airspeed_due_us = next_due_us(self._airspeed_due_us, self.airspeed.period_us, t_us)
            airspeed = self.airspeed.measure(truth)
        if t_us >= self._battery_due_us and battery is not None:
            self._battery_due_us = next_due_us(self._battery_due_us, self.battery.period_us, t_us)
            battery_sample = self.battery.measure(battery)
        sample = SensorSample(t_us, self.imu.read(truth), gps, baro, mag, battery_sample, airspeed)
        if self.fault is not None:
            self.fault(sample, truth)
        return sample
