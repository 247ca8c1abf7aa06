"""Check an exported policy against the torch module it was made from, on random observations.

Each export step runs its artifact (the reloaded TorchScript module, an onnxruntime session) beside the
torch ``PolicyNet`` and refuses to hand it over when the physical actions differ by more than
:data:`TOLERANCE` anywhere.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from flightstack.policy.mlp import PolicyNet

TOLERANCE = 1e-5     # largest |exported − torch| allowed on any action component, in the action's units
N_CHECK = 1000


class ExportMismatch(RuntimeError):
    """An exported policy that does not compute what the torch policy computes."""


def random_observations(card: dict, n: int = N_CHECK, seed: int = 0) -> np.ndarray:
    """``n`` float32 observations spread over ±3 σ of the card's normalisation, shape (n, size)."""
    rng = np.random.default_rng(seed)
    mean, std = np.asarray(card["obs_mean"]), np.asarray(card["obs_std"])
    return (mean + std * rng.uniform(-3.0, 3.0, (n, mean.size))).astype(np.float32)


def torch_actions(policy: PolicyNet, obs: np.ndarray) -> np.ndarray:
    """The reference: the torch policy's physical actions, float32, one row per observation."""
    with torch.inference_mode():
        return policy(torch.from_numpy(np.asarray(obs, dtype=np.float32))).numpy()


def check_agrees(what: str, policy: PolicyNet, run: Callable[[np.ndarray], np.ndarray], card: dict) -> float:
    """Largest deviation of ``run(obs)`` from the torch policy on random observations; raises
    :class:`ExportMismatch` beyond :data:`TOLERANCE` (or on a wrong shape or a non-finite action)."""
    obs = random_observations(card)
    want = torch_actions(policy, obs)
    got = np.asarray(run(obs))
    if got.shape != want.shape:
        raise ExportMismatch(f"{what} returned shape {got.shape}, torch {want.shape}")
    err = float(np.max(np.abs(got.astype(np.float64) - want))) if np.isfinite(got).all() else float("inf")
    if not err <= TOLERANCE:
        raise ExportMismatch(f"{what} differs from torch by {err:.3g} (> {TOLERANCE:g}) on {len(obs)} observations")
    return err
