"""Export a policy (an MLP, or RAPTOR's GRU) as a dependency-free C99 source + header pair that a flight
controller compiles.

    written = export_c(card, policy, "out/hover")     # out/hover.h + out/hover.c

``policy`` is the ``PolicyNet`` (flightstack.policy.mlp) of a loaded policy file; the C is generated from
its modules and buffers, so it computes what the network computes.

The generated ``void <name>_policy(const float obs[N], float action[M])`` takes the RAW observation and
writes the PHYSICAL action: ``action = offset + scale * mlp((obs - obs_mean) / obs_std)``, in float32
throughout (what a Cortex-M FPU does), weights as ``static const float`` arrays, no allocation, nothing
but ``tanhf`` (or ``expm1f`` for ELU) from ``<math.h>`` (libm, part of C99).

RAPTOR (a :class:`~flightstack.policy.raptor_net.RaptorNet`) becomes ``void raptor_policy(const float
obs[22], float h[16], float action[4])``, its GRU's hidden state in a caller-owned array advanced in
place, and ``void raptor_reset(float h[16])`` (the trained initial state); ``expf`` and ``tanhf``.

Hand-written code generation: no maintained library emits a self-contained C file pair from a torch MLP
with our observation normalisation and action scaling (emlearn converts scikit-learn/Keras networks into
code that needs its own eml_net headers; TVM and onnx2c are compilers with runtimes or toolchains of their
own), and the forward pass of an MLP is a few loops.
"""

from __future__ import annotations

import json
import re
import textwrap
from pathlib import Path

import numpy as np
import torch

import flightstack
from flightstack.policy.export_check import is_recurrent
from flightstack.policy.mlp import PolicyNet

Layer = tuple[np.ndarray, np.ndarray, str]     # weight [out, in], bias [out], activation applied after it

# C expression applied in place to ``float v``, per activation name of the card's architecture.
_ACTIVATIONS = {
    "tanh": "tanhf(v)",
    "relu": "v < 0.0f ? 0.0f : v",     # NaN stays NaN, as torch.relu, so the safety monitor still sees it
    "elu": "v > 0.0f ? v : expm1f(v)",   # torch.nn.ELU with alpha = 1
    "none": None,
}
_MODULE_ACTIVATIONS = {torch.nn.Tanh: "tanh", torch.nn.ReLU: "relu", torch.nn.ELU: "elu"}

_DENSE = (
    "\n/* y = W x + b for one layer; wt is W transposed, [n_in][n_out]. Each y[o] still sums\n"
    " * b[o] + W[o][0] x[0] + W[o][1] x[1] + ... in input order, but the inner loop runs over outputs,\n"
    " * contiguous and independent, so a compiler vectorises it without reassociating any sum. */\n"
    "static void dense(const float *restrict wt, const float *restrict b, const float *restrict x,\n"
    "                  float *restrict y, int n_in, int n_out)\n"
    "{\n"
    "    for (int o = 0; o < n_out; ++o) {\n"
    "        y[o] = b[o];\n"
    "    }\n"
    "    for (int i = 0; i < n_in; ++i) {\n"
    "        const float xi = x[i];\n"
    "        const float *row = wt + i * n_out;\n"
    "        for (int o = 0; o < n_out; ++o) {\n"
    "            y[o] += row[o] * xi;\n"
    "        }\n"
    "    }\n"
    "}\n\n")


def c_identifier(name: str) -> str:
    """Lower-case C identifier made from a policy name ('Hover 64x64' -> 'hover_64x64')."""
    ident = re.sub(r"[^0-9a-zA-Z_]+", "_", name).strip("_").lower()
    return ident if ident and not ident[0].isdigit() else f"p_{ident}"


def c_float(value: float) -> str:
    """A float32 as a C float literal that converts back to the same float32 ("%.9g" is enough digits)."""
    v = np.float32(value)
    if not np.isfinite(v):
        raise ValueError(f"non-finite value {v} cannot be exported")
    text = f"{float(v):.9g}"
    if not any(c in text for c in ".e"):
        text += ".0"
    return text + "f"


def _array(name: str, values: np.ndarray, per_line: int = 6) -> str:
    """``static const float name[a][b] = {...};`` with one row of the array per brace group."""
    values = np.asarray(values, dtype=np.float32)
    dims = "".join(f"[{d}]" for d in values.shape)

    def body(v: np.ndarray, indent: str) -> str:
        if v.ndim == 1:
            items = [c_float(x) for x in v]
            lines = [", ".join(items[i:i + per_line]) for i in range(0, len(items), per_line)]
            return "{\n" + ",\n".join(indent + "    " + line for line in lines) + "\n" + indent + "}"
        return "{\n" + ",\n".join(indent + "    " + body(row, indent + "    ") for row in v) + "\n" + indent + "}"

    return f"static const float {name}{dims} = {body(values, '')};\n"


