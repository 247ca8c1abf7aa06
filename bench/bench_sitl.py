"""Real-time factor of the whole SITL stack beside the bare MuJoCo step rate of the same model.

    python bench/bench_sitl.py [--seconds 60] [--state ekf|truth]

Prints, from one run on this machine: bare ``mj_step`` rate, the stack's real-time factor for a hover
at --speedup 0 without MAVLink, with telemetry streaming at default rates to one connected client, to
three and to ten (each a loopback UDP listener in a process of its own, as a ground station is:
:mod:`telemetry_sink`), their ratios to bare MuJoCo (the stack's overhead per physics step) and CPU time
per step (steadier than wall time on a shared machine), and where the time goes (shares of one profiled
hover, by component).
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

import mujoco
from telemetry_sink import TelemetrySink

from sitl.quad_mujoco import QuadMujoco
from sitl.simulation import SimConfig, Simulation


def bare_mujoco_steps_per_s(seconds: float = 2.0) -> float:
    quad = QuadMujoco()
    m, d = quad.model, quad.data
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(1000):
            mujoco.mj_step(m, d)
        n += 1000
    return n / (time.perf_counter() - t0)


def hovering_sim(state: str, log_dir: str) -> Simulation:
    sim = Simulation(SimConfig(seed=1, speedup=0, state_source=state, log_dir=log_dir))
    sim.wait_until(lambda: sim.autopilot.estimator.converged, timeout_s=20)
    sim.set_mode("GUIDED")
    sim.arm()
    sim.takeoff(10.0)
    sim.run_for(10.0)
    return sim


def cumulative_s(stats: pstats.Stats, suffix: str) -> float:
    return sum(v[3] for k, v in stats.stats.items() if f"{k[0]}:{k[2]}".endswith(suffix))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--state", choices=("ekf", "truth"), default="ekf")
    args = ap.parse_args()

    mj_rate = bare_mujoco_steps_per_s()
    sinks = [TelemetrySink() for _ in range(14)]
    with_mavlink = hovering_sim(args.state, "/tmp/flightstack-bench-log-mavlink")
    with_mavlink.attach_mavlink([sinks[0].url])
    with_3 = hovering_sim(args.state, "/tmp/flightstack-bench-log-mavlink3")
    with_3.attach_mavlink([s.url for s in sinks[1:4]])
    with_10 = hovering_sim(args.state, "/tmp/flightstack-bench-log-mavlink10")
    with_10.attach_mavlink([s.url for s in sinks[4:]])
    sim = hovering_sim(args.state, "/tmp/flightstack-bench-log")
    steps_per_sim_s = 1e6 / sim.dt_us
    print(f"bare MuJoCo mj_step:          {mj_rate:10.0f} steps/s  ({mj_rate / steps_per_sim_s:7.1f}x real time at "
          f"{steps_per_sim_s:.0f} Hz, {1e6 / mj_rate:.1f} us per step)")
    steps = args.seconds * steps_per_sim_s
    for label, s in (("whole stack", sim), ("  + MAVLink telemetry", with_mavlink), ("  + 3 clients", with_3),
                     ("  + 10 clients", with_10)):
        t0, cpu0 = time.perf_counter(), time.process_time()
        s.run_for(args.seconds)
        wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
        rtf = args.seconds / wall
        stack_rate = rtf * steps_per_sim_s
        print(f"{label:22s} {args.seconds:3.0f} s: {stack_rate:10.0f} steps/s  ({rtf:7.1f}x real time, "
              f"{1e6 / stack_rate:6.1f} us per step, CPU {1e6 * cpu / steps:6.1f} us, "
              f"{stack_rate / mj_rate:.3f} of bare MuJoCo, state={args.state})")
    with_mavlink.close()
    with_3.close()
    with_10.close()
    datagrams, nbytes = sinks[0].close()
    for sink in sinks[1:]:
        sink.close()
    print(f"telemetry client received {datagrams} datagrams, {nbytes} bytes "
          f"({datagrams / args.seconds:.0f} datagrams, {nbytes / args.seconds:.0f} B per sim second at default rates)")

    prof = cProfile.Profile()
    prof.runcall(sim.run_for, 10.0)
    stats = pstats.Stats(prof)
    total = cumulative_s(stats, "simulation.py:step")
    autopilot = cumulative_s(stats, "autopilot.py:step")
    parts = {
        "estimator": cumulative_s(stats, "ins.py:update") + cumulative_s(stats, "truth_estimator.py:update"),
        "sensor health": cumulative_s(stats, "sensor_health.py:update"),
        "sensors": cumulative_s(stats, "sensor_suite.py:sample"),
        "physics (MuJoCo + rotor models)": cumulative_s(stats, "quad_mujoco.py:step"),
        "truth extraction": cumulative_s(stats, "quad_mujoco.py:truth"),
        "flight log": cumulative_s(stats, "simulation.py:_log_row"),
        "battery + wind": cumulative_s(stats, "battery.py:step") + cumulative_s(stats, "wind.py:sample"),
    }
    parts["control loops + mixer + commander"] = autopilot - parts["estimator"] - parts["sensor health"]
    print("\nwhere the time goes (share of one profiled 10 s hover; cProfile inflates small calls):")
    for name, sec in sorted(parts.items(), key=lambda kv: -kv[1]):
        if sec > 0:
            print(f"  {name:36s} {100 * sec / total:5.1f} %")
    other = total - sum(parts.values())
    print(f"  {'lockstep loop + glue':36s} {100 * other / total:5.1f} %")
    sim.close()


if __name__ == "__main__":
    main()
