"""The estimator's innovations and test ratios, held from one reading to the next for the flight log.

An innovation is measured − predicted, in the reading's own units: GPS position NED (m) and velocity NED
(m/s), baro height up (m), compass heading (rad), true airspeed (m/s) and the synthetic sideslip's body-y
air velocity (m/s). A test ratio is |innovation| / (gate × innovation standard deviation) of the last
reading of a stream (one ratio per fusion group, as :data:`~flightstack.estimation.health.SENSORS`):
above 1 the reading was rejected. Every value is NaN until its stream's first reading; PX4's
``estimator_innovations`` and ``estimator_innovation_test_ratios`` topics hold the same figures.
"""

from __future__ import annotations

import numpy as np

from flightstack.estimation.health import SENSORS

#: innovations of the scalar readings, by stream: (stream, log column)
SCALAR_INNOVATIONS = (("baro", "innov_baro_m"), ("mag", "innov_mag_rad"), ("tas", "innov_tas_mps"),
                      ("beta", "innov_beta_mps"))
GPS_INNOVATIONS = ("innov_gps_pos_n_m", "innov_gps_pos_e_m", "innov_gps_pos_d_m",
                   "innov_gps_vel_n_mps", "innov_gps_vel_e_mps", "innov_gps_vel_d_mps")
#: the flight-log columns, in the order of an estimator's ``innovations`` array
INNOVATION_COLUMNS = (GPS_INNOVATIONS + tuple(column for _, column in SCALAR_INNOVATIONS)
                      + tuple(f"innov_ratio_{sensor}" for sensor in SENSORS))

GPS_SLOT = slice(0, len(GPS_INNOVATIONS))
SCALAR_SLOT = {stream: INNOVATION_COLUMNS.index(column) for stream, column in SCALAR_INNOVATIONS}
RATIO_SLOT = {sensor: INNOVATION_COLUMNS.index(f"innov_ratio_{sensor}") for sensor in SENSORS}


def empty_innovations() -> np.ndarray:
    """The record of an estimator that has fused nothing (or fuses nothing: ``--state truth``)."""
    return np.full(len(INNOVATION_COLUMNS), np.nan)
