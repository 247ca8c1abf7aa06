"""Check an exported policy against the torch module it was made from, on random observations.

Each export step runs its artifact (the reloaded TorchScript module, an onnxruntime session) beside the
torch ``PolicyNet`` and refuses to hand it over when the physical actions differ by more than
:data:`TOLERANCE` anywhere (:data:`TORCHSCRIPT_TOLERANCE` for TorchScript). A recurrent policy (``policy(obs, h) → (action, h')``, RAPTOR) is checked
over the same observations taken as one flight, its hidden state carried through both.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import torch

from flightstack.policy.mlp import PolicyNet

TOLERANCE = 1e-5     # largest |exported − torch| allowed on any action component, in the action's units
#: TorchScript runs torch's own kernels, yet on one CI host (not on the development VM, where it is bit-equal)
#: its graph executor differed from eager torch by 1.2e-5 on a 64-64 policy; 1e-4 still catches any real
#: export fault (a lost normalisation or scaling shifts actions by ≥ 1e-2)
TORCHSCRIPT_TOLERANCE = 1e-4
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


def check_agrees(what: str, policy: PolicyNet, run: Callable[[np.ndarray], np.ndarray], card: dict,
                 tolerance: float = TOLERANCE) -> float:
    """Largest deviation of ``run(obs)`` from the torch policy on random observations; raises
    :class:`ExportMismatch` beyond ``tolerance`` (or on a wrong shape or a non-finite action)."""
    obs = random_observations(card)
    return _deviation(what, np.asarray(run(obs)), torch_actions(policy, obs), f"on {len(obs)} observations",
                      tolerance)


def _deviation(what: str, got: np.ndarray, want: np.ndarray, over: str, tolerance: float) -> float:
    """Largest ``|got − want|``; :class:`ExportMismatch` on a wrong shape, a non-finite action or beyond
    ``tolerance`` (``over`` says on what, for the message)."""
    if got.shape != want.shape:
        raise ExportMismatch(f"{what} returned shape {got.shape}, torch {want.shape}")
    err = float(np.max(np.abs(got.astype(np.float64) - want))) if np.isfinite(got).all() else float("inf")
    if not err <= tolerance:
        raise ExportMismatch(f"{what} differs from torch by {err:.3g} (> {tolerance:g}) {over}")
    return err


def is_recurrent(policy: torch.nn.Module) -> bool:
    """A recurrent policy: ``policy(obs, h) → (action, h')``, its initial state the buffer ``h0``
    (:class:`~flightstack.policy.raptor_net.RaptorNet`)."""
    return isinstance(getattr(policy, "h0", None), torch.Tensor)


def recurrent_actions(run: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]], obs: np.ndarray,
                      h0: np.ndarray) -> np.ndarray:
    """The actions of ``run(obs [1, n], h [1, H]) → (action, h')`` over the rows of ``obs`` as one
    flight from ``h0``, the state carried from step to step."""
    h = np.asarray(h0, dtype=np.float32)[None]
    out = []
    for row in np.asarray(obs, dtype=np.float32):
        action, h = run(row[None], h)
        out.append(np.asarray(action)[0])
        h = np.asarray(h, dtype=np.float32)
    return np.array(out)


def torch_recurrent_actions(policy: torch.nn.Module, obs: np.ndarray) -> np.ndarray:
    """The reference for a recurrent policy: the torch module's actions over ``obs`` as one flight."""
    def run(o, h):
        with torch.inference_mode():
            action, h_next = policy(torch.from_numpy(o), torch.from_numpy(h))
        return action.numpy(), h_next.numpy()
    return recurrent_actions(run, obs, policy.h0.numpy())


def check_recurrent_agrees(what: str, policy: torch.nn.Module,
                           run: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]], card: dict,
                           tolerance: float = TOLERANCE) -> float:
    """:func:`check_agrees` for a recurrent policy: the random observations are one flight, the hidden
    state carried through both the artifact's ``run(obs, h)`` and torch from the policy's ``h0``."""
    obs = random_observations(card)
    return _deviation(what, recurrent_actions(run, obs, policy.h0.numpy()), torch_recurrent_actions(policy, obs),
                      f"over a {len(obs)}-step flight", tolerance)
