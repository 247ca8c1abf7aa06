"""RAPTOR's network (Dense 16 ReLU → GRU 16 → Dense 4) outside the ``foundation-policy`` package: its
weights read from the package's loaded checkpoint, a float32 numpy twin for the flight loop and a torch
twin for the exporters. Both take flightstack's raw ``raptor_v1`` observation (previous action as motor
commands, rotor-speed fractions) and give flightstack's motor commands, with the card's action map
around RAPTOR's [−1, 1]:

    u_prev = (m_prev − offset) / scale;  u, h' = raptor(obs with u_prev, h);  m = offset + scale clip(u, −1, 1)

The GRU is the package's (and ``torch.nn.GRUCell``'s) gate order r, z, n:
``r, z = σ(W_i x + b_i + W_h h + b_h)[r, z]``, ``n = tanh(W_in x + b_in + r (W_hn h + b_hn))``,
``h' = z h + (1 − z) n``. The package stays the reference the twins are tested against
(tests/test_raptor.py).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from scipy.special import expit
from torch import nn

PREV = slice(18, 22)                   # the previous action in the raptor_v1 observation


@dataclass(frozen=True)
class RaptorWeights:
    """The checkpoint's float32 arrays, in the package's (and torch's) [out, in] layout."""
    w_in: np.ndarray        # [16, 22] input Dense (ReLU)
    b_in: np.ndarray        # [16]
    w_ih: np.ndarray        # [48, 16] GRU input weights, gates r, z, n
    b_ih: np.ndarray        # [48]
    w_hh: np.ndarray        # [48, 16] GRU hidden weights
    b_hh: np.ndarray        # [48]
    h0: np.ndarray          # [16] the GRU's trained initial hidden state
    w_out: np.ndarray       # [4, 16] output Dense (identity)
    b_out: np.ndarray       # [4]

    @property
    def hidden_size(self) -> int:
        return self.h0.size


def raptor_weights(model) -> RaptorWeights:
    """The weights of the package's loaded model (``foundation_policy.Raptor()``); ValueError when it is
    not the Dense ReLU → GRU → Dense identity network the twins compute."""
    layers = getattr(model, "layers", [])
    kinds = [type(layer).__name__ for layer in layers]
    acts = [getattr(layer, "activation_function_name", None) for layer in layers]
    if kinds != ["DenseLayer", "GRULayer", "DenseLayer"] or acts[0] != "RELU" or acts[2] != "IDENTITY":
        raise ValueError(f"RAPTOR checkpoint is {kinds} {acts}, not Dense RELU → GRU → Dense IDENTITY")
    dense_in, gru, dense_out = layers

    def f32(a) -> np.ndarray:
        return np.ascontiguousarray(a, dtype=np.float32)

    return RaptorWeights(f32(dense_in.weights), f32(dense_in.biases).reshape(-1), f32(gru.weights_input),
                         f32(gru.biases_input), f32(gru.weights_hidden), f32(gru.biases_hidden),
                         f32(gru.initial_hidden_state).reshape(-1), f32(dense_out.weights),
                         f32(dense_out.biases).reshape(-1))


class NumpyRaptorNet:
    """RAPTOR's forward pass for one observation in float32 numpy, the GRU's hidden state kept here.

    Written by hand because no library runs this 2 k-parameter GRU for one sample without a large per-call
    overhead (on the development machine, ``bench/bench_policy.py``: the package's own numpy
    ``evaluate_step`` with the action map around it 17–26 µs, torch eager ~64 µs, TorchScript ~38 µs,
    ONNX Runtime ~17 µs; this ~11 µs). Per call it is a dozen numpy operations on preallocated buffers,
    the constant work folded into the weights at construction:

    * the observation goes into ``x = [obs, 1]`` (float64 → float32 in the copy) and the input layer's
      bias is its last column; the previous-action map ``(m − offset) / scale`` is folded into the
      columns of the previous action;
    * ``v = [relu(W_in x), h, 1]``, and one [64, 33] matrix gives ``[g_rz, g_in, g_hn]`` (the r, z
      sums of both halves with both biases, then the two n halves apart);
    * the output layer is scaled by the action map, then clipped to ``offset ± scale``.

    Equal to the package within a few float32 ulps per step (the folded sums round differently);
    tests/test_raptor.py bounds it at 1e-5 over the checkpoint's 500-step example and random flights.
    Not thread-safe (the buffers and the state are the object's).
    """

    def __init__(self, weights: RaptorWeights, scale: Sequence[float], offset: Sequence[float]):
        w = weights
        n = self.hidden_size = w.hidden_size
        scale64, offset64 = np.asarray(scale, np.float64), np.asarray(offset, np.float64)
        w_in = w.w_in.astype(np.float64)
        b_in = w.b_in.astype(np.float64) - w_in[:, PREV] @ (offset64 / scale64)   # u = m / scale − offset / scale
        w_in[:, PREV] /= scale64
        self._w_x = np.hstack([w_in, b_in[:, None]]).astype(np.float32)            # [16, 23]
        g = np.zeros((4 * n, 2 * n + 1))                                            # [64, 33] on v = [a, h, 1]
        g[:2 * n, :n], g[:2 * n, n:2 * n] = w.w_ih[:2 * n], w.w_hh[:2 * n]
        g[:2 * n, -1] = w.b_ih[:2 * n].astype(np.float64) + w.b_hh[:2 * n]
        g[2 * n:3 * n, :n], g[2 * n:3 * n, -1] = w.w_ih[2 * n:], w.b_ih[2 * n:]
        g[3 * n:, n:2 * n], g[3 * n:, -1] = w.w_hh[2 * n:], w.b_hh[2 * n:]
        self._w_g = g.astype(np.float32)
        self._w_o = (scale64[:, None] * w.w_out).astype(np.float32)                # action = offset + scale u
        self._b_o = (offset64 + scale64 * w.b_out).astype(np.float32)
        self._lo, self._hi = (offset64 - scale64).astype(np.float32), (offset64 + scale64).astype(np.float32)
        self._h0 = w.h0.copy()
        self._x = np.ones(w.w_in.shape[1] + 1, np.float32)
        self._v = np.ones(2 * n + 1, np.float32)
        self._a, self._h = self._v[:n], self._v[n:2 * n]                            # views into v
        self.reset()

    @property
    def hidden(self) -> np.ndarray:
        """The GRU's hidden state (a copy)."""
        return self._h.copy()

    def reset(self) -> None:
        """Back to the checkpoint's initial hidden state."""
        self._h[:] = self._h0

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """Motor commands (float64) for one raw ``raptor_v1`` observation; advances the hidden state."""
        n = self.hidden_size
        x, v, h = self._x, self._v, self._h
        x[:-1] = obs
        np.maximum(self._w_x @ x, np.float32(0), out=self._a)
        g = self._w_g @ v
        rz = expit(g[:2 * n])
        z = rz[n:]
        new = np.tanh(g[2 * n:3 * n] + rz[:n] * g[3 * n:])
        h *= z                                                # h' = z h + (1 − z) n, in place
        h += (np.float32(1) - z) * new
        # np.minimum(np.maximum()) rather than np.clip: the same (NaN passes), a third of np.clip's 2 µs
        return np.minimum(np.maximum(self._w_o @ h + self._b_o, self._lo), self._hi).astype(np.float64)


class RaptorNet(nn.Module):
    """RAPTOR as a torch module, ``(obs [batch, 22], h [batch, 16]) → (motor commands [batch, 4], h')``: an
    ``nn.Linear`` + ReLU, an ``nn.GRUCell`` and an ``nn.Linear`` loaded from the checkpoint, the card's
    action map around them (non-persistent buffers). The hidden state is an explicit input and output, so
    TorchScript and ONNX exports are stateless; :attr:`h0` is the state to start (or reset) from."""

    def __init__(self, weights: RaptorWeights, scale: Sequence[float], offset: Sequence[float]):
        super().__init__()
        w = weights
        self.hidden_size = w.hidden_size
        self.prev_start = PREV.start                      # the previous action: obs[prev_start:]
        self.input = nn.Linear(w.w_in.shape[1], w.w_in.shape[0])
        self.gru = nn.GRUCell(w.w_ih.shape[1], w.hidden_size)
        self.output = nn.Linear(w.w_out.shape[1], w.w_out.shape[0])
        with torch.no_grad():
            for param, value in ((self.input.weight, w.w_in), (self.input.bias, w.b_in),
                                 (self.gru.weight_ih, w.w_ih), (self.gru.bias_ih, w.b_ih),
                                 (self.gru.weight_hh, w.w_hh), (self.gru.bias_hh, w.b_hh),
                                 (self.output.weight, w.w_out), (self.output.bias, w.b_out)):
                param.copy_(torch.from_numpy(value))
        f32 = torch.float32
        self.register_buffer("h0", torch.from_numpy(w.h0.copy()), persistent=False)
        self.register_buffer("scale", torch.tensor(list(scale), dtype=f32), persistent=False)
        self.register_buffer("offset", torch.tensor(list(offset), dtype=f32), persistent=False)

    def forward(self, obs: torch.Tensor, h: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([obs[..., :self.prev_start], (obs[..., self.prev_start:] - self.offset) / self.scale], dim=-1)
        h_next = self.gru(torch.relu(self.input(x)), h)
        u = torch.clamp(self.output(h_next), -1.0, 1.0)
        return self.offset + self.scale * u, h_next
