"""Wind at the vehicle: a steady wind plus three-axis first-order Gauss-Markov gusts.

Steady wind uses the meteorological convention: ``from_dir_deg`` is the direction the wind blows
*from* (0° = from the north, so the vector points south; 90° = from the east, pointing west).

Each gust axis is ``x[k+1] = a x[k] + σ sqrt(1 − a²) n[k]`` with ``a = exp(−dt/τ)`` and ``n`` standard
normal: the exact discretisation of a first-order Gauss-Markov process with correlation time ``τ`` and
stationary standard deviation ``σ``, started from its stationary distribution. The vertical gust
standard deviation is half the horizontal one: the low-altitude ratio σ_w/σ_u ≈ 0.5 of the
MIL-F-8785C / MIL-HDBK-1797 turbulence model at a few tens of metres above ground.

Samples are produced in blocks, so a call to :meth:`Wind.sample` is an index into a pre-computed array.
The recursion runs on Python floats, in the order of operations of ``scipy.signal.lfilter`` (the same bits):
a block of 4096 steps costs about a millisecond every 10 sim seconds, and importing ``scipy.signal`` for it
cost a third of the SITL's start-up.
"""

from __future__ import annotations

import math

import numpy as np

VERTICAL_GUST_RATIO = 0.5
BLOCK_STEPS = 4096


class Wind:
    """Wind in NED (m/s), one sample per physics step of ``dt_s``."""

    def __init__(self, speed_mps: float, from_dir_deg: float, gust_mps: float, rng: np.random.Generator,
                 dt_s: float, correlation_time_s: float = 2.0):
        if speed_mps < 0 or gust_mps < 0 or dt_s <= 0 or correlation_time_s <= 0:
            raise ValueError("wind speed, gust, dt and correlation time must be non-negative / positive")
        from_rad = math.radians(from_dir_deg)
        # Blowing from from_dir_deg, so pointing the opposite way.
        self.steady_ned_mps = -speed_mps * np.array([math.cos(from_rad), math.sin(from_rad), 0.0])
        self._sigma_mps = gust_mps * np.array([1.0, 1.0, VERTICAL_GUST_RATIO])
        self._a = math.exp(-dt_s / correlation_time_s)
        self._rng = rng
        self._gust_mps = self._sigma_mps * rng.standard_normal(3)     # stationary start
        self._block = np.empty((0, 3))
        self._next = 0

    def set(self, speed_mps: float, from_dir_deg: float, gust_mps: float) -> None:
        """Change the steady wind (a step, from the next sample) and the gust σ; the gusts continue from
        their present value (they relax to the new σ over the correlation time)."""
        if speed_mps < 0 or gust_mps < 0:
            raise ValueError("wind speed and gust must be non-negative")
        if self._next:
            self._gust_mps = self._block[self._next - 1] - self.steady_ned_mps
        from_rad = math.radians(from_dir_deg)
        self.steady_ned_mps = -speed_mps * np.array([math.cos(from_rad), math.sin(from_rad), 0.0])
        self._sigma_mps = gust_mps * np.array([1.0, 1.0, VERTICAL_GUST_RATIO])
        self._block = np.empty((0, 3))
        self._next = 0

    def sample(self) -> np.ndarray:
        """Wind vector NED (m/s) for the next physics step. The array is read-only; it is not reused."""
        if self._next == len(self._block):
            self._refill()
        row = self._block[self._next]
        self._next += 1
        return row

    def _refill(self) -> None:
        a = self._a
        drive = self._rng.standard_normal((BLOCK_STEPS, 3)) * (self._sigma_mps * math.sqrt(1.0 - a * a))
        gust = np.array([_first_order(a, axis, a * start) for axis, start in zip(drive.T.tolist(),
                                                                                 self._gust_mps.tolist())]).T
        self._gust_mps = gust[-1].copy()
        block = gust + self.steady_ned_mps
        block.flags.writeable = False
        self._block = block
        self._next = 0


def _first_order(a: float, drive: list[float], carried: float) -> list[float]:
    """``x[k] = drive[k] + a x[k-1]`` with ``a x[-1] = carried``: lfilter's direct form II transposed for
    b = [1], a = [1, −a], operation for operation."""
    out, z = [], carried
    for d in drive:
        x = d + z
        out.append(x)
        z = a * x
    return out
