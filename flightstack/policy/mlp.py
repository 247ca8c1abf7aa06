"""The policy network: a multilayer perceptron built from a policy card's ``architecture``.

``Mlp`` is the bare network (its ``state_dict`` is what a policy file stores: ``layers.<i>.weight`` /
``layers.<i>.bias``, float32, ``torch.nn.Sequential`` numbering). ``PolicyNet`` wraps it with the card's
observation normalisation and action scaling, so that ``PolicyNet(obs) → physical action`` is the whole
policy in one module, the same one the runtime flies and the exporter traces:

    action = offset + scale * out_act(Linear(...act(Linear((obs - obs_mean) / obs_std))...))

``NumpyPolicyNet`` runs that same forward pass in float32 numpy on views of the module's weights: the
flight loop's inference path (:meth:`flightstack.policy.policy.Policy.act`).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np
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


class NumpyPolicyNet:
    """:class:`PolicyNet`'s forward pass in float32 numpy: the flight loop's inference, one observation a call.

    The torch module stays the source of truth (it is what is saved, trained and exported); this runs the
    very same float32 arithmetic on views of its parameters and buffers (no copy: an in-place change of
    the weights — an optimiser step, ``load_state_dict`` — is seen at once; a change of their dtype or
    device is not, so :meth:`mirror` again after one). Written by hand because no library runs a network
    this small for one sample without a large per-call overhead: torch eager dispatches ~6 µs per
    Linear / activation (a 64-64 policy: ~45 µs a call in a tight loop, ~80–100 µs inside the flight loop,
    where its long code path runs cache-cold), ONNX Runtime ~8 µs a call (and is an optional
    dependency); this dozen numpy operations takes ~6 µs, ~11 µs in the loop (``bench/bench_policy.py``).
    Preallocated output buffers measured no faster (6.0 vs 6.1 µs), so each call allocates and one
    object may serve several threads.

    Equal to torch within 1e-6 (rtol and atol; tests/test_policy_speed.py): both round the observation to
    float32 and compute in float32; only the summation order inside a matrix-vector product and where
    the bias is added may differ, a few float32 ulps.
    """

    def __init__(self, layers: list[tuple[np.ndarray, np.ndarray, Callable[[np.ndarray], np.ndarray] | None]],
                 obs_mean: np.ndarray, obs_std: np.ndarray, scale: np.ndarray, offset: np.ndarray):
        self.layers = layers              # (weightᵀ, bias, activation or None) per Linear
        self.obs_mean, self.obs_std, self.scale, self.offset = obs_mean, obs_std, scale, offset

    @classmethod
    def mirror(cls, module: nn.Module | None) -> "NumpyPolicyNet | None":
        """The numpy twin of a :class:`PolicyNet` around an :class:`Mlp` (float32, CPU); None for any
        other module, which then runs in torch."""
        if not isinstance(module, PolicyNet) or not isinstance(module.net, Mlp):
            return None
        tensors = [module.obs_mean, module.obs_std, module.scale, module.offset, *module.net.parameters()]
        if any(t.dtype != torch.float32 or t.device.type != "cpu" for t in tensors):
            return None
        layers: list = []
        for m in module.net.layers:
            if isinstance(m, nn.Linear):
                layers.append((_view(m.weight).T, _view(m.bias), None))
            elif type(m) in _NUMPY_ACTIVATIONS and layers and layers[-1][2] is None:
                layers[-1] = (*layers[-1][:2], _NUMPY_ACTIVATIONS[type(m)](m))
            else:
                return None
        return cls(layers, *(_view(t) for t in (module.obs_mean, module.obs_std, module.scale, module.offset)))

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Physical action (float64) for one raw observation (or a batch of them, one per row)."""
        x = (np.asarray(obs, dtype=np.float32) - self.obs_mean) / self.obs_std
        for weight_t, bias, activation in self.layers:
            x = x @ weight_t + bias
            if activation is not None:
                x = activation(x)
        return (self.offset + self.scale * x).astype(np.float64)


def _view(t: torch.Tensor) -> np.ndarray:
    return t.detach().numpy()


def _elu(m: nn.ELU) -> Callable[[np.ndarray], np.ndarray]:
    alpha = np.float32(m.alpha)
    return lambda x: np.where(x > 0, x, alpha * np.expm1(np.minimum(x, np.float32(0))))


#: numpy functions for the activations of :data:`ACTIVATIONS`, each made from its torch module
_NUMPY_ACTIVATIONS: dict[type[nn.Module], Callable[[nn.Module], Callable[[np.ndarray], np.ndarray]]] = {
    nn.Tanh: lambda m: np.tanh,
    nn.ReLU: lambda m: lambda x: np.maximum(x, np.float32(0)),
    nn.ELU: _elu,
}