def _comment(text: str) -> str:
    """Lines of a C block comment (``*/`` inside the text cannot end it)."""
    return "\n".join(f" * {line}".rstrip() for line in text.replace("*/", "* /").splitlines())


def _card_comment(card: dict) -> str:
    """The card as JSON, one top-level key per line, wrapped (JSON whitespace, so it still parses)."""
    entries = ["\n".join(textwrap.wrap(f"{json.dumps(key)}: {json.dumps(value, ensure_ascii=True)}", width=110,
                                        subsequent_indent="    ", break_long_words=True, break_on_hyphens=False))
               for key, value in card.items()]
    return _comment("{\n" + ",\n".join(entries) + "\n}")


def mlp_layers(net: torch.nn.Module) -> list[Layer]:
    """The (weight, bias, activation) layers of an ``Mlp`` (flightstack.policy.mlp), read from its modules
    in order, so the C is what the network computes whatever its card says."""
    layers: list[Layer] = []
    for module in net.layers:
        if isinstance(module, torch.nn.Linear):
            layers.append((module.weight.detach().numpy().astype(np.float32),
                           module.bias.detach().numpy().astype(np.float32), "none"))
            continue
        act = _MODULE_ACTIVATIONS.get(type(module))
        if act is None or not layers or layers[-1][2] != "none" or getattr(module, "alpha", 1.0) != 1.0:
            raise ValueError(f"cannot export {module!r} to C: only Linear layers, each followed by at most "
                             f"one of {', '.join(_MODULE_ACTIVATIONS.values())} (ELU with alpha 1)")
        layers[-1] = (*layers[-1][:2], act)
    if not layers:
        raise ValueError("the network has no Linear layer")
    return layers


def _summary(card: dict, n_obs: int, n_act: int, formula: str) -> str:
    """The header comment's description of the policy: card, observation and action names, the formula."""
    text = (f"{card['name']}: flightstack policy for the {card['vehicle']}, span "
            f"{card['span'][0]}..{card['span'][1]}, output {card['output']}, {card['rate_hz']:g} Hz.\n"
            f"Observation ({n_obs}): {', '.join(card['observation']['names'])}\n"
            f"Action ({n_act}): {', '.join(card['action']['names'])}\n{formula}")
    return text.encode("ascii", "backslashreplace").decode("ascii")


def _generated() -> str:
    return f"Generated by `flightstack export --to c` (flightstack {flightstack.__version__}); do not edit."


def _header(card: dict, header_name: str, summary: str, defines: list[tuple[str, str]], declarations: str) -> str:
    """``OUT.h``: the card as a comment, an include guard, ``#define <NAME>_<KEY> value`` per define (plus
    the rate and the name), and ``declarations`` inside ``extern "C"``."""
    macro = c_identifier(card["name"]).upper()
    guard = c_identifier(header_name).upper()
    lines = "".join(f"#define {macro}_{key} {value}\n" for key, value in
                    [*defines, ("RATE_HZ", c_float(card["rate_hz"])),
                     ("NAME", json.dumps(card["name"], ensure_ascii=True))])
    return (f"/* {_generated()}\n{_comment(summary)}\n *\n * The policy card:\n{_card_comment(card)}\n */\n"
            f"#ifndef {guard}\n#define {guard}\n\n{lines}\n"
            f"#ifdef __cplusplus\nextern \"C\" {{\n#endif\n\n{declarations}"
            f"#ifdef __cplusplus\n}}\n#endif\n\n#endif /* {guard} */\n")


def _source_head(summary: str, header_name: str) -> str:
    return f"/* {_generated()}\n{_comment(summary)}\n */\n#include \"{header_name}\"\n\n#include <math.h>\n\n"


