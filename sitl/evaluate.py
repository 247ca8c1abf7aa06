"""``flightstack evaluate``: a fixed, seeded scenario suite flown in the full SITL for a policy, the PID
cascade and RAPTOR side by side, printed as a table and saved as CSV + PNG.

    flightstack evaluate POLICY [--controllers policy,pid,raptor] [--out DIR] [--seed S] [--throws N]
                                [--quick] [--workers W | --ray ADDRESS]

The scenarios (:mod:`sitl.eval_scenarios`), seeds S, S+1, ... wherever a figure is a mean or worst over
flights, the same seeds and throws for every controller:

* hover at 10 m, still air and in a 5 m/s wind gusting 2 m/s: RMS about the setpoint of the truth and of
  the estimate (flown on the estimate), and in still air flown on ground truth (``--state truth``);
* a 5 m GUIDED step north: rise time 10–90 %, overshoot (on the estimate);
* a 10 m square at 10 m: tracking RMS about the setpoint, battery charge used (mAh);
* height lost when NN_ENABLE hands a PID hover to the policy (worst seed);
* N random physical throws from a hover (:mod:`sitl.throw`), the count recovered.

Every flight is independent and seeded, so ``--workers 2``, or ``--ray`` on a Ray cluster
(:mod:`flightstack.runs.parallel`), gives the same figures as one worker.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from collections import Counter
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

CONTROLLERS = ("policy", "pid", "raptor")


@dataclass(frozen=True)
class SuiteSize:
    hover_seeds: int                    # flights per hover figure (and engagement)
    hover_s: float                      # hover measured this long
    settle_s: float                     # hover settled this long after the take-off, before a measurement
    step_window_s: float
    circuit_side_m: float
    throws: int


FULL = SuiteSize(hover_seeds=3, hover_s=10.0, settle_s=3.0, step_window_s=8.0, circuit_side_m=10.0, throws=100)
QUICK = SuiteSize(hover_seeds=1, hover_s=2.0, settle_s=1.0, step_window_s=5.0, circuit_side_m=4.0, throws=2)
THROW_SETTLE_S = 1.0

#: the table's rows and the summary CSV's columns after ``controller``, ``source``: key, label, format
METRICS = (
    ("hover_rms_est_m", "hover RMS, estimate (m)", "{:.3f}"),
    ("hover_rms_truth_m", "hover RMS, truth (m)", "{:.3f}"),
    ("hover_on_truth_rms_m", "hover RMS flown on truth (m)", "{:.4f}"),
    ("wind_rms_est_m", "wind hover RMS, estimate (m)", "{:.3f}"),
    ("wind_rms_truth_m", "wind hover RMS, truth (m)", "{:.3f}"),
    ("step_rise_s", "5 m step rise 10-90% (s)", "{:.2f}"),
    ("step_overshoot_pct", "5 m step overshoot (%)", "{:.1f}"),
    ("circuit_rms_est_m", "circuit RMS, estimate (m)", "{:.3f}"),
    ("circuit_rms_truth_m", "circuit RMS, truth (m)", "{:.3f}"),
    ("circuit_mah", "circuit energy (mAh)", "{:.1f}"),
    ("engage_height_lost_m", "height lost on engagement (m)", "{:.3f}"),
    ("throws_recovered", "throws recovered", "{:.0f}"),
    ("throws", "throws", "{:.0f}"),
    ("handed_back", "flights handed back to PID", "{:.0f}"),
)
THROW_COLUMNS = ("controller", "throw", "seed", "roll_deg", "pitch_deg", "vel_n_mps", "vel_e_mps", "vel_d_mps",
                 "rate_x_radps", "rate_y_radps", "rate_z_radps", "released_tilt_deg", "released_speed_mps",
                 "released_rate_radps", "outcome")


@dataclass(frozen=True)
class Job:
    """One flight of the suite: run by :func:`run_job`, in this process or a worker."""
    kind: str                           # hover, wind, hover_truth, step, circuit, engage, throw
    spec: object                        # sitl.eval_scenarios.ControllerSpec
    seed: int
    size: SuiteSize
    throw: object | None = None         # sitl.throw.Throw, for kind "throw"


def run_job(job: Job) -> dict:
    # the simulator is imported here, not at the top: the CLI builds its parser from this module
    from sitl import eval_scenarios as sc
    s = job.size
    if job.kind == "hover":
        return sc.hover(job.spec, job.seed, s.hover_s, s.settle_s)
    if job.kind == "wind":
        return sc.hover(job.spec, job.seed, s.hover_s, s.settle_s, wind=sc.WIND)
    if job.kind == "hover_truth":
        return sc.hover(job.spec, job.seed, s.hover_s, s.settle_s, state_source="truth")
    if job.kind == "step":
        return sc.step(job.spec, job.seed, s.step_window_s, s.settle_s)
    if job.kind == "circuit":
        return sc.circuit(job.spec, job.seed, s.circuit_side_m, s.settle_s)
    if job.kind == "engage":
        return sc.engagement(job.spec, job.seed, s.settle_s)
    if job.kind == "throw":
        return sc.throw_trial(job.spec, job.seed, job.throw, THROW_SETTLE_S)
    raise ValueError(f"unknown scenario {job.kind!r}")


def suite_jobs(specs: list, size: SuiteSize, seed: int) -> list[Job]:
    """Every flight of the suite, for every controller: the same seeds and the same throws for each."""
    from sitl.throw import draw_throw
    rng = np.random.default_rng(seed)
    throws = [draw_throw(rng) for _ in range(size.throws)]
    seeds = range(seed, seed + size.hover_seeds)
    jobs = []
    for spec in specs:
        jobs += [Job(kind, spec, s, size) for kind in ("hover", "wind", "engage") for s in seeds]
        jobs += [Job(kind, spec, seed, size) for kind in ("hover_truth", "step", "circuit")]
        jobs += [Job("throw", spec, seed + i, size, throw) for i, throw in enumerate(throws)]
    return jobs


def run_jobs(jobs: list[Job], workers: int, ray_address: str | None = None) -> list[dict]:
    """Results in the order of ``jobs``, through :func:`flightstack.runs.parallel.iter_many`: in this
    process, on ``workers`` processes, or on the Ray cluster at ``ray_address`` (each flight is seeded and
    independent, so the figures do not depend on which worker flew it)."""
    from tqdm import tqdm

    from flightstack.runs.parallel import iter_many
    progress = {"total": len(jobs), "desc": "flights", "unit": "flight", "disable": None, "file": sys.stderr}
    return list(tqdm(iter_many(run_job, jobs, workers, ray_address), **progress))


@dataclass
class SuiteResult:
    summary: list[dict]                 # one row per controller: controller, source, METRICS keys
    throws: list[dict]                  # one row per controller and throw: THROW_COLUMNS
    traces: dict[str, dict]             # controller → {"step": array or None, "circuit": array or None}
    failures: dict[str, Counter]        # controller → why throws were not recovered
    wall_s: float


def summarise(specs: list, jobs: list[Job], results: list[dict]) -> SuiteResult:
    summary, throws, traces, failures = [], [], {}, {}
    for spec in specs:
        mine = [(j, r) for j, r in zip(jobs, results) if j.spec == spec]
        by_kind: dict[str, list[dict]] = {}
        for j, r in mine:
            by_kind.setdefault(j.kind, []).append(r)

        def mean(kind: str, key: str) -> float:
            return float(np.mean([r[key] for r in by_kind[kind]]))

        thrown = [(j, r) for j, r in mine if j.kind == "throw"]
        outcomes = Counter(r["outcome"] for _, r in thrown)
        summary.append({
            "controller": spec.label, "source": spec.source or "",
            "hover_rms_est_m": mean("hover", "rms_est_m"), "hover_rms_truth_m": mean("hover", "rms_truth_m"),
            "hover_on_truth_rms_m": mean("hover_truth", "rms_truth_m"),
            "wind_rms_est_m": mean("wind", "rms_est_m"), "wind_rms_truth_m": mean("wind", "rms_truth_m"),
            "step_rise_s": mean("step", "rise_s"), "step_overshoot_pct": mean("step", "overshoot_pct"),
            "circuit_rms_est_m": mean("circuit", "rms_est_m"), "circuit_rms_truth_m": mean("circuit", "rms_truth_m"),
            "circuit_mah": mean("circuit", "mah"),
            "engage_height_lost_m": float(np.max([r["height_lost_m"] for r in by_kind["engage"]])),
            "throws_recovered": outcomes["recovered"], "throws": len(thrown),
            "handed_back": sum(not r["flew"] for j, r in mine if j.kind != "throw"),
        })
        for i, (j, r) in enumerate(thrown):
            t = j.throw
            throws.append(dict(zip(THROW_COLUMNS, (
                spec.label, i, j.seed, math.degrees(t.roll_rad), math.degrees(t.pitch_rad), *t.vel_ned_mps,
                *t.rate_frd_radps, r["tilt_deg"], r["speed_mps"], r["rate_radps"], r["outcome"]))))
        traces[spec.label] = {k: by_kind[k][0]["trace"] for k in ("step", "circuit")}
        failures[spec.label] = Counter({k: n for k, n in outcomes.items() if k != "recovered"})
    return SuiteResult(summary, throws, traces, failures, 0.0)


def run_suite(specs: list, size: SuiteSize, seed: int, workers: int = 1,
              ray_address: str | None = None) -> SuiteResult:
    start = time.perf_counter()
    jobs = suite_jobs(specs, size, seed)
    result = summarise(specs, jobs, run_jobs(jobs, workers, ray_address))
    return replace(result, wall_s=time.perf_counter() - start)


def format_table(result: SuiteResult) -> str:
    """Metrics as rows, controllers as columns; then why throws were not recovered."""
    labels = [row["controller"] for row in result.summary]
    width = max(len(label) for _, label, _ in METRICS)
    lines = [f"{'':{width}s}" + "".join(f"{c:>12s}" for c in labels)]
    for key, label, fmt in METRICS:
        cells = ("—" if isinstance(row[key], float) and math.isnan(row[key]) else fmt.format(row[key])
                 for row in result.summary)
        lines.append(f"{label:{width}s}" + "".join(f"{c:>12s}" for c in cells))
    for controller, why in result.failures.items():
        if why:
            lines.append(f"{controller} throws not recovered: " + ", ".join(f"{k} {n}" for k, n in sorted(why.items())))
    return "\n".join(lines)


def write_csv(path: Path, rows: list[dict], columns: tuple[str, ...]) -> None:
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        writer.writerows(rows)


def plot(result: SuiteResult, path: Path) -> None:
    """Step responses, circuit tracks (truth), hover RMS and throws recovered, per controller."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ((ax_step, ax_circ), (ax_hover, ax_throw)) = plt.subplots(2, 2, figsize=(12, 9))
    labels = [row["controller"] for row in result.summary]
    for label in labels:
        step, circ = result.traces[label]["step"], result.traces[label]["circuit"]
        if step is not None:
            line, = ax_step.plot(step[:, 0], step[:, 1], label=label)
            ax_step.plot(step[:, 0], step[:, 2], ":", color=line.get_color())
        if circ is not None:
            ax_circ.plot(circ[:, 1], circ[:, 0], label=label)
    ax_step.set(title="5 m step: estimate (setpoint dotted)", xlabel="s", ylabel="north m")
    ax_circ.set(title="circuit: truth", xlabel="east m", ylabel="north m", aspect="equal")
    x, width = np.arange(len(labels)), 0.2
    hover_keys = ("hover_rms_est_m", "hover_rms_truth_m", "wind_rms_est_m", "wind_rms_truth_m")
    label_of = {key: label.removesuffix(" (m)") for key, label, _ in METRICS}
    for k, key in enumerate(hover_keys):
        ax_hover.bar(x + (k - 1.5) * width, [row[key] for row in result.summary], width, label=label_of[key])
    ax_hover.set(title="hover RMS about the setpoint", ylabel="m", xticks=x, xticklabels=labels)
    ax_throw.bar(x, [row["throws_recovered"] for row in result.summary])
    ax_throw.set(title=f"throws recovered of {result.summary[0]['throws']}", xticks=x, xticklabels=labels)
    for ax in (ax_step, ax_circ, ax_hover):
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write_outputs(result: SuiteResult, out_dir: Path) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / "summary.csv", out_dir / "throws.csv", out_dir / "evaluation.png"]
    write_csv(paths[0], result.summary, ("controller", "source", *(k for k, _, _ in METRICS)))
    write_csv(paths[1], result.throws, THROW_COLUMNS)
    plot(result, paths[2])
    return paths


