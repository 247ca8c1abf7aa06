"""A training run's learning curve: one row per iteration, saved as CSV and drawn as a PNG (matplotlib's
Agg backend, no display needed)."""

from __future__ import annotations

import csv
import math
from pathlib import Path


def save_curve_csv(curve: list[dict], path: Path) -> None:
    if not curve:
        return
    with open(path, "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(curve[0]))
        writer.writeheader()
        writer.writerows(curve)


def plot_learning_curve(curve: list[dict], path: Path, title: str, x: str = "iteration",
                        ys: tuple[str, ...] = ("mean_step_reward", "mean_episode_return")) -> None:
    """One panel per ``ys`` column against ``x``; NaN points (no episode ended) are skipped."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(ys), 1, figsize=(7, 2.6 * len(ys)), sharex=True, squeeze=False)
    for ax, key in zip(axes[:, 0], ys):
        pts = [(row[x], row[key]) for row in curve if key in row and not math.isnan(row[key])]
        if pts:
            ax.plot(*zip(*pts), lw=1.2)
        ax.set_ylabel(key.replace("_", " "))
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel(x)
    axes[0, 0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