def c_sources(card: dict, policy: PolicyNet, header_name: str) -> tuple[str, str]:
    """(header text, source text) of the policy; ``header_name`` is what the source ``#include``s."""
    layers = mlp_layers(policy.net)
    acts = [act for _, _, act in layers]
    n_obs, n_act = card["observation"]["size"], card["action"]["size"]
    sizes = [n_obs] + [w.shape[0] for w, _, _ in layers]
    for i, (w, b, act) in enumerate(layers):
        if act not in _ACTIVATIONS:
            raise ValueError(f"activation {act!r} has no C export (known: {', '.join(_ACTIVATIONS)})")
        if w.shape != (sizes[i + 1], sizes[i]) or b.shape != (sizes[i + 1],):
            raise ValueError(f"layer {i}: weight {w.shape} / bias {b.shape} do not chain from {sizes[i]} inputs")
    if sizes[-1] != n_act:
        raise ValueError(f"the network has {sizes[-1]} outputs, the card's action has {n_act}")

    name = c_identifier(card["name"])
    macro = name.upper()
    summary = _summary(card, n_obs, n_act,
                       f"action = offset + scale * mlp((obs - obs_mean) / obs_std); float32; "
                       f"MLP {'-'.join(map(str, sizes))}, activations {', '.join(acts)}.")
    header = _header(card, header_name, summary, [("OBS_SIZE", str(n_obs)), ("ACTION_SIZE", str(n_act))],
                     f"/* Raw observation in, physical action out (the card's units); reentrant, no state. */\n"
                     f"void {name}_policy(const float obs[{macro}_OBS_SIZE], float action[{macro}_ACTION_SIZE]);\n\n")

    parts = [_source_head(summary, header_name),
             *(_array(name, getattr(policy, buffer).numpy()) for name, buffer in
               (("obs_mean", "obs_mean"), ("obs_std", "obs_std"), ("action_scale", "scale"),
                ("action_offset", "offset")))]
    parts.append("/* Layer weights transposed, w<k>[in][out] = torch's weight[out][in]: see dense(). */\n")
    for i, (w, b, _) in enumerate(layers):
        parts += [_array(f"w{i}", w.T), _array(f"b{i}", b)]
    parts.append(_DENSE)
    body = [f"void {name}_policy(const float obs[{macro}_OBS_SIZE], float action[{macro}_ACTION_SIZE])\n{{\n"]
    body += [f"    float h{i}[{n}];\n" for i, n in enumerate(sizes)]
    body.append(f"    for (int i = 0; i < {n_obs}; ++i) {{\n"
                f"        h0[i] = (obs[i] - obs_mean[i]) / obs_std[i];\n    }}\n")
    for i, act in enumerate(acts):
        body.append(f"    dense(&w{i}[0][0], b{i}, h{i}, h{i + 1}, {sizes[i]}, {sizes[i + 1]});\n")
        if _ACTIVATIONS[act] is not None:
            body.append(f"    for (int i = 0; i < {sizes[i + 1]}; ++i) {{\n"
                        f"        const float v = h{i + 1}[i];\n"
                        f"        h{i + 1}[i] = {_ACTIVATIONS[act]};\n    }}\n")
    body.append(f"    for (int i = 0; i < {n_act}; ++i) {{\n"
                f"        action[i] = action_offset[i] + action_scale[i] * h{len(layers)}[i];\n    }}\n}}\n")
    return header, "".join(parts + body)


