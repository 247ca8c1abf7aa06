"""Seed lists as the command line writes them: ``1-1000``, ``1,5,9``, or both, ``1-3,10``."""

from __future__ import annotations

import re

_PART = re.compile(r"(\d+)(?:-(\d+))?")


def parse_seeds(text: str) -> list[int]:
    """The seeds (whole numbers ≥ 0) of ``text`` in the order written, ranges inclusive; ``ValueError`` for
    a bad or repeated seed, or a range written backwards."""
    seeds: list[int] = []
    for part in text.split(","):
        match = _PART.fullmatch(part.strip())
        if match is None:
            raise ValueError(f"expected seeds as N, N-M or a comma list of them (e.g. 1-1000 or 1,5,9), "
                             f"got {text!r}")
        first = int(match[1])
        last = int(match[2]) if match[2] is not None else first
        if last < first:
            raise ValueError(f"seed range {part.strip()!r} runs backwards")
        seeds.extend(range(first, last + 1))
    if len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds {text!r} name a seed twice")
    return seeds
