#!/usr/bin/env python3
"""Quad offboard figure-eight: SET_POSITION_TARGET_LOCAL_NED velocity targets, streamed in GUIDED.

    flightstack sitl --vehicle quad --speedup 5 &
    python3 missions/figure_eight.py                     # --size 10 --period 20 --loops 2 --alt 10

After a takeoff, the script flies a lemniscate of Gerono (``--size`` metres north either side of the
start, half that east, one loop every ``--period`` s) as an offboard controller would: on each of the
vehicle's LOCAL_POSITION_NED reports it sends the reference's velocity plus a pull back onto the
reference (``--gain`` per second), timed by the vehicle's clock (``time_boot_ms``, so any ``--speedup``
flies the same figure). The speed ramps up over the first ``--ramp`` seconds. It reports the tracking
error (distance to the reference at each report) and lands; exit 1 if the largest error exceeds
``--max-error`` metres.
"""

from __future__ import annotations

import math
import sys

from vehicle_link import MAV, FlightFailed, Vehicle, parser, run

POSITION_RATE_HZ = 20.0
VELOCITY_ONLY = 0b0000_1101_1100_0111     # position, acceleration and yaw ignored; velocity and yaw rate used


def phase_rad(t_s: float, period_s: float, ramp_s: float) -> float:
    """The figure's phase at ``t_s``: the rate rising linearly to 2π/period over ``ramp_s``."""
    w = 2 * math.pi / period_s
    return w * (t_s * t_s / (2 * ramp_s) if t_s < ramp_s else t_s - ramp_s / 2)


def reference(t_s: float, size_m: float, period_s: float, ramp_s: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """(north, east) offset and velocity of the lemniscate at ``t_s``: north = A sin θ, east = A sin θ cos θ."""
    th = phase_rad(t_s, period_s, ramp_s)
    rate = 2 * math.pi / period_s * min(t_s / ramp_s, 1.0)
    a = size_m
    return ((a * math.sin(th), a * math.sin(th) * math.cos(th)),
            (a * math.cos(th) * rate, a * math.cos(2 * th) * rate))


def fly(args) -> None:
    v = Vehicle(args.connect, args.timeout)
    start = v.take_off(args.alt, POSITION_RATE_HZ)
    start = v.wait(["LOCAL_POSITION_NED"], lambda m: m.time_boot_ms > start.time_boot_ms + 2000)   # settle
    duration_s = args.ramp + args.loops * args.period
    print(f"figure-eight: {2 * args.size:g} m x {args.size:g} m, {args.loops:g} loop(s) of {args.period:g} s, "
          f"offboard velocity targets at {POSITION_RATE_HZ:g} Hz", flush=True)
    errors = []
    while True:
        p = v.wait(["LOCAL_POSITION_NED"])
        t = (p.time_boot_ms - start.time_boot_ms) / 1e3
        if t > duration_s:
            break
        (n, e), (vn, ve) = reference(t, args.size, args.period, args.ramp)
        n, e = start.x + n, start.y + e
        err_n, err_e, err_d = n - p.x, e - p.y, start.z - p.z
        if t >= args.ramp:
            errors.append(math.sqrt(err_n ** 2 + err_e ** 2 + err_d ** 2))
        g = args.gain
        v.conn.mav.set_position_target_local_ned_send(
            p.time_boot_ms, v.conn.target_system, v.conn.target_component, MAV.MAV_FRAME_LOCAL_NED,
            VELOCITY_ONLY, 0, 0, 0, vn + g * err_n, ve + g * err_e, g * err_d, 0, 0, 0, 0, 0)
    if not errors:
        raise FlightFailed("no position reports during the figure")
    rms = math.sqrt(sum(x * x for x in errors) / len(errors))
    print(f"tracking error: rms {rms:.2f} m, max {max(errors):.2f} m over {len(errors)} reports", flush=True)
    if v.set_mode("LAND") != 0:
        raise FlightFailed("LAND refused")
    print("landing", flush=True)
    v.wait_disarmed()
    if max(errors) > args.max_error:
        raise FlightFailed(f"tracking error {max(errors):.2f} m > {args.max_error:g} m")


def main() -> int:
    ap = parser(__doc__.splitlines()[1])
    ap.add_argument("--size", type=float, default=10.0, help="half-length of the figure (north), m")
    ap.add_argument("--period", type=float, default=20.0, help="time of one loop, s")
    ap.add_argument("--loops", type=float, default=2.0, help="number of loops")
    ap.add_argument("--ramp", type=float, default=4.0, help="speed ramp-up time, s")
    ap.add_argument("--alt", type=float, default=10.0, help="height above home, m")
    ap.add_argument("--gain", type=float, default=1.0, help="position-error feedback, 1/s")
    ap.add_argument("--max-error", type=float, default=1.5, help="largest tracking error allowed, m")
    return run(fly, ap.parse_args())


if __name__ == "__main__":
    sys.exit(main())
