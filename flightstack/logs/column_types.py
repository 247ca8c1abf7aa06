"""The storage type of each flight-log step column, chosen from its name (flightstack/logs/README.md).

Every value is computed in float64; the log keeps all 53 bits only where a reader needs them exactly:

* ``int64``: ``t_us`` (integer time).
* ``int8``: the autopilot's small integers and flags, never NaN: ``mode``, ``armed``, ``landed``,
  ``controller``, ``nn_shadow``, ``nn_called``.
* ``float64``: what relabelling and the policy checks replay bit for bit (a float32 estimate or position
  setpoint moves a relabelled command by up to 1.4 rad/s): the estimate (``est_*``), every setpoint
  (``sp_*``), ``hover_thrust``, the loop outputs (``out_*``, ``motor_*``: the previous command is part of a
  policy's observation, and the rate loop and mixer are replayed against them to 1e-12), the policy's
  observation, action and setpoint trim (``nn_obs_*``, ``nn_act_*``, ``nn_trim_*``); time (``t_s``:
  ``rint(t_s * 1e6)`` must give the step's microsecond); and latitude and longitude (float32 is 0.4 m
  there).
* ``float32`` (7 significant digits, exact for every value float32 holds) for everything else, and so for
  any column this rule does not name: sensor readings, ground truth, wind, innovations, navigation
  figures, the policy's inference time.
"""

from __future__ import annotations

import pyarrow as pa

INT64_COLUMNS = frozenset({"t_us"})
INT8_COLUMNS = frozenset({"mode", "armed", "landed", "controller", "nn_shadow", "nn_called"})
FLOAT64_COLUMNS = frozenset({"t_s", "gps_lat_deg", "gps_lon_deg", "hover_thrust"})
FLOAT64_PREFIXES = ("est_", "sp_", "out_", "motor_", "nn_obs_", "nn_act_", "nn_trim_")
#: the types a step column may have in a format-3 log
STEP_TYPES = (pa.float64(), pa.float32(), pa.int8(), pa.int64())


def step_column_type(name: str) -> pa.DataType:
    """The Arrow type ``name`` is stored as (see the module docstring)."""
    if name in INT64_COLUMNS:
        return pa.int64()
    if name in INT8_COLUMNS:
        return pa.int8()
    if name in FLOAT64_COLUMNS or name.startswith(FLOAT64_PREFIXES):
        return pa.float64()
    return pa.float32()
