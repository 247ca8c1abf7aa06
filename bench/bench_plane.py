"""Fixed-wing SITL speed beside JSBSim's bare step rate, and the tracking figures of the scenario mission.

    python bench/bench_plane.py [--seconds 60] [--seeds 1,2,3] [--wind 5]

Prints, from one run on this machine: the bare JSBSim step rate of the plane model (``FGFDMExec.run``
with fixed controls, in level flight; the mean of a measurement before and one after the stack's), the
whole stack's real-time factor at --speedup 0 circling at 100 m with MAVLink telemetry streaming to a
connected client in another process (:mod:`telemetry_sink`), their ratio, the stack's CPU time per step
(steadier than wall time on a shared machine) and where its time goes (cProfile shares by component),
then the scenario mission of ``sitl/plane_mission.py`` (take-off, a 400 m square at 100 m, two loiter
turns, approach, landing) flown on the estimate per seed, in still air and in a crosswind with gusts:
cross-track and height RMS on the square's legs, airspeed error, loiter radius error, touchdown
distance and sink rate.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import time

from telemetry_sink import TelemetrySink

from flightstack.navigation.mission import MissionType
from sitl.plane_jsbsim import PlaneJsbsim
from sitl.plane_mission import LEG_FROM, MissionRecorder, mission
from sitl.simulation import SimConfig, Simulation, WindConfig

PROFILE_S = 10.0                 # sim seconds of the circling flight profiled for the breakdown


def bare_jsbsim_steps_per_s(seconds: float = 3.0) -> float:
    fdm = PlaneJsbsim().fdm
    fdm["ic/h-agl-ft"] = 300.0
    fdm["ic/vc-kts"] = 35.0
    fdm.run_ic()
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(1000):
            fdm.run()
        n += 1000
    return n / (time.perf_counter() - t0)


def circling_sim() -> Simulation:
    sim = Simulation(SimConfig(vehicle="plane", seed=1, speedup=0))
    ap = sim.autopilot
    sim.wait_until(lambda: ap.estimator.converged, 60)
    sim.params.set("TKOFF_ALT", 100.0, persist=False)
    ap.set_mode("TAKEOFF")
    ap.arm()
    sim.wait_until(lambda: ap.tasks[ap.mode].done, 120)
    return sim


def profile_shares(sim: Simulation, seconds: float) -> dict[str, float]:
    """Shares of the lockstep step by component, from cProfile over ``seconds`` more of the flight."""
    prof = cProfile.Profile()
    prof.runcall(sim.run_for, seconds)
    stats = pstats.Stats(prof)

    def cumulative_s(suffix: str) -> float:
        return sum(v[3] for k, v in stats.stats.items() if f"{k[0]}:{k[2]}".endswith(suffix))

    total = cumulative_s("simulation.py:step")
    parts = {
        "estimator": cumulative_s("ins.py:update"),
        "sensor health": cumulative_s("sensor_health.py:update"),
        "plane control + navigation + modes": cumulative_s("autopilot.py:step"),
        "JSBSim step + actuators": cumulative_s("plane_jsbsim.py:step"),
        "truth extraction": cumulative_s("plane_jsbsim.py:truth"),
        "sensors": cumulative_s("sensor_suite.py:sample"),
        "battery + wind": cumulative_s("battery.py:step") + cumulative_s("wind.py:sample"),
        "MAVLink endpoint": cumulative_s("endpoint.py:update"),
    }
    parts["plane control + navigation + modes"] -= parts["estimator"] + parts["sensor health"]
    parts["lockstep loop + glue"] = total - sum(parts.values())
    return {name: sec / total for name, sec in sorted(parts.items(), key=lambda kv: -kv[1])}


def fly_mission(seed: int, wind_mps: float, gust_mps: float):
    sim = Simulation(SimConfig(vehicle="plane", seed=seed, speedup=0, wind=WindConfig(wind_mps, 90.0, gust_mps)))
    ap = sim.autopilot
    sim.wait_until(lambda: ap.estimator.converged, 60)
    ap.missions.replace(MissionType.MISSION, mission(sim.config.home))
    ap.arm()
    ap.mission_start()
    recorder = MissionRecorder()
    sim.step_hooks.append(recorder)
    sim.wait_until(lambda: not ap.armed, 600)
    return recorder.tracking()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--seeds", default="1,2,3")
    ap.add_argument("--wind", type=float, default=5.0, help="crosswind m/s (gust σ a fifth of it)")
    args = ap.parse_args()

    bare_before = bare_jsbsim_steps_per_s()
    sim = circling_sim()
    sink = TelemetrySink()
    sim.attach_mavlink([sink.url])
    steps_per_sim_s = 1e6 / sim.dt_us
    t0, cpu0 = time.perf_counter(), time.process_time()
    sim.run_for(args.seconds)
    wall_s, cpu_s = time.perf_counter() - t0, time.process_time() - cpu0
    shares = profile_shares(sim, PROFILE_S)
    sim.close()
    datagrams, nbytes = sink.close()
    bare = 0.5 * (bare_before + bare_jsbsim_steps_per_s())
    rtf = args.seconds / wall_s
    steps = args.seconds * steps_per_sim_s
    print(f"bare JSBSim FGFDMExec.run:    {bare:9.0f} steps/s ({bare / steps_per_sim_s:6.1f}x real time at "
          f"{steps_per_sim_s:.0f} Hz, {1e6 / bare:.1f} us per step)")
    print(f"whole stack + telemetry {args.seconds:3.0f} s: {rtf * steps_per_sim_s:9.0f} steps/s ({rtf:6.1f}x real time, "
          f"{1e6 * wall_s / steps:.1f} us per step, CPU {1e6 * cpu_s / steps:.1f} us; "
          f"{rtf * steps_per_sim_s / bare:.3f} of bare JSBSim; goal >= 50x)")
    print(f"the client (another process) received {datagrams} datagrams, {nbytes} bytes in "
          f"{args.seconds + PROFILE_S:.0f} sim s ({nbytes / (args.seconds + PROFILE_S):.0f} B per sim second)")
    print(f"where the time goes (share of {PROFILE_S:.0f} s more of the same, profiled; "
          "cProfile inflates small calls):")
    for name, share in shares.items():
        print(f"  {name:36s} {100 * share:5.1f} %")

    print(f"\nscenario mission (truth; legs from {LEG_FROM:.0%} of their length; loiter after half a turn):")
    print(f"{'case':>14} {'seed':>4} {'xtrack RMS':>10} {'height RMS':>10} {'aspd max':>8} {'aspd RMS':>8} "
          f"{'loiter':>7} {'touchdown':>9} {'sink':>5}")
    for wind in (0.0, args.wind):
        for seed in (int(s) for s in args.seeds.split(",")):
            sc = fly_mission(seed, wind, wind / 5.0)
            label = "still air" if wind == 0 else f"{wind:g} m/s cross"
            print(f"{label:>14} {seed:4d} {sc.crosstrack_rms_m:9.2f}m {sc.height_rms_m:9.2f}m "
                  f"{sc.airspeed_err_max_mps:7.2f} {sc.airspeed_err_rms_mps:8.2f} {sc.loiter_radius_err_max_m:6.2f}m "
                  f"{sc.touchdown_from_point_m:8.1f}m {sc.touchdown_sink_mps:5.2f}")


if __name__ == "__main__":
    main()
