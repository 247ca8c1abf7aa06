"""Which part of the cascade a policy replaces: its span (first slot .. last) and its output level.

The multicopter cascade is ``position → velocity → attitude → rate → mixer`` (slots of
:data:`flightstack.control.loop.LOOP_SLOTS`, then the mixer). A policy reads the setpoint that enters its
first slot and replaces every loop from there down to its output level:

========================  ==============  =====================================  =========================
span                      output          replaces                               runs below it
========================  ==============  =====================================  =========================
``rate..rate``            torque_thrust   rate loop                              mixer
``attitude..rate``        torque_thrust   attitude, rate loops                   mixer
``position..rate``        rate_setpoint   position, velocity, attitude loops     PID rate loop, mixer
``position..mixer``       motors          every loop and the mixer               (motors directly)
========================  ==============  =====================================  =========================

(and likewise from ``velocity``). The fixed wing's cascade (:mod:`flightstack.plane.plane`) has one span,
``attitude..surfaces`` (output ``surfaces``): the attitude loop, roll and pitch setpoints to aileron,
elevator and rudder (normalised −1 … 1, + = positive body moment; the throttle passes through), the plane's
PID attitude loop still running beside it as the fallback (:mod:`flightstack.plane.control.attitude_policy`).

A multicopter action has four components, in physical units, in the order of
:data:`ACTION_NAMES`; ``thrust`` is collective thrust as a fraction of total maximum thrust (0 … 1) and a
motor command is the rotor-speed fraction 0 … 1 the mixer would send (:class:`ActuatorCommand`).
"""

from __future__ import annotations

from dataclasses import dataclass

from flightstack.control.loop import LOOP_SLOTS

FIRST_SLOTS = LOOP_SLOTS
LAST_SLOTS = ("rate", "mixer", "surfaces")
#: output levels each last slot allows
OUTPUTS = {"rate": ("torque_thrust", "rate_setpoint"), "mixer": ("motors",), "surfaces": ("surfaces",)}
#: the spans each vehicle flies (first, last)
VEHICLE_SPANS = {"plane": (("attitude", "surfaces"),)}
ACTION_NAMES = {
    "torque_thrust": ("torque_x_nm", "torque_y_nm", "torque_z_nm", "thrust"),
    "rate_setpoint": ("rate_x_radps", "rate_y_radps", "rate_z_radps", "thrust"),
    "motors": ("motor_0", "motor_1", "motor_2", "motor_3"),
    "surfaces": ("aileron", "elevator", "rudder"),
}


@dataclass(frozen=True, slots=True)
class Span:
    first: str
    last: str
    output: str

    def __post_init__(self) -> None:
        if self.first not in FIRST_SLOTS:
            raise ValueError(f"span starts at {self.first!r}; a span starts at one of {FIRST_SLOTS}")
        if self.last not in LAST_SLOTS:
            raise ValueError(f"span ends at {self.last!r}; a span ends at one of {LAST_SLOTS}")
        if self.output not in OUTPUTS[self.last]:
            raise ValueError(f"output {self.output!r} does not fit a span ending at {self.last!r} "
                             f"(allowed: {OUTPUTS[self.last]})")
        if self.output == "rate_setpoint" and self.first == "rate":
            raise ValueError("a rate..rate span cannot output a rate setpoint")
        if self.last == "surfaces" and self.first != "attitude":
            raise ValueError("a span to the surfaces starts at the attitude loop")

    @property
    def replaced(self) -> tuple[str, ...]:
        """The PID loop slots the policy replaces, top down."""
        if self.output == "surfaces":
            return ("attitude",)
        end = LOOP_SLOTS.index("attitude" if self.output == "rate_setpoint" else "rate")
        return LOOP_SLOTS[LOOP_SLOTS.index(self.first):end + 1]

    @property
    def below(self) -> tuple[str, ...]:
        """The PID loop slots that still run below the policy (fed its output)."""
        return ("rate",) if self.output == "rate_setpoint" else ()

    @property
    def action_names(self) -> tuple[str, ...]:
        return ACTION_NAMES[self.output]

    def fits_vehicle(self, vehicle: str) -> bool:
        """Whether ``vehicle`` flies this span (a multicopter: any span but one to the surfaces)."""
        spans = VEHICLE_SPANS.get(vehicle)
        return (self.first, self.last) in spans if spans is not None else self.last != "surfaces"

    def same_slots(self, first: str, last: str) -> bool:
        return (self.first, self.last) == (first, last)

    def __str__(self) -> str:
        return f"{self.first}..{self.last}"


def parse_span_name(text: str) -> tuple[str, str]:
    """``"attitude..rate"`` → ``("attitude", "rate")`` (checked against the slot names)."""
    first, sep, last = text.partition("..")
    if not sep or first not in FIRST_SLOTS or last not in LAST_SLOTS:
        raise ValueError(f"span {text!r} is not FIRST..LAST with FIRST in {FIRST_SLOTS} and LAST in {LAST_SLOTS}")
    return first, last
