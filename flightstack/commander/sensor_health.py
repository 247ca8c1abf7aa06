"""Which sensors are present, reporting on time and producing finite values."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from flightstack.sensor_sample import SensorSample

# a sensor is unhealthy when silent for longer than this (µs)
TIMEOUT_US = {"imu": 50_000, "gps": 1_000_000, "baro": 500_000, "mag": 500_000, "battery": 2_000_000,
              "airspeed": 500_000}


@dataclass
class SensorHealth:
    last_us: dict[str, int] = field(default_factory=dict)
    bad: set[str] = field(default_factory=set)
    gps_fix_type: int = 0
    gps_num_sats: int = 0
    battery_voltage_v: float = float("nan")
    battery_current_a: float = 0.0
    battery_consumed_mah: float = 0.0
    now_us: int = 0

    def update(self, s: SensorSample) -> None:
        self.now_us = s.t_us
        self._seen("imu", s.t_us, (*s.imu.gyro_radps.tolist(), *s.imu.accel_mps2.tolist()))   # floats: 4x faster
        if s.gps is not None:
            self._seen("gps", s.t_us, (s.gps.lat_deg, s.gps.lon_deg, s.gps.alt_m))
            self.gps_fix_type, self.gps_num_sats = s.gps.fix_type, s.gps.num_sats
        if s.baro is not None:
            self._seen("baro", s.t_us, (s.baro.pressure_pa,))
        if s.mag is not None:
            self._seen("mag", s.t_us, tuple(s.mag.field_gauss.tolist()))
        if s.battery is not None:
            self._seen("battery", s.t_us, (s.battery.voltage_v,))
            self.battery_voltage_v = s.battery.voltage_v
            self.battery_current_a = s.battery.current_a
            self.battery_consumed_mah = s.battery.consumed_mah
        if s.airspeed is not None:
            self._seen("airspeed", s.t_us, (s.airspeed.differential_pressure_pa,))

    def _seen(self, name: str, t_us: int, values: tuple[float, ...]) -> None:
        self.last_us[name] = t_us
        if math.isfinite(sum(values)):          # NaN and ±inf propagate through the sum
            self.bad.discard(name)
        else:
            self.bad.add(name)

    def present(self, name: str) -> bool:
        return name in self.last_us

    def healthy(self, name: str) -> bool:
        last = self.last_us.get(name)
        return last is not None and name not in self.bad and self.now_us - last <= TIMEOUT_US[name]
