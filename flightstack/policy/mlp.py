"""The policy network: a multilayer perceptron built from a policy card's ``architecture``.

``Mlp`` is the bare network (its ``state_dict`` is what a policy file stores: ``layers.<i>.weight`` /
``layers.<i>.bias``, float32, ``torch.nn.Sequential`` numbering). ``PolicyNet`` wraps it with the card's
observation normalisation and action scaling, so that ``PolicyNet(obs) → physical action`` is the whole
policy in one module, the same one the runtime flies and the exporter traces:

    action = offset + scale * out_act(Linear(...act(Linear((obs - obs_mean) / obs_std))...))
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

#: activation names a card may use, hidden or output ("none": identity, no module in ``layers``)
ACTIVATIONS: dict[str, type[nn.Module]] = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU}
OUTPUT_ACTIVATIONS = ("tanh", "none")


class Mlp(nn.Module):
    def __init__(self, in_size: int, out_size: int, hidden: Sequence[int], activation: str = "tanh",
                 output_activation: str = "tanh"):
        super().__init__()
        if activation not in ACTIVATIONS:
            raise ValueError(f"unknown activation {activation!r}; known: {sorted(ACTIVATIONS)}")
        if output_activation not in OUTPUT_ACTIVATIONS:
            raise ValueError(f"unknown output activation {output_activation!r}; known: {OUTPUT_ACTIVATIONS}")
        sizes = [int(in_size), *(int(h) for h in hidden), int(out_size)]
        if min(sizes) < 1:
            raise ValueError(f"layer sizes must be positive, got {sizes}")
        layers: list[nn.Module] = []
        for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:])):
            layers.append(nn.Linear(a, b))
            if i < len(sizes) - 2:
                layers.append(ACTIVATIONS[activation]())
        if output_activation == "tanh":
            layers.append(nn.Tanh())
        self.layers = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.layers(x)


def mlp_from_architecture(architecture: dict, in_size: int, out_size: int) -> Mlp:
    """The network a card's ``architecture`` describes (``type`` must be ``"mlp"``)."""
    if architecture.get("type") != "mlp":
        raise ValueError(f"architecture type {architecture.get('type')!r} is not supported (only 'mlp')")
    return Mlp(in_size, out_size, architecture.get("hidden", []), architecture.get("activation", "tanh"),
               architecture.get("output_activation", "tanh"))


class PolicyNet(nn.Module):
    """Raw observation → physical action: normalisation, the network, action scaling.

    The normalisation and scaling vectors are non-persistent buffers: they live in the card, so the
    ``state_dict`` of this module and of its ``net`` hold the same (network-only) keys under ``net.``.
    """

    def __init__(self, net: nn.Module, obs_mean: Sequence[float], obs_std: Sequence[float],
                 scale: Sequence[float], offset: Sequence[float]):
        super().__init__()
        self.net = net
        f32 = torch.float32
        self.register_buffer("obs_mean", torch.tensor(list(obs_mean), dtype=f32), persistent=False)
        self.register_buffer("obs_std", torch.tensor(list(obs_std), dtype=f32), persistent=False)
        self.register_buffer("scale", torch.tensor(list(scale), dtype=f32), persistent=False)
        self.register_buffer("offset", torch.tensor(list(offset), dtype=f32), persistent=False)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.offset + self.scale * self.net((obs - self.obs_mean) / self.obs_std)
