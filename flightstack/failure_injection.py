"""The hook through which MAV_CMD_INJECT_FAILURE reaches whatever can fail a part: a simulator.

The autopilot only knows this Protocol; the SITL provides an implementation (``sitl.faults``). On a real
vehicle there is none and the command is answered UNSUPPORTED; with ``SYS_FAILURE_EN`` 0 it is DENIED
(PX4's gate). Units and types are MAVLink's FAILURE_UNIT and FAILURE_TYPE numbers.
"""

from __future__ import annotations

from typing import Protocol

from flightstack.command_result import CommandResult


class FailureInjector(Protocol):
    def inject(self, unit: int, failure_type: int, instance: int) -> CommandResult:
        """Make ``instance`` (1-based; 0 all) of ``unit`` fail as ``failure_type`` (FAILURE_TYPE_OK clears)."""
        ...
