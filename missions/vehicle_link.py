"""What the pymavlink scripts in this folder share: the command line and how a script ends. The vehicle
client itself (connection, commands, modes, arming, missions, waits) is the installed package's
:mod:`flightstack.gcs.vehicle_client`, re-exported here.

Plain pymavlink: the scripts fly ArduCopter/ArduPlane SITL the same way. Every wait is in wall seconds
(``--timeout``), every flight figure in the vehicle's own time (``time_boot_ms``), so a script behaves the
same at any ``--speedup``. :class:`FlightFailed` ends a script with its reason and exit code 1.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from flightstack.gcs.vehicle_client import MAV, FlightFailed, Vehicle, latlon_to_ne, ne_to_latlon
from flightstack.mavlink import mission_client

__all__ = ["MAV", "FlightFailed", "Vehicle", "latlon_to_ne", "ne_to_latlon", "parser", "run", "DEFAULT_CONNECT"]

#: where ``flightstack sitl`` (and ArduPilot SITL) send a ground station's traffic by default
DEFAULT_CONNECT = "udpin:127.0.0.1:14550"


def parser(description: str, timeout_s: float = 300.0) -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=description)
    ap.add_argument("--connect", default=DEFAULT_CONNECT,
                    help=f"pymavlink connection string (default {DEFAULT_CONNECT}, the SITL's ground-station port)")
    ap.add_argument("--timeout", type=float, default=timeout_s, help="give up after this many wall seconds")
    return ap


def run(main: Callable[[argparse.Namespace], None], args: argparse.Namespace) -> int:
    """Exit code of ``main(args)``: 0, or 1 with the reason on stderr when the flight failed."""
    try:
        main(args)
    except (FlightFailed, mission_client.MissionClientError) as exc:
        print(f"FAILED: {exc}", file=sys.stderr, flush=True)
        return 1
    return 0
