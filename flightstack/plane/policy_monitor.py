"""The fixed wing's safety monitor: whether a surfaces policy may go on flying this attitude step.

Each check returns the reason for a fallback (the text after "NN fallback: ") or None, on Python floats
(they run at 100 Hz in the flight loop). The envelope is the multicopter monitor's
(:mod:`flightstack.policy.safety_monitor`) in the plane's terms: the action must be finite and within the
surfaces' ±1 throw; the estimate valid, the bank and pitch within ``NN_MAX_ATT_ERR`` beyond the limits the
PID's own setpoints keep to (``LIM_ROLL_CD``, ``LIM_PITCH_MIN`` … ``LIM_PITCH_MAX``) and the body rate (norm)
below ``NN_MAX_RATE``. (Not the error to the setpoint, as for a multicopter: a fixed wing's bank setpoint
steps by up to twice the bank limit when L1 reverses a turn, and the PID sees that error too.) The inference timing is the shared
:class:`~flightstack.policy.safety_monitor.InferenceTimer`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence


def check_surfaces(action: Sequence[float]) -> str | None:
    """Finite and within ±1 (the PID loop's own limits)."""
    values = [float(a) for a in action]
    if not all(math.isfinite(a) for a in values):
        return f"policy output not finite ({', '.join(f'{a:g}' for a in values)})"
    if max(abs(a) for a in values) > 1.0 + 1e-6:
        return f"policy output outside the ±1 surface throw ({', '.join(f'{a:.3f}' for a in values)})"
    return None


def check_attitude(valid: bool, roll_rad: float, pitch_rad: float, rate_frd_radps: Sequence[float],
                   roll_max_rad: float, pitch_min_rad: float, pitch_max_rad: float,
                   max_rate_radps: float) -> str | None:
    """The estimate valid, the bank, pitch and body rate inside the envelope."""
    if not valid:
        return "state estimate invalid"
    if not abs(roll_rad) <= roll_max_rad:
        return f"bank {math.degrees(roll_rad):.1f} deg beyond ±{math.degrees(roll_max_rad):.0f} deg"
    if not pitch_min_rad <= pitch_rad <= pitch_max_rad:
        return (f"pitch {math.degrees(pitch_rad):.1f} deg outside {math.degrees(pitch_min_rad):.0f} … "
                f"{math.degrees(pitch_max_rad):.0f} deg")
    p, q, r = (float(w) for w in rate_frd_radps)
    rate = math.sqrt(p * p + q * q + r * r)
    if not rate <= max_rate_radps:
        return f"body rate {math.degrees(rate):.0f} deg/s > {math.degrees(max_rate_radps):.0f} deg/s"
    return None
