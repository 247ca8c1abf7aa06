"""Telemetry onto one time base, for the log importers (:mod:`~flightstack.learning.tlog_import`,
:mod:`~flightstack.learning.ulog_import`): the rows whose time advances, each other stream's latest sample
at those times (zero-order hold) and the rate the rows come at."""

from __future__ import annotations

import math

import numpy as np


def advancing(t: np.ndarray) -> np.ndarray:
    """Mask of the samples later than every sample before them (time must advance)."""
    return t > np.concatenate(([-np.inf], np.maximum.accumulate(t)[:-1]))


def hold_latest(stamps: np.ndarray, values: np.ndarray, at: np.ndarray) -> np.ndarray:
    """``[len(at), k]`` float64: for each time of ``at``, the row of ``values`` ``[n, k]`` whose stamp is the
    latest at or before it (``stamps`` in any order; equal stamps keep their order); NaN before the first."""
    order = np.argsort(stamps, kind="stable")
    index = np.searchsorted(stamps[order], at, side="right") - 1
    held = np.asarray(values, dtype=np.float64)[order][np.maximum(index, 0)]
    held[index < 0] = np.nan
    return held


def median_rate_hz(t_s: np.ndarray) -> float:
    """Rows per second from the median spacing of ``t_s``; NaN with fewer than two rows."""
    return float(1.0 / np.median(np.diff(t_s))) if len(t_s) > 1 else math.nan
