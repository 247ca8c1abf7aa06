"""``flightstack plot LOG [--out DIR] [--plan FILE]``: the PNGs of a flight (see :mod:`flightstack.plots`).

The plan drawn under the track: FILE, else the first ``.plan`` / ``.waypoints`` file in LOG, else the last
mission that went over MAVLink in LOG/flight.tlog, else (the quad) the position setpoints. Exit codes: 0 written; 1 matplotlib missing; 2 a log or plan that cannot be
read, or a folder that cannot be written.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path



def add_parser(sub) -> None:
    p = sub.add_parser("plot", help="draw a flight log's figures as PNGs: track, altitude, attitude, outputs, …")
    p.add_argument("log", metavar="LOG", help="flight log folder (as flightstack sitl writes)")
    p.add_argument("--out", default=None, metavar="DIR", help="folder for the PNGs (default LOG/plots)")
    p.add_argument("--plan", default=None, metavar="FILE",
                   help="mission file (.plan or .waypoints) to draw the track against (default: one in LOG, else "
                        "the mission in LOG/flight.tlog)")


def run_plot(args: argparse.Namespace) -> int:
    from flightstack.log_folder import open_log_folder
    from flightstack.logs.flight_log import FlightLogError
    from flightstack.navigation.plan_files import PlanFileError
    try:
        from flightstack.plots.flight_data import FlightData
        from flightstack.plots.plan import find_plan
        from flightstack.plots.write import write_plots
    except ImportError as exc:
        print(f"flightstack plot: needs {exc.name or exc}: pip install 'flightstack[plot]'", file=sys.stderr)
        return 1
    folder = Path(args.log)
    try:
        log = open_log_folder(folder)
        data = FlightData.from_log(log, folder.resolve().name)
        plan = find_plan(folder, data.home, args.plan)
    except (FlightLogError, PlanFileError) as exc:
        print(f"flightstack plot: {exc}", file=sys.stderr)
        return 2
    if log.truncated:
        print(f"flightstack plot: {folder} was cut short; drawing its {len(log)} intact rows", file=sys.stderr)
    out = Path(args.out) if args.out is not None else folder / "plots"
    try:
        paths = write_plots(data, plan, out)
    except KeyError as exc:
        print(f"flightstack plot: {folder} lacks column {exc}: not a flightstack SITL log", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"flightstack plot: cannot write {out}: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {len(paths)} figures to {out}" + (f" (plan: {plan.source})" if plan is not None else ""))
    return 0
