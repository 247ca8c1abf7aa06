"""Training speed on this machine: the batched simulator's throughput, then the wall time to a policy.

    python bench/bench_training.py [--steps 200] [--repeat 5] [--threads 1,2]

* ``throughput``: env-steps per second (one env-step = one 2.5 ms physics step of one vehicle) of
  :meth:`BatchedQuad.step` alone and of ``step`` + :meth:`BatchedQuad.estimate` every step, at 1, 256
  and 4096 vehicles: the Hummingbird's figures from its MJCF, default :class:`Randomisation` (latency
  FIFO and estimator noise on), commands around hover with a small random wobble drawn up front. Each
  cell is the best of ``--repeat`` timed runs of ``--steps`` steps (the run least disturbed by other
  loads on a shared machine), wall clock, with the process CPU time of that run beside it (above the wall
  figure when torch ran on more threads than it got cores), for each ``--threads`` setting of
  ``torch.set_num_threads``. Goal from issue 10: ≥ 1 M env-steps/s at 4096 vehicles on 2 cores.
* ``time to policy`` (``--to-policy SEEDS``): for each training seed, the wall time from an empty
  directory to a trained policy (``flightstack train CONFIG``, default the shipped
  ``models/train/hover_position_mixer.toml``), then the full evaluation suite for it
  (``flightstack evaluate``, 100 physical throws, on the estimate) and the issue's bar beside PID from the
  same suite: hover RMS on the estimate ≤ PID's, flown on truth ≤ 0.01 m, throws ≥ 95/100, height lost on
  engagement ≤ 0.2 m. Minutes per seed; not part of the default run. Goal from issue 10: ≤ 5 minutes, all
  three seeds pass.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import torch

from flightstack.learning.batched_quad import BatchedQuad
from flightstack.learning.randomisation import Randomisation
from sitl.quad_mujoco import QuadMujoco

GOAL_ENV_STEPS_PER_S = 1e6
GOAL_NUM_ENVS = 4096
SIZES = (1, 256, GOAL_NUM_ENVS)
DEFAULT_CONFIG = Path(__file__).resolve().parent.parent / "models" / "train" / "hover_position_mixer.toml"
GOAL_TO_POLICY_S = 300.0
TRUTH_BAR_M, THROWS_BAR, ENGAGE_BAR_M = 0.01, 95, 0.2


def hummingbird_sim(num_envs: int, seed: int = 0) -> BatchedQuad:
    """The MuJoCo Hummingbird's figures in the batched simulator, default randomisation."""
    p = QuadMujoco().params
    return BatchedQuad(p.quad_model(), num_envs, dt_s=p.physics_dt_s, randomisation=Randomisation(), seed=seed)


def throughput(num_envs: int, steps: int, repeat: int, with_estimate: bool) -> tuple[float, float]:
    """(env-steps/s by wall clock, env-steps/s by process CPU time) of the best of ``repeat`` runs."""
    sim = hummingbird_sim(num_envs)
    g = torch.Generator().manual_seed(1)
    commands = sim.model.hover_command + 0.05 * (torch.rand((8, num_envs, 4), generator=g) - 0.5)
    for k in range(20):                                  # warm-up: allocator, caches
        sim.step(commands[k % 8])
    best_wall, best_cpu = float("inf"), float("inf")
    for _ in range(repeat):
        wall0, cpu0 = time.perf_counter(), time.process_time()
        for k in range(steps):
            sim.step(commands[k % 8])
            if with_estimate:
                sim.estimate()
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        if wall < best_wall:
            best_wall, best_cpu = wall, cpu
    return num_envs * steps / best_wall, num_envs * steps / max(best_cpu, 1e-9)


def print_throughput(steps: int, repeat: int, threads: list[int]) -> float:
    """Print the throughput table; return the best wall-clock env-steps/s at the goal's size."""
    print(f"throughput: env-steps/s, best of {repeat} × {steps} steps (wall; CPU-time figure in brackets)")
    print(f"{'threads':>7} {'vehicles':>8} {'step':>22} {'step + estimate':>22}")
    best_at_goal = 0.0
    for n_threads in threads:
        torch.set_num_threads(n_threads)
        for n in SIZES:
            cells = [throughput(n, steps, repeat, with_estimate) for with_estimate in (False, True)]
            best_at_goal = max(best_at_goal, cells[0][0]) if n == GOAL_NUM_ENVS else best_at_goal
            print(f"{n_threads:>7} {n:>8} " + " ".join(f"{w:>10.3g} ({c:>9.3g})" for w, c in cells))
    met = "met" if best_at_goal >= GOAL_ENV_STEPS_PER_S else "NOT met"
    print(f"goal ≥ {GOAL_ENV_STEPS_PER_S:.0e} env-steps/s at {GOAL_NUM_ENVS} vehicles: {met} "
          f"(best {best_at_goal:.3g})")
    return best_at_goal


def time_to_policy(config_path: Path, seeds: list[int], workers: int) -> None:
    """Train one policy per seed from an empty folder, evaluate it beside PID, print time and the bar."""
    from flightstack.learning.train import load_config, train
    from sitl.evaluate import FULL, controller_specs, format_table, run_suite
    pid = run_suite(controller_specs(["pid"], None), FULL, 1, workers).summary[0]
    print(f"time to policy: {config_path.name}, evaluated beside PID (full suite, seed 1)")
    for seed in seeds:
        with tempfile.TemporaryDirectory() as out:
            wall0 = time.perf_counter()
            path = train(load_config(config_path), Path(out), seed)
            train_s = time.perf_counter() - wall0
            result = run_suite(controller_specs(["policy"], str(path)), FULL, 1, workers)
        r = result.summary[0]
        bars = {"estimate ≤ PID": r["hover_rms_est_m"] <= pid["hover_rms_est_m"],
                f"truth ≤ {TRUTH_BAR_M} m": r["hover_on_truth_rms_m"] <= TRUTH_BAR_M,
                f"throws ≥ {THROWS_BAR}": r["throws_recovered"] >= THROWS_BAR,
                f"engagement ≤ {ENGAGE_BAR_M} m": r["engage_height_lost_m"] <= ENGAGE_BAR_M}
        print(format_table(result))
        print(f"seed {seed}: trained in {train_s:.0f} s (goal ≤ {GOAL_TO_POLICY_S:.0f} s); bar "
              + ", ".join(f"{k} {'pass' if ok else 'FAIL'}" for k, ok in bars.items()))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200, help="physics steps per timed run")
    parser.add_argument("--repeat", type=int, default=5, help="timed runs per cell (best is reported)")
    parser.add_argument("--threads", default="1,2", help="comma-separated torch.set_num_threads settings")
    parser.add_argument("--to-policy", default=None, metavar="SEEDS",
                        help="also time training to a policy for these comma-separated seeds (minutes each)")
    parser.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="training config for --to-policy")
    parser.add_argument("--workers", type=int, default=2, help="evaluation flights in parallel for --to-policy")
    args = parser.parse_args(argv)
    threads = [int(t) for t in args.threads.split(",")]

    # --- batched-simulator throughput ---
    print_throughput(args.steps, args.repeat, threads)

    if args.to_policy:
        time_to_policy(args.config, [int(v) for v in args.to_policy.split(",")], args.workers)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
