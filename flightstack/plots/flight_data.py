"""The columns the figures draw, read once from a flight log (see flightstack/logs/README.md)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from flightstack.logs.flight_log import FlightLog


@dataclass(frozen=True, slots=True)
class LogEvent:
    t_s: float
    severity: int             # MAV_SEVERITY: 0 EMERGENCY … 7 DEBUG
    text: str


@dataclass(frozen=True)
class FlightData:
    """A flight log's step columns (``columns``, float64 arrays by name), events and run metadata."""
    columns: dict[str, np.ndarray]
    events: tuple[LogEvent, ...]
    vehicle: str
    home: tuple[float, float, float]          # lat_deg, lon_deg, alt_m AMSL: the truth NED frame's origin
    name: str                                 # the log folder's name, for figure titles

    @classmethod
    def from_log(cls, log: FlightLog, name: str) -> FlightData:
        columns = {n: log.table.column(n).to_numpy() for n in log.table.column_names}
        events = tuple(LogEvent(e["t_us"] * 1e-6, e["severity"], e["text"]) for e in log.events.to_pylist())
        home = tuple(float(v) for v in log.run.get("home", (math.nan, math.nan, math.nan))[:3])
        return cls(columns, events, str(log.run.get("vehicle", "quad")), home, name)

    @property
    def t_s(self) -> np.ndarray:
        return self.columns["t_s"]

    def sampled(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(t_s, values) at the rows where column ``name`` holds a reading: sensor columns are NaN on the
        steps between their samples (GPS and battery at 10 Hz, baro and mag at 50 Hz)."""
        v = self.columns[name]
        ok = np.isfinite(v)
        return self.t_s[ok], v[ok]

    def has(self, *names: str) -> bool:
        return all(n in self.columns for n in names)

    def vec(self, prefix: str, axes: str, unit: str) -> np.ndarray:
        """Columns ``{prefix}_{axis}_{unit}`` stacked as an (N, len(axes)) array."""
        return np.column_stack([self.columns[f"{prefix}_{a}_{unit}"] for a in axes])

    def quat_xyzw(self, prefix: str) -> np.ndarray:
        """(N, 4) scalar-last quaternion columns ``{prefix}x`` … ``{prefix}w``."""
        return np.column_stack([self.columns[f"{prefix}{a}"] for a in "xyzw"])

    def euler_rad(self, quat_prefix: str) -> np.ndarray:
        """(N, 3) roll, pitch, yaw of the quaternion columns ``{quat_prefix}{x,y,z,w}`` (NaN where the
        quaternion is missing or zero)."""
        return euler_rad(self.quat_xyzw(quat_prefix))


def euler_rad(quat_xyzw: np.ndarray) -> np.ndarray:
    """Roll, pitch, yaw (ZYX, FRD body to NED) of (N, 4) scalar-last quaternions; NaN rows stay NaN."""
    out = np.full((len(quat_xyzw), 3), np.nan)
    ok = np.all(np.isfinite(quat_xyzw), axis=1) & (np.linalg.norm(quat_xyzw, axis=1) > 0.5)
    if ok.any():
        out[ok] = Rotation.from_quat(quat_xyzw[ok]).as_euler("ZYX")[:, ::-1]
    return out
