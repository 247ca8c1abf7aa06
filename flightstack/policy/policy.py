"""A loaded policy: its card, its network, and one call ``act(observation) → action``.

The runtime talks to a policy only through :class:`Policy` (``act``, ``reset`` and the card's
properties), so a recurrent policy with a hidden state, or an external one (RAPTOR), plugs in as a
subclass: ``reset`` clears the hidden state when the policy starts watching a flight (load, arming), and
shadow mode keeps feeding it so that it has adapted by the time it is engaged.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from flightstack.policy.mlp import PolicyNet
from flightstack.policy.observations import BUILDERS, ObservationBuilder
from flightstack.policy.span import Span


class Policy:
    def __init__(self, card: dict, net: PolicyNet, path: Path | None = None):
        self.card = card
        self.net = net.eval()
        self.path = path
        self.name: str = card["name"]
        self.vehicle: str = card["vehicle"]
        self.span = Span(card["span"][0], card["span"][1], card["output"])
        self.builder: ObservationBuilder = BUILDERS[card["observation"]["builder"]]
        self.rate_hz = float(card["rate_hz"])
        self.obs_size = int(card["observation"]["size"])
        self.action_size = int(card["action"]["size"])

    def reset(self) -> None:
        """Forget any internal state (a feed-forward network has none)."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Physical action (float64) for one raw observation."""
        with torch.inference_mode():
            out = self.net(torch.from_numpy(np.asarray(obs, dtype=np.float32)))
        return out.numpy().astype(np.float64)

    def __repr__(self) -> str:
        return f"Policy({self.name!r}, {self.vehicle}, span {self.span}, {self.span.output}, {self.rate_hz:g} Hz)"