# ---------------------------------------------------------------- command line

def controller_specs(controllers: list[str], policy: str | None) -> list:
    from sitl.eval_scenarios import ControllerSpec
    sources = {"policy": policy, "pid": None, "raptor": "raptor"}
    return [ControllerSpec(name, sources[name]) for name in controllers]


def check_specs(specs: list, seed: int) -> None:
    """Build each controller's SITL once: a bad policy file, or RAPTOR without its package, raises
    ValueError / OSError with the reason, before any flight."""
    from sitl.eval_scenarios import make_sim
    for spec in specs:
        make_sim(spec, seed).close()


def run_evaluate(args: argparse.Namespace) -> int:
    if "policy" in args.controllers and args.policy is None:
        print("flightstack evaluate: error: POLICY is needed when --controllers has policy", file=sys.stderr)
        return 2
    size = QUICK if args.quick else FULL
    if args.throws is not None:
        size = replace(size, throws=args.throws)
    specs = controller_specs(args.controllers, args.policy)
    try:
        check_specs(specs, args.seed)
    except (ValueError, OSError) as exc:
        print(f"flightstack evaluate: error: {exc}", file=sys.stderr)
        return 2
    from flightstack.runs.ray_cluster import RayUnavailable
    try:
        result = run_suite(specs, size, args.seed, args.workers, args.ray)
    except RayUnavailable as exc:
        print(f"flightstack evaluate: error: {exc}", file=sys.stderr)
        return 1
    print(format_table(result))
    paths = write_outputs(result, Path(args.out))
    print(f"{result.wall_s:.0f} s wall; wrote {', '.join(map(str, paths))}")
    return 0
