"""The regression loop behaviour cloning shares (quad spans and the plane's attitude span): Adam with a
cosine learning-rate schedule over shuffled minibatches, the train and validation loss after each epoch."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import torch

Loss = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]     # (network output, label) → scalar


def fit_supervised(net: torch.nn.Module, loss: Loss, train: tuple[torch.Tensor, torch.Tensor],
                   val: tuple[torch.Tensor, torch.Tensor], config: Mapping, seed: int, *, batch_size: int,
                   lr: float, desc: str, progress: bool) -> tuple[float, list[tuple[float, float]]]:
    """Fit ``net`` in place; (validation loss before, [(train, validation) loss per epoch]). ``config`` may set
    ``epochs`` (40), ``batch_size`` and ``lr`` (the defaults given); ``seed`` orders the minibatches."""
    from tqdm import tqdm

    (xt, yt), (xv, yv) = train, val
    generator = torch.Generator().manual_seed(seed)
    epochs, batch = int(config.get("epochs", 40)), int(config.get("batch_size", batch_size))
    optimiser = torch.optim.Adam(net.parameters(), lr=float(config.get("lr", lr)))
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, max(epochs, 1),
                                                          eta_min=0.05 * optimiser.defaults["lr"])

    def loss_on(xs: torch.Tensor, ys: torch.Tensor) -> float:
        with torch.no_grad():
            return float(loss(net(xs), ys)) if len(xs) else math.nan

    initial_val = loss_on(xv, yv)
    curve: list[tuple[float, float]] = []
    bar = tqdm(range(epochs), desc=desc, disable=not progress, leave=False)
    for _ in bar:
        order = torch.randperm(len(xt), generator=generator)
        for b0 in range(0, len(xt), batch):
            rows = order[b0:b0 + batch]
            optimiser.zero_grad()
            loss(net(xt[rows]), yt[rows]).backward()
            optimiser.step()
        schedule.step()
        curve.append((loss_on(xt, yt), loss_on(xv, yv)))
        bar.set_postfix(train=f"{curve[-1][0]:.4f}", val=f"{curve[-1][1]:.4f}")
    return initial_val, curve
