"""A loaded policy: its card, its network, and one call ``act(observation) → action``.

The runtime talks to a policy only through :class:`Policy` (``act``, ``reset`` and the card's
properties), so a recurrent policy with a hidden state, or an external one (RAPTOR), plugs in as a
subclass: ``reset`` clears the hidden state when the policy starts watching a flight (load, arming), and
shadow mode keeps feeding it so that it has adapted by the time it is engaged.

``act`` runs the network's numpy twin (:class:`~flightstack.policy.mlp.NumpyPolicyNet`: a 64-64 MLP in
~6 µs a call, ~11 µs inside the flight loop, against ~45 and ~80 µs in torch eager) when the network is
one it mirrors, else torch; ``act_torch`` always runs the torch module, the source of truth the twin is
tested against. The twin views the module's weights, so training them in place is seen at once;
assigning ``net`` makes a new twin.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from flightstack.policy.mlp import NumpyPolicyNet, PolicyNet
from flightstack.policy.observations import BUILDERS, ObservationBuilder
from flightstack.policy.span import Span


class Policy:
    numpy_net: NumpyPolicyNet | None = None     # the network's numpy twin; None: ``act`` runs torch
    _net: PolicyNet | None = None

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

    @property
    def net(self) -> PolicyNet | None:
        return self._net

    @net.setter
    def net(self, module: PolicyNet | None) -> None:
        self._net = module
        self.numpy_net = NumpyPolicyNet.mirror(module)

    @property
    def export_net(self) -> torch.nn.Module | None:
        """The torch module the exporters take (raw observation → physical action): the network itself."""
        return self._net

    def reset(self) -> None:
        """Forget any internal state (a feed-forward network has none)."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Physical action (float64) for one raw observation: the numpy twin's when there is one."""
        if self.numpy_net is not None:
            return self.numpy_net(obs)
        return self.act_torch(obs)

    def act_torch(self, obs: np.ndarray) -> np.ndarray:
        """:meth:`act` computed by the torch module itself."""
        with torch.inference_mode():
            out = self.net(torch.from_numpy(np.asarray(obs, dtype=np.float32)))
        return out.numpy().astype(np.float64)

    def __repr__(self) -> str:
        return f"Policy({self.name!r}, {self.vehicle}, span {self.span}, {self.span.output}, {self.rate_hz:g} Hz)"
