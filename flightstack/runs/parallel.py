"""One way to run many independent, seeded jobs: ``fn(job)`` for every job, results in the order of the
jobs, in this process, on a local process pool, or as tasks on a Ray cluster.

    results = run_many(fly, jobs, workers=4)                 # 4 processes on this machine
    results = run_many(fly, jobs, ray_address="auto")        # the Ray cluster started here with `ray start`

``fn`` and the jobs must pickle (a module-level function; dataclasses, numbers, paths): the pool's
processes are started with ``spawn`` and import ``fn``'s module afresh, Ray's workers do the same on every
node (so a script that calls it with ``workers`` > 1 needs the ``if __name__ == "__main__":`` guard that
``spawn`` asks for). Every job runs on one torch thread, so a seeded job gives the same result, bit for
bit, wherever it runs: only the wall time depends on the backend.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from typing import TypeVar

J = TypeVar("J")
R = TypeVar("R")


def one_thread() -> None:
    """What each worker does first: torch on one thread (the figures then match across backends, and the
    workers do not oversubscribe the cores)."""
    import torch
    torch.set_num_threads(1)


def _call(fn: Callable[[J], R], job: J) -> R:
    one_thread()
    return fn(job)


def iter_many(fn: Callable[[J], R], jobs: Sequence[J], workers: int = 1,
              ray_address: str | None = None) -> Iterator[R]:
    """``fn(job)`` for each job, yielded in job order: on Ray when ``ray_address`` is given (a task of one
    CPU per job), else on ``workers`` spawned processes (in this process for one worker)."""
    if ray_address is not None:
        yield from _on_ray(fn, jobs, ray_address)
    elif workers <= 1:
        one_thread()
        yield from map(fn, jobs)
    else:
        import multiprocessing
        processes = max(1, min(workers, len(jobs)))
        with multiprocessing.get_context("spawn").Pool(processes, initializer=one_thread) as pool:
            yield from pool.imap(fn, jobs)


def run_many(fn: Callable[[J], R], jobs: Sequence[J], workers: int = 1, ray_address: str | None = None) -> list[R]:
    """:func:`iter_many` as a list."""
    return list(iter_many(fn, jobs, workers, ray_address))


def _on_ray(fn: Callable[[J], R], jobs: Sequence[J], address: str) -> Iterator[R]:
    from flightstack.runs.ray_cluster import connect, connected
    already = connected()
    ray = connect(address)
    task = ray.remote(num_cpus=1)(_call)
    fn_ref = ray.put(fn)
    refs = [task.remote(fn_ref, job) for job in jobs]
    done = 0
    try:
        for ref in refs:
            yield ray.get(ref)
            done += 1
    finally:
        for ref in refs[done:]:         # stopped early (an error, or the caller gave up): drop the rest
            ray.cancel(ref)
        if not already:
            ray.shutdown()
