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
* ``compare`` (``--compare SECONDS``): PPO and the seed-002 method (Hwangbo et al. 2017,
  :mod:`flightstack.learning.hwangbo`) on the same task for the same training wall time, seeds
  ``--compare-seeds``: learning curves side by side (training episode return against wall seconds) in
  ``--compare-out``/``compare_training.png`` and a table of the deterministic policy's task score
  (:mod:`~flightstack.learning.hover_eval`) before and after. PPO's iteration count is set from a
  5-iteration probe so that it fills the budget; the seed-002 run stops at the budget (``max_wall_s``).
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
CONFIGS = Path(__file__).resolve().parent.parent / "models" / "train"
#: task name → (PPO config, seed-002 config) on the same [model], [env] and [eval]
COMPARE_TASKS = {"ci_tiny": ("ci_tiny.toml", "ci_tiny_hwangbo.toml"),
                 "hover_full": ("hover_position_mixer.toml", "hwangbo_hover.toml")}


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


def _train_for(config_path: Path, budget_s: float, seed: int, out: Path) -> dict:
    """Train ``config_path`` for about ``budget_s`` of training wall time; its summary and curve."""
    import csv
    import json

    from flightstack.learning.train import load_config, train
    config = load_config(config_path)
    config["threads"] = 1
    if config["method"] == "ppo":
        probe = dict(config, ppo={**config["ppo"], "iterations": 5, "save_interval": 5})
        train(probe, out / "probe", seed, progress=False)
        walls = [float(r["wall_s"]) for r in csv.DictReader(open(out / "probe" / "learning_curve.csv"))]
        per_iteration_s = (walls[-1] - walls[0]) / (len(walls) - 1)      # the first includes start-up
        config["ppo"] = {**config["ppo"], "iterations": max(1, int(budget_s / per_iteration_s))}
    else:
        config["hwangbo"] = {**config["hwangbo"], "iterations": 10**6, "max_wall_s": budget_s}
    train(config, out / "run", seed, progress=False)
    summary = json.loads((out / "run" / "summary.json").read_text())
    summary["curve"] = [{k: float(v) for k, v in row.items()}
                        for row in csv.DictReader(open(out / "run" / "learning_curve.csv"))]
    return summary


def _rolling_mean(x: list[float], y: list[float], window: float) -> list[float]:
    """Mean of the ``y`` whose ``x`` lies in ``(x_i − window, x_i]``, for each ``i`` (x ascending)."""
    return [sum(yj for xj, yj in zip(x, y) if xi - window < xj <= xi)
            / sum(1 for xj in x if xi - window < xj <= xi) for xi in x]


def plot_compare(curves: dict[tuple[str, str, int], list[dict]], tasks: list[str], budget_s: float,
                 path: Path) -> None:
    """Training curves of both methods against wall time, one column per task: the mean reward per step
    and the mean return of the episodes that ended, each a rolling mean over a twelfth of the budget (the
    raw return saw-tooths: a reseed's staggered clocks end short episodes first)."""
    import math

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = (("mean_step_reward", "reward per step"), ("mean_episode_return", "episode return"))
    fig, axes = plt.subplots(2, len(tasks), figsize=(7 * len(tasks), 7), squeeze=False, sharex="col")
    for col, task in enumerate(tasks):
        for (t, method, seed), curve in curves.items():
            if t != task:
                continue
            for row, (key, label) in enumerate(keys):
                pts = [(r["wall_s"], r[key]) for r in curve if not math.isnan(r[key])]
                x, y = [p[0] for p in pts], [p[1] for p in pts]
                ax = axes[row, col]
                ax.plot(x, _rolling_mean(x, y, budget_s / 12), color="C0" if method == "ppo" else "C3",
                        ls="-" if seed == min(s for _, _, s in curves) else "--", lw=1.2,
                        label=f"{'PPO' if method == 'ppo' else 'Hwangbo et al.'} seed {seed}")
                ax.set_ylabel(f"training {label}")
                ax.grid(alpha=0.3)
        axes[0, col].set_title(f"{task}: {budget_s:.0f} s of training each")
        axes[0, col].legend(fontsize=8)
        axes[1, col].set_xlabel("training wall time [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def compare(budget_s: float, seeds: list[int], tasks: list[str], out_dir: Path) -> list[dict]:
    """PPO vs the seed-002 method, same task and training wall time: table printed, PNG + CSV written."""
    import csv

    out_dir.mkdir(parents=True, exist_ok=True)
    rows, curves = [], {}
    for task in tasks:
        for method, name in zip(("ppo", "hwangbo"), COMPARE_TASKS[task]):
            for seed in seeds:
                with tempfile.TemporaryDirectory() as tmp:
                    s = _train_for(CONFIGS / name, budget_s, seed, Path(tmp))
                before, after = s["task_evaluation_untrained"], s["task_evaluation"]
                rows.append({"task": task, "method": method, "seed": seed, "iterations": s["iterations"],
                             "train_wall_s": round(s["wall_time_s"], 1),
                             "return_before": round(before["mean_return"], 2),
                             "return_after": round(after["mean_return"], 2),
                             "survival_before": before["survival"], "survival_after": after["survival"],
                             "pos_rms_truth_after_m": round(after["pos_rms_truth_m"], 3)})
                curves[task, method, seed] = s["curve"]
                with open(out_dir / f"curve_{task}_{method}_{seed}.csv", "w", newline="") as f:
                    writer = csv.DictWriter(f, fieldnames=list(s["curve"][0]))
                    writer.writeheader()
                    writer.writerows(s["curve"])
    plot_compare(curves, tasks, budget_s, out_dir / "compare_training.png")
    with open(out_dir / "compare_training.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    print(f"compare: {budget_s:.0f} s of training each; deterministic policy on the seeded evaluation task")
    print(" ".join(f"{k:>{max(len(k), 8)}}" for k in rows[0]))
    for r in rows:
        print(" ".join(f"{str(v):>{max(len(k), 8)}}" for k, v in r.items()))
    print(f"wrote {out_dir / 'compare_training.png'} and {out_dir / 'compare_training.csv'}")
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=200, help="physics steps per timed run")
    parser.add_argument("--repeat", type=int, default=5, help="timed runs per cell (best is reported)")
    parser.add_argument("--threads", default="1,2", help="comma-separated torch.set_num_threads settings")
    parser.add_argument("--to-policy", default=None, metavar="SEEDS",
                        help="also time training to a policy for these comma-separated seeds (minutes each)")
    parser.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="training config for --to-policy")
    parser.add_argument("--workers", type=int, default=2, help="evaluation flights in parallel for --to-policy")
    parser.add_argument("--compare", type=float, default=None, metavar="SECONDS",
                        help="only compare PPO and the seed-002 method for this training wall time each")
    parser.add_argument("--compare-seeds", default="0,1", help="comma-separated seeds for --compare")
    parser.add_argument("--compare-tasks", default="ci_tiny", help=f"comma-separated, of {sorted(COMPARE_TASKS)}")
    parser.add_argument("--compare-out", type=Path, default=Path("runs") / "compare", help="folder for --compare")
    args = parser.parse_args(argv)
    if args.compare is not None:
        torch.set_num_threads(1)
        compare(args.compare, [int(v) for v in args.compare_seeds.split(",")], args.compare_tasks.split(","),
                args.compare_out)
        return 0
    threads = [int(t) for t in args.threads.split(",")]

    # --- batched-simulator throughput ---
    print_throughput(args.steps, args.repeat, threads)

    if args.to_policy:
        time_to_policy(args.config, [int(v) for v in args.to_policy.split(",")], args.workers)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
