"""Export an MLP policy as a dependency-free C99 source + header pair that a flight controller compiles.

    written = export_c(card, policy, "out/hover")     # out/hover.h + out/hover.c

``policy`` is the ``PolicyNet`` (flightstack.policy.mlp) of a loaded policy file; the C is generated from
its modules and buffers, so it computes what the network computes.

The generated ``void <name>_policy(const float obs[N], float action[M])`` takes the RAW observation and
writes the PHYSICAL action: ``action = offset + scale * mlp((obs - obs_mean) / obs_std)``, in float32
throughout (what a Cortex-M FPU does), weights as ``static const float`` arrays, no allocation, nothing
but ``tanhf`` (or ``expm1f`` for ELU) from ``<math.h>`` (libm, part of C99).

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
    guard = f"{c_identifier(header_name)}".upper()
    summary = (f"{card['name']}: flightstack policy for the {card['vehicle']}, span "
               f"{card['span'][0]}..{card['span'][1]}, output {card['output']}, {card['rate_hz']:g} Hz.\n"
               f"Observation ({n_obs}): {', '.join(card['observation']['names'])}\n"
               f"Action ({n_act}): {', '.join(card['action']['names'])}\n"
               f"action = offset + scale * mlp((obs - obs_mean) / obs_std); float32; "
               f"MLP {'-'.join(map(str, sizes))}, activations {', '.join(acts)}.")
    summary = summary.encode("ascii", "backslashreplace").decode("ascii")
    generated = f"Generated by `flightstack export --to c` (flightstack {flightstack.__version__}); do not edit."

    header = (
        f"/* {generated}\n{_comment(summary)}\n *\n * The policy card:\n{_card_comment(card)}\n */\n"
        f"#ifndef {guard}\n#define {guard}\n\n"
        f"#define {macro}_OBS_SIZE {n_obs}\n"
        f"#define {macro}_ACTION_SIZE {n_act}\n"
        f"#define {macro}_RATE_HZ {c_float(card['rate_hz'])}\n"
        f"#define {macro}_NAME {json.dumps(card['name'], ensure_ascii=True)}\n\n"
        f"#ifdef __cplusplus\nextern \"C\" {{\n#endif\n\n"
        f"/* Raw observation in, physical action out (the card's units); reentrant, no state. */\n"
        f"void {name}_policy(const float obs[{macro}_OBS_SIZE], float action[{macro}_ACTION_SIZE]);\n\n"
        f"#ifdef __cplusplus\n}}\n#endif\n\n#endif /* {guard} */\n"
    )

    parts = [f"/* {generated}\n{_comment(summary)}\n */\n",
             f'#include "{header_name}"\n\n#include <math.h>\n\n',
             *(_array(name, getattr(policy, buffer).numpy()) for name, buffer in
               (("obs_mean", "obs_mean"), ("obs_std", "obs_std"), ("action_scale", "scale"),
                ("action_offset", "offset")))]
    parts.append("/* Layer weights transposed, w<k>[in][out] = torch's weight[out][in]: see dense(). */\n")
    for i, (w, b, _) in enumerate(layers):
        parts += [_array(f"w{i}", w.T), _array(f"b{i}", b)]
    parts.append(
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


def export_c(card: dict, policy: PolicyNet, out: str | Path) -> list[Path]:
    """Write ``OUT.h`` and ``OUT.c`` (a trailing ``.c``/``.h`` on ``out`` is dropped); returns both paths."""
    stem = Path(out)
    if stem.suffix in (".c", ".h"):
        stem = stem.with_suffix("")
    header_path, source_path = stem.with_name(stem.name + ".h"), stem.with_name(stem.name + ".c")
    header, source = c_sources(card, policy, header_path.name)
    header_path.write_text(header, encoding="ascii")
    source_path.write_text(source, encoding="ascii")
    return [header_path, source_path]
