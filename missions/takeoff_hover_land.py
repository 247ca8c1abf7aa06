#!/usr/bin/env python3
"""Take off to a height, hover, land: the simplest flight in GUIDED (MAV_CMD_NAV_TAKEOFF, then LAND mode).

    flightstack sitl --vehicle quad --speedup 5 &
    python3 missions/takeoff_hover_land.py               # --alt 10 --hover 10

Reports how well the vehicle held its hover (its own reports: horizontal drift from where the hover
began, LOCAL_POSITION_NED; height error above home, GLOBAL_POSITION_INT); exits 1 if either exceeds
``--tolerance`` metres or the landing never comes.
"""

from __future__ import annotations

import math
import sys

from vehicle_link import FlightFailed, Vehicle, parser, run

POSITION_RATE_HZ = 10.0


def fly(args) -> None:
    v = Vehicle(args.connect, args.timeout)
    start = v.take_off(args.alt, POSITION_RATE_HZ)
    print(f"at {v.relative_alt_m():.2f} m: hovering {args.hover:g} s", flush=True)
    drift_m, height_err_m = 0.0, 0.0
    t_end_ms = start.time_boot_ms + args.hover * 1e3
    while True:
        p = v.wait(["LOCAL_POSITION_NED"])
        drift_m = max(drift_m, math.hypot(p.x - start.x, p.y - start.y))
        height_err_m = max(height_err_m, abs(v.relative_alt_m() - args.alt))
        if p.time_boot_ms >= t_end_ms:
            break
    print(f"hover: drift {drift_m:.2f} m, height error {height_err_m:.2f} m (max over {args.hover:g} s)", flush=True)
    if v.set_mode("LAND") != 0:
        raise FlightFailed("LAND refused")
    print("landing", flush=True)
    v.wait_disarmed()
    if max(drift_m, height_err_m) > args.tolerance:
        raise FlightFailed(f"hover off by more than {args.tolerance:g} m")


def main() -> int:
    ap = parser(__doc__.splitlines()[1])
    ap.add_argument("--alt", type=float, default=10.0, help="takeoff height above home, m")
    ap.add_argument("--hover", type=float, default=10.0, help="hover time, s (the vehicle's)")
    ap.add_argument("--tolerance", type=float, default=1.0, help="largest hover drift or height error, m")
    return run(fly, ap.parse_args())


if __name__ == "__main__":
    sys.exit(main())
