"""``flightstack sweep SCENARIO --seeds 1-1000 [--workers N | --ray ADDRESS] [--out DIR]``: one seeded
scenario (:mod:`sitl.sweep_scenarios`, or a user's ``FILE.py:FUNCTION``) flown once per seed, and the
outcomes tabulated: pass rate, worst, mean and 95th-percentile tracking error, failures by kind, the
worst seeds.

The flights run through :func:`flightstack.runs.parallel.run_many`: on a process pool here (``--workers``,
default every core) or as tasks on a Ray cluster (``--ray auto`` or the head's HOST:PORT). Each flight
depends on its seed alone, so the table, ``sweep.csv`` (one row per seed) and ``sweep.json`` (the
summary) are the same, byte for byte, whichever ran them; only the timing line printed after the table
differs.
"""

from __future__ import annotations

import argparse
import csv
import functools
import json
import math
import sys
import time
from dataclasses import asdict, dataclass, fields
from pathlib import Path

import numpy as np

from flightstack.runs.parallel import iter_many
from sitl.sweep_scenarios import Outcome, resolve

WORST_LISTED = 5
CSV_COLUMNS = ("seed", *(f.name for f in fields(Outcome)))


@dataclass(frozen=True)
class SweepJob:
    scenario: str                       # a built-in name, or an absolute FILE.py:FUNCTION / MODULE:FUNCTION
    seed: int


_resolved = functools.cache(resolve)    # a user's file is loaded once per worker


def fly_seed(job: SweepJob) -> Outcome:
    """The scenario flown for one seed; a flight that raises is a failure of kind ``error``, the exception
    in its detail."""
    try:
        return Outcome.of(_resolved(job.scenario)(job.seed))
    except Exception as exc:            # one bad seed must not lose the others' flights
        return Outcome(False, "error", detail=f"{type(exc).__name__}: {exc}")


def scenario_ref(name: str) -> str:
    """``name`` as the workers find it from any folder: a user file's path made absolute."""
    source, sep, function = name.rpartition(":")
    if sep and source.endswith(".py"):
        return f"{Path(source).resolve()}:{function}"
    return name


def run_sweep(scenario: str, seeds: list[int], workers: int = 1, ray_address: str | None = None,
              progress: bool = False) -> list[Outcome]:
    """Every seed's outcome, in the order of ``seeds``."""
    jobs = [SweepJob(scenario_ref(scenario), seed) for seed in seeds]
    outcomes = []
    for outcome in iter_many(fly_seed, jobs, workers, ray_address):
        outcomes.append(outcome)
        if progress and (len(outcomes) % max(1, len(jobs) // 10) == 0 or len(outcomes) == len(jobs)):
            print(f"sweep: {len(outcomes)}/{len(jobs)} flown", file=sys.stderr, flush=True)
    return outcomes


def summarise(scenario: str, seeds: list[int], outcomes: list[Outcome]) -> dict:
    """The table's figures (what ``sweep.json`` holds); errors over the flights that tracked at all."""
    errors = np.array([o.worst_error_m for o in outcomes], float)
    est_errors = np.array([o.worst_est_error_m for o in outcomes], float)
    failures: dict[str, int] = {}
    for o in outcomes:
        if not o.passed:
            failures[o.failure] = failures.get(o.failure, 0) + 1
    ranked = sorted((i for i in range(len(seeds)) if not math.isnan(errors[i])), key=lambda i: (-errors[i], seeds[i]))

    def stats(values: np.ndarray) -> dict:
        ok = values[~np.isnan(values)]
        if not ok.size:
            return {"worst": None, "mean": None, "p95": None}
        return {"worst": float(ok.max()), "mean": float(ok.mean()), "p95": float(np.percentile(ok, 95))}

    passed = sum(o.passed for o in outcomes)
    return {"scenario": scenario, "seeds": len(seeds), "passed": passed, "pass_rate": passed / len(seeds),
            "tracking_error_m": stats(errors), "estimator_error_m": stats(est_errors),
            "failures": dict(sorted(failures.items())),
            "failed_seeds": [s for s, o in zip(seeds, outcomes) if not o.passed],
            "worst_seeds": [{"seed": seeds[i], "worst_error_m": float(errors[i]), "failure": outcomes[i].failure}
                            for i in ranked[:WORST_LISTED]]}


def format_table(summary: dict) -> str:
    def m(value: float | None) -> str:
        return "—" if value is None else f"{value:.3f}"

    def errors(key: str) -> str:
        s = summary[key]
        return f"worst {m(s['worst'])}  mean {m(s['mean'])}  p95 {m(s['p95'])}"

    failed = summary["failed_seeds"]
    lines = [f"sweep {summary['scenario']}: {summary['seeds']} seeds",
             f"{'passed':<22}{summary['passed']} of {summary['seeds']} ({100 * summary['pass_rate']:.1f} %)",
             f"{'tracking error (m)':<22}{errors('tracking_error_m')}",
             f"{'estimator error (m)':<22}{errors('estimator_error_m')}",
             f"{'failures':<22}" + (", ".join(f"{k} {n}" for k, n in summary["failures"].items()) or "none"),
             f"{'failed seeds':<22}" + (" ".join(map(str, failed[:20])) + (" …" if len(failed) > 20 else "")
                                        if failed else "none"),
             f"{'worst seeds':<22}" + ", ".join(
                 f"{w['seed']} ({w['worst_error_m']:.3f} m{', ' + w['failure'] if w['failure'] else ''})"
                 for w in summary["worst_seeds"])]
    return "\n".join(lines)


def write_outputs(out_dir: Path, seeds: list[int], outcomes: list[Outcome], summary: dict) -> list[Path]:
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / "sweep.csv", out_dir / "sweep.json"]
    with paths[0].open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=CSV_COLUMNS)
        writer.writeheader()
        writer.writerows({"seed": seed, **asdict(o)} for seed, o in zip(seeds, outcomes))
    paths[1].write_text(json.dumps(summary, indent=1) + "\n")
    return paths


# ------------------------------------------------------------------------------------------------ CLI
def run_sweep_cli(args: argparse.Namespace) -> int:
    try:
        resolve(scenario_ref(args.scenario))
    except (ValueError, ImportError, OSError, SyntaxError) as exc:
        print(f"flightstack sweep: {exc}", file=sys.stderr)
        return 2
    from flightstack.runs.ray_cluster import RayUnavailable
    start = time.perf_counter()
    try:
        outcomes = run_sweep(args.scenario, args.seeds, args.workers, args.ray, progress=True)
    except RayUnavailable as exc:
        print(f"flightstack sweep: {exc}", file=sys.stderr)
        return 1
    wall_s = time.perf_counter() - start
    summary = summarise(args.scenario, args.seeds, outcomes)
    print(format_table(summary))
    workers = min(args.workers, len(args.seeds))
    where = (f"Ray at {args.ray}" if args.ray else "this process" if workers <= 1 else
             f"a process pool of {workers}")
    print(f"{len(outcomes)} scenarios in {wall_s:.1f} s wall on {where}: "
          f"{len(outcomes) / wall_s * 60.0:.1f} scenarios/min")
    if args.out is not None:
        print(f"wrote {', '.join(map(str, write_outputs(args.out, args.seeds, outcomes, summary)))}")
    return 0
