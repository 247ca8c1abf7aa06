"""Disturbance events: how a flight log marks what its rigid-body physics does not explain.

A test rig (the SITL corpus's throws and payload) or an operator logs an event whose text starts with
``Disturbance:`` when an outside force or a mass change acts on the vehicle::

    Disturbance: throw for 0.05 s (dv 1.62 m/s, dw 2.71 rad/s)     transient: its span is given
    Disturbance: payload +0.143 kg                                 lasting: from then on

A kind followed by ``for <seconds> s`` is transient (an impulse, a push); without it the change lasts
to the end of the flight (a payload picked up or dropped changes the mass for good). Whatever follows is
free text. Consumers that fit the vehicle's physics (``flightstack sysid``) leave those spans out.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from dataclasses import dataclass

PREFIX = "Disturbance:"
SEVERITY = 5                       # MAV_SEVERITY_NOTICE
_PATTERN = re.compile(rf"^{PREFIX}\s*(?P<kind>\w+)(?:\s+for\s+(?P<span_s>[0-9.eE+-]+)\s*s\b)?")


@dataclass(frozen=True)
class Disturbance:
    t_s: float                     # when it started (log time)
    kind: str                      # "throw", "payload", ...
    span_s: float                  # how long it acts; inf: to the end of the flight
    text: str                      # the whole event text

    @property
    def lasting(self) -> bool:
        return math.isinf(self.span_s)


def throw_text(span_s: float, dv_mps: float, dw_radps: float) -> str:
    return f"{PREFIX} throw for {span_s:g} s (dv {dv_mps:.2f} m/s, dw {dw_radps:.2f} rad/s)"


def payload_text(delta_kg: float) -> str:
    return f"{PREFIX} payload {delta_kg:+.3f} kg"


def disturbances(events: Iterable[dict]) -> list[Disturbance]:
    """The disturbance events among a log's events (dicts with ``t_us`` and ``text``, as in
    ``read_flight_log(...).events.to_pylist()`` or a dataset flight's ``events``), in time order."""
    found = []
    for event in events:
        match = _PATTERN.match(str(event.get("text", "")))
        if match is None:
            continue
        try:
            span_s = float(match.group("span_s") or "inf")
        except ValueError:                             # a garbled span: taken as lasting, the safe side
            span_s = math.inf
        found.append(Disturbance(event["t_us"] * 1e-6, match.group("kind"),
                                 span_s if math.isfinite(span_s) and span_s >= 0 else math.inf, event["text"]))
    return sorted(found, key=lambda d: d.t_s)
