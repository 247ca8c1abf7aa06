"""Export a policy as TorchScript: one file, raw observation in, physical action out, card inside.

    torch.jit.load(path, _extra_files={"card.json": ""})   # fills the dict with the card's JSON

The scripted module is the runtime's own ``PolicyNet`` (normalisation, network, action scaling), taking a
float32 tensor ``[..., obs_size]``; LibTorch (C++) loads it without Python. A recurrent policy
(:class:`~flightstack.policy.raptor_net.RaptorNet`) is scripted the same way and takes and returns its
hidden state: ``module(obs [batch, n], h [batch, H]) → (action, h')``, ``module.h0`` the initial state.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from flightstack.policy.export_check import (TORCHSCRIPT_TOLERANCE, check_agrees, check_recurrent_agrees,
                                             is_recurrent)
from flightstack.policy.mlp import PolicyNet

CARD_FILE = "card.json"


def export_torchscript(card: dict, policy: PolicyNet | torch.nn.Module, out: str | Path) -> tuple[list[Path], float]:
    """Write the TorchScript file; returns ([path], largest deviation of the reloaded module from torch)."""
    out = Path(out)
    policy = policy.eval()
    with torch.no_grad():
        scripted = torch.jit.script(policy)
    torch.jit.save(scripted, str(out), _extra_files={CARD_FILE: json.dumps(card)})
    loaded = torch.jit.load(str(out), map_location="cpu")

    if is_recurrent(policy):
        def step(obs, h):
            with torch.inference_mode():
                action, h_next = loaded(torch.from_numpy(obs), torch.from_numpy(h))
            return action.numpy(), h_next.numpy()
        return [out], check_recurrent_agrees("the TorchScript module", policy, step, card, TORCHSCRIPT_TOLERANCE)

    def run(obs):
        with torch.inference_mode():
            return loaded(torch.from_numpy(obs)).numpy()

    return [out], check_agrees("the TorchScript module", policy, run, card, TORCHSCRIPT_TOLERANCE)