def recurrent_c_sources(card: dict, net: torch.nn.Module, header_name: str) -> tuple[str, str]:
    """(header text, source text) of a :class:`~flightstack.policy.raptor_net.RaptorNet` (Dense ReLU →
    GRU cell → Dense, the card's action map around it): ``void <name>_policy(const float obs[N],
    float h[H], float action[M])`` advances the caller-owned hidden state ``h`` in place, and
    ``<name>_reset(h)`` sets it to the trained initial state. The same float32 operations as torch's
    GRUCell (gates r, z, n; ``expf``, ``tanhf``)."""
    n_obs, n_act = card["observation"]["size"], card["action"]["size"]
    n_hid, n_in = net.hidden_size, net.input.out_features
    prev = net.prev_start
    if (net.input.in_features, net.output.out_features, net.gru.input_size, net.output.in_features) != \
            (n_obs, n_act, n_in, n_hid) or n_obs - prev != n_act:
        raise ValueError(f"the recurrent network's sizes do not match the card ({n_obs} → {n_act})")
    name = c_identifier(card["name"])
    macro = name.upper()
    summary = _summary(card, n_obs, n_act,
                       f"u_prev = (obs[{prev}:] - offset) / scale; a = relu(W_in x + b_in); h = GRUCell(a, h);\n"
                       f"action = offset + scale * clip(W_out h + b_out, -1, 1); float32; "
                       f"{n_obs}-{n_in} relu, GRU {n_hid}, {n_act}.")
    header = _header(
        card, header_name, summary,
        [("OBS_SIZE", str(n_obs)), ("ACTION_SIZE", str(n_act)), ("HIDDEN_SIZE", str(n_hid))],
        f"/* The hidden state to start a flight from (and to reset to, e.g. on arming). */\n"
        f"void {name}_reset(float h[{macro}_HIDDEN_SIZE]);\n\n"
        f"/* Raw observation in, physical action out (the card's units); h, owned by the caller, is the\n"
        f" * recurrent state: read and advanced one step in place. Reentrant for distinct h. */\n"
        f"void {name}_policy(const float obs[{macro}_OBS_SIZE], float h[{macro}_HIDDEN_SIZE],\n"
        f"{' ' * (len(name) + 13)}float action[{macro}_ACTION_SIZE]);\n\n")

    def param(t: torch.Tensor) -> np.ndarray:
        return t.detach().numpy().astype(np.float32)

    parts = [_source_head(summary, header_name),
             _array("action_scale", param(net.scale)), _array("action_offset", param(net.offset)),
             _array("h_init", param(net.h0)),
             "/* Layer weights transposed, w[in][out] = torch's weight[out][in]: see dense(). */\n",
             _array("w_in", param(net.input.weight).T), _array("b_in", param(net.input.bias)),
             _array("w_ih", param(net.gru.weight_ih).T), _array("b_ih", param(net.gru.bias_ih)),
             _array("w_hh", param(net.gru.weight_hh).T), _array("b_hh", param(net.gru.bias_hh)),
             _array("w_out", param(net.output.weight).T), _array("b_out", param(net.output.bias)),
             _DENSE,
             f"void {name}_reset(float h[{macro}_HIDDEN_SIZE])\n{{\n"
             f"    for (int i = 0; i < {n_hid}; ++i) {{\n        h[i] = h_init[i];\n    }}\n}}\n\n",
             f"void {name}_policy(const float obs[{macro}_OBS_SIZE], float h[{macro}_HIDDEN_SIZE],\n"
             f"{' ' * (len(name) + 13)}float action[{macro}_ACTION_SIZE])\n{{\n"
             f"    float x[{n_obs}], a[{n_in}], gi[{3 * n_hid}], gh[{3 * n_hid}], u[{n_act}];\n"
             f"    for (int i = 0; i < {prev}; ++i) {{\n        x[i] = obs[i];\n    }}\n"
             f"    for (int i = 0; i < {n_act}; ++i) {{\n"
             f"        x[{prev} + i] = (obs[{prev} + i] - action_offset[i]) / action_scale[i];\n    }}\n"
             f"    dense(&w_in[0][0], b_in, x, a, {n_obs}, {n_in});\n"
             f"    for (int i = 0; i < {n_in}; ++i) {{\n"
             f"        a[i] = a[i] < 0.0f ? 0.0f : a[i];   /* NaN stays NaN */\n    }}\n"
             f"    dense(&w_ih[0][0], b_ih, a, gi, {n_in}, {3 * n_hid});\n"
             f"    dense(&w_hh[0][0], b_hh, h, gh, {n_hid}, {3 * n_hid});\n"
             f"    for (int i = 0; i < {n_hid}; ++i) {{   /* gates r, z, n as torch.nn.GRUCell */\n"
             f"        const float r = 1.0f / (1.0f + expf(-(gi[i] + gh[i])));\n"
             f"        const float z = 1.0f / (1.0f + expf(-(gi[{n_hid} + i] + gh[{n_hid} + i])));\n"
             f"        const float n = tanhf(gi[{2 * n_hid} + i] + r * gh[{2 * n_hid} + i]);\n"
             f"        h[i] = (1.0f - z) * n + z * h[i];\n    }}\n"
             f"    dense(&w_out[0][0], b_out, h, u, {n_hid}, {n_act});\n"
             f"    for (int i = 0; i < {n_act}; ++i) {{   /* clipped to [-1, 1]; NaN stays NaN */\n"
             f"        const float v = u[i] > 1.0f ? 1.0f : (u[i] < -1.0f ? -1.0f : u[i]);\n"
             f"        action[i] = action_offset[i] + action_scale[i] * v;\n    }}\n}}\n"]
    return header, "".join(parts)


def export_c(card: dict, policy: PolicyNet | torch.nn.Module, out: str | Path) -> list[Path]:
    """Write ``OUT.h`` and ``OUT.c`` (a trailing ``.c``/``.h`` on ``out`` is dropped); returns both paths.
    A recurrent policy (:class:`~flightstack.policy.raptor_net.RaptorNet`) goes through
    :func:`recurrent_c_sources`."""
    stem = Path(out)
    if stem.suffix in (".c", ".h"):
        stem = stem.with_suffix("")
    header_path, source_path = stem.with_name(stem.name + ".h"), stem.with_name(stem.name + ".c")
    make = recurrent_c_sources if is_recurrent(policy) else c_sources
    header, source = make(card, policy, header_path.name)
    header_path.write_text(header, encoding="ascii")
    source_path.write_text(source, encoding="ascii")
    return [header_path, source_path]
