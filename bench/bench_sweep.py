"""Scenarios per minute of ``flightstack sweep`` on the process pool and on a local Ray instance, and
whether the two give the same table.

    python bench/bench_sweep.py [--scenario hover-wind] [--seeds 1-100] [--workers 2] [--rounds 1]

Starts a Ray head on 127.0.0.1 with ``--workers`` CPUs (:class:`flightstack.runs.local_ray.LocalRayHead`),
runs ``flightstack sweep SCENARIO --seeds SEEDS`` once on a pool of ``--workers`` processes and once on
that Ray instance (each in a fresh interpreter, as a user runs it), and prints each one's scenarios per
minute (the sweep's own figure, from its first flight submitted to its last result; and the whole
command's, start-up included), then whether the tables, ``sweep.csv`` and ``sweep.json`` are the same,
byte for byte, and the table. ``--rounds N`` alternates the two N times (pool, Ray, pool, Ray, …): on a
shared machine the load changes from one sweep to the next.
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from flightstack.runs.local_ray import LocalRayHead

RATE = re.compile(r"(\d+) scenarios in ([\d.]+) s wall on (.*): ([\d.]+) scenarios/min")


def sweep(argv: list[str], env: dict | None) -> tuple[str, float]:
    """``flightstack sweep ARGV``: its stdout and the command's wall seconds."""
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "flightstack.cli", "sweep", *argv], env=env, capture_output=True,
                          text=True, check=True)
    return done.stdout, time.perf_counter() - start


def table(stdout: str) -> list[str]:
    return [line for line in stdout.splitlines() if not RATE.search(line) and not line.startswith("wrote ")]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="hover-wind")
    parser.add_argument("--seeds", default="1-100")
    parser.add_argument("--workers", type=int, default=2, help="pool processes, and the Ray instance's CPUs")
    parser.add_argument("--rounds", type=int, default=1, help="pool and Ray sweeps, alternated, this many times")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        common = [args.scenario, "--seeds", args.seeds]
        outs: dict[str, list[str]] = {"pool": [], "ray": []}
        with LocalRayHead(args.workers, root / "ray") as head:
            runs = {"pool": ([*common, "--workers", str(args.workers)], None),
                    "ray": ([*common, "--ray", head.address], head.client_env())}
            for k in range(args.rounds):
                for label, (argv, env) in runs.items():
                    out, wall_s = sweep([*argv, "--out", str(root / f"{label}{k}")], env)
                    outs[label].append(out)
                    n, sweep_s, where, per_min = RATE.search(out).groups()
                    print(f"{label:>4}: {n} scenarios on {where}: {per_min} scenarios/min ({sweep_s} s), "
                          f"{int(n) / wall_s * 60:.1f}/min with start-up ({wall_s:.1f} s)", flush=True)
        tables = {table(out) == table(outs["pool"][0]) for out in outs["pool"] + outs["ray"]}
        same_files = all((root / f"{label}{k}" / f).read_bytes() == (root / "pool0" / f).read_bytes()
                         for label in runs for k in range(args.rounds) for f in ("sweep.csv", "sweep.json"))
        print(f"tables equal: {tables == {True}}; sweep.csv and sweep.json equal: {same_files}")
        print("\n".join(table(outs["pool"][0])))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
