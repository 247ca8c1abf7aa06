"""``flightstack sitl``: builds a :class:`~sitl.simulation.Simulation` from the command line and runs it."""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

from flightstack.frames import quat_to_euler
from flightstack.mavlink.signing import load_signing_key
from flightstack.policy.sources import RAPTOR, load_policy_source
from sitl.demo import CircuitDemo, HoverDemo
from sitl.home import DEFAULT_HOME
from sitl.simulation import SimConfig, Simulation, WindConfig

if TYPE_CHECKING:
    from flightstack.policy.policy import Policy

#: ``--demo`` per vehicle
DEMOS = {"quad": HoverDemo, "plane": CircuitDemo}

#: the policy ``--controller neural`` flies when no ``--policy`` is given (models/policies/README.md)
DEFAULT_POLICY_PATH = Path(__file__).resolve().parent.parent / "models" / "policies" / "default.pt"
#: the same per vehicle: the plane's is its attitude policy (models/policies/plane_attitude.md)
DEFAULT_POLICIES = {"quad": DEFAULT_POLICY_PATH, "plane": DEFAULT_POLICY_PATH.with_name("plane_attitude.pt")}


def policy_path_from_args(args: argparse.Namespace) -> Path | None:
    """The policy file to load (None for none, or for ``--policy raptor``), or ValueError with the reason
    none can be."""
    if args.policy == RAPTOR:
        return None
    if args.policy is not None:
        return Path(args.policy)
    if args.controller == "neural":
        default = DEFAULT_POLICIES[args.vehicle]
        if not default.is_file():
            raise ValueError(f"--controller neural without --policy needs the shipped default policy "
                             f"{default}, which is missing: give --policy FILE")
        return default
    return None


def raptor_from_args(args: argparse.Namespace) -> Policy | None:
    """The RAPTOR foundation policy for ``--policy raptor`` (RaptorUnavailable, a ValueError, when its
    package is not installed), else None. Loaded here: a SITL without it never imports the package."""
    return load_policy_source(RAPTOR) if args.policy == RAPTOR else None


def config_from_args(args: argparse.Namespace) -> SimConfig:
    log_dir = None
    if not args.no_log:
        log_dir = Path(args.log_dir) / time.strftime(f"%Y%m%d-%H%M%S-{args.vehicle}-seed{args.seed}")
    wind = WindConfig(*args.wind) if args.wind else WindConfig()
    home = args.home or DEFAULT_HOME
    return SimConfig(vehicle=args.vehicle, seed=args.seed, home=tuple(home[:3]),
                     heading_deg=home[3] if len(home) > 3 else 0.0, launch=args.launch,
                     speedup=args.speedup, duration_s=args.duration, log_dir=log_dir, wind=wind,
                     state_source=args.state, params_path=args.params, policy_path=policy_path_from_args(args),
                     policy=raptor_from_args(args), policy_span=args.policy_span, controller=args.controller)


def status_line(sim: Simulation) -> str:
    ap, t = sim.autopilot, sim.truth
    roll, pitch, yaw = (math.degrees(a) for a in quat_to_euler(t.quat))
    return (f"t={sim.time_s:7.1f}s {ap.mode.name:<9} {'ARMED' if ap.armed else 'disarmed':<8} "
            f"alt={-t.pos_ned_m[2]:6.2f}m N={t.pos_ned_m[0]:6.2f} E={t.pos_ned_m[1]:6.2f} "
            f"rpy=({roll:5.1f},{pitch:5.1f},{yaw:6.1f})deg batt={sim.battery.voltage_v:5.2f}V")


def run_sitl(args: argparse.Namespace) -> int:
    try:
        sim = Simulation(config_from_args(args))
    except (ValueError, OSError) as exc:
        print(f"flightstack sitl: error: {exc}", file=sys.stderr)
        return 2
    try:
        endpoint = sim.attach_mavlink(args.mavlink, load_signing_key(args.signing_key) if args.signing_key else None)
    except (ValueError, OSError) as exc:
        sim.close()
        print(f"flightstack sitl: error: MAVLink: {exc}", file=sys.stderr)
        return 2
    viewer = None
    if args.viewer:
        from sitl.viewer import LiveViewer, ViewerUnavailable
        try:
            viewer = LiveViewer(args.vehicle)
        except ViewerUnavailable as exc:
            sim.close()
            print(f"flightstack sitl: error: {exc}", file=sys.stderr)
            return 2
        sim.step_hooks.append(viewer)
    signal.signal(signal.SIGTERM, lambda *_: sim.stop())
    signal.signal(signal.SIGINT, lambda *_: sim.stop())
    sim.autopilot.events.subscribe(lambda e: print(f"[{e.t_us / 1e6:8.2f}s] {e.severity.name}: {e.text}",
                                                   flush=True))
    if args.demo:
        sim.step_hooks.append(DEMOS[args.vehicle]())
    next_print = [0]

    def report(s: Simulation) -> None:
        if s.t_us >= next_print[0]:
            next_print[0] = s.t_us + 1_000_000
            print(status_line(s), flush=True)

    sim.step_hooks.append(report)
    where = f", log {sim.config.log_dir}" if sim.config.log_dir else ""
    print(f"flightstack SITL: {args.vehicle}, seed {args.seed}, speedup {args.speedup:g}{where}", flush=True)
    if sim.autopilot.nn is not None:
        p = sim.autopilot.nn.policy
        print(f"policy: {p.name} ({p.span} → {p.span.output}, {p.rate_hz:g} Hz) from {p.path}, "
              f"{'engaged from boot' if args.controller == 'neural' else 'in shadow (NN_ENABLE=1 engages)'}",
              flush=True)
    if viewer is not None:
        print("viewer: MuJoCo's viewer is open (closing it leaves the flight running)", flush=True)
    print("MAVLink: " + ", ".join(f"{t.url} (local {h}:{p})" for t, (h, p) in
                                  zip(endpoint.transports, endpoint.local_addresses))
          + (", signed" if args.signing_key else ""), flush=True)
    wall0 = time.perf_counter()
    try:
        sim.run()
    finally:
        sim.close()
        if viewer is not None:
            print(f"viewer: {viewer.frames} frames drawn", flush=True)
            viewer.close()
    wall = time.perf_counter() - wall0
    print(f"done: {sim.time_s:.1f} s sim in {wall:.1f} s wall ({sim.time_s / max(wall, 1e-9):.1f}x real time)")
    return 0
