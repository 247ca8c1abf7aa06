"""``flightstack train CONFIG --out DIR [--resume] [--seed N | --seeds LIST] [--workers W | --ray ADDRESS]
[--model FILE]``: train a policy as a TOML config says.

A config (``models/train/*.toml``, read with :mod:`tomllib`) names its ``method``: ``"ppo"``
(:func:`flightstack.learning.ppo.train_ppo`, reinforcement learning in the batched simulator),
``"hwangbo"`` (:func:`flightstack.learning.hwangbo.train_hwangbo`, the seed-002 method: value function,
branched exploration, natural-gradient step, in the same simulator), ``"bc"``
(:func:`flightstack.learning.bc.train_bc`, behaviour cloning from a dataset) or ``"plane_bc"``
(:func:`flightstack.learning.plane_bc.train_plane_bc`, the fixed wing's attitude loop cloned from plane
logs); each is imported only when
it runs. ``seed`` in the config is the default of ``--seed``. A relative ``model_file`` (PPO's vehicle
model) is taken relative to the config's folder; the BC keys (``logs``, ``dataset``) go to BC as written.
Output in DIR: ``policy.pt`` (the policy file); for PPO and the seed-002 method also checkpoints
(``--resume`` continues from the last), ``learning_curve.png`` / ``.csv`` and ``summary.json``.

The same config and seed give the same policy, bit for bit, on one machine and torch build, at the
config's ``threads`` (one unless it says otherwise; the seed-002 config uses two).

``--seeds 1-3`` trains once per seed, each into ``DIR/seed<N>``, as independent jobs of
:func:`flightstack.runs.parallel.run_many`: one after another, on ``--workers`` processes, or as tasks on
the Ray cluster at ``--ray`` (which also takes a single ``--seed``). On a cluster of several machines
``DIR`` (and the config's files) must be on a file system they share.
"""

from __future__ import annotations

import argparse
import sys
import tomllib
from dataclasses import dataclass
from pathlib import Path

from flightstack.runs.ray_cluster import RayUnavailable

METHODS = ("ppo", "bc", "hwangbo", "plane_bc")
_RELATIVE_PATHS = ("model_file",)


def load_config(path: Path) -> dict:
    """The TOML config, its relative file paths resolved against its folder; ``ValueError`` if bad."""
    try:
        config = tomllib.loads(path.read_text())
    except OSError as exc:
        raise ValueError(f"cannot read config {path}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ValueError(f"config {path} is not valid TOML: {exc}") from None
    method = config.get("method")
    if method not in METHODS:
        raise ValueError(f"config {path}: method must be one of {METHODS}, got {method!r}")
    for key in _RELATIVE_PATHS:
        if isinstance(config.get(key), str) and not Path(config[key]).is_absolute():
            config[key] = str((path.parent / config[key]).resolve())
    return config


def train(config: dict, out_dir: Path, seed: int, resume: bool = False, progress: bool = True) -> Path:
    """Dispatch to the config's method; returns the policy file written."""
    if config["method"] == "ppo":
        from flightstack.learning.ppo import train_ppo
        return train_ppo(config, out_dir, seed, resume=resume, progress=progress)
    if config["method"] == "hwangbo":
        from flightstack.learning.hwangbo import train_hwangbo
        return train_hwangbo(config, out_dir, seed, resume=resume, progress=progress)
    if resume:
        raise ValueError("--resume is supported for methods 'ppo' and 'hwangbo' only")
    if config["method"] == "plane_bc":
        from flightstack.learning.plane_bc import train_plane_bc
        return train_plane_bc(config, out_dir, seed)
    from flightstack.learning.bc import train_bc
    return train_bc(config, out_dir, seed)


@dataclass(frozen=True)
class TrainJob:
    """One training run, a job for :func:`train_job` (in this process, a worker or a Ray task)."""
    config: dict
    out_dir: Path
    seed: int
    resume: bool = False


def train_job(job: TrainJob) -> Path:
    """:func:`train` without progress bars (several at once would garble them)."""
    return train(job.config, job.out_dir, job.seed, resume=job.resume, progress=False)


def run_train(args: argparse.Namespace) -> int:
    if args.seeds is not None and args.seed is not None:
        print("flightstack train: give --seed or --seeds, not both", file=sys.stderr)
        return 2
    try:
        config = load_config(Path(args.config))
    except ValueError as exc:
        print(f"flightstack train: {exc}", file=sys.stderr)
        return 2
    if args.model is not None:                    # the identified vehicle instead of the config's [model]
        config["model_file"] = str(Path(args.model).resolve())
    out = Path(args.out)
    seed = args.seed if args.seed is not None else int(config.get("seed", 0))
    try:
        if args.seeds is None and args.ray is None:
            paths = [train(config, out, seed, resume=args.resume)]
        else:
            from flightstack.runs.parallel import run_many
            seeds = args.seeds or [seed]
            jobs = [TrainJob(config, (out / f"seed{s}" if args.seeds else out).resolve(), s, args.resume)
                    for s in seeds]
            paths = run_many(train_job, jobs, args.workers, args.ray)
    except (ValueError, FileNotFoundError, TypeError) as exc:   # bad config values, nothing to resume
        print(f"flightstack train: {exc}", file=sys.stderr)
        return 2
    except RayUnavailable as exc:
        print(f"flightstack train: {exc}", file=sys.stderr)
        return 1
    for path in paths:
        print(f"wrote {path}")
    return 0
