"""Export a policy as ONNX, checked by onnx.checker and run by onnxruntime before it is handed over.

Graph: input ``obs`` float32 ``[batch, obs_size]`` (raw observation) → output ``action`` float32
``[batch, action_size]`` (physical action); the card's JSON is the model's ``metadata_props["card.json"]``.
A recurrent policy (:class:`~flightstack.policy.raptor_net.RaptorNet`) has its hidden state as a second
input ``h`` ``[batch, H]`` and a second output ``h_next``; the caller keeps it between calls, starting from
the initial state in ``metadata_props["h0.json"]``.
Made by torch's maintained exporter (``torch.onnx.export(dynamo=True)``, which needs onnxscript); needs the
``export`` extra: ``pip install -e ".[export]"``.
"""

from __future__ import annotations

import json
import logging
import warnings
from pathlib import Path

import torch

from flightstack.policy.export_check import check_agrees, check_recurrent_agrees, is_recurrent
from flightstack.policy.mlp import PolicyNet

CARD_KEY = "card.json"
INPUT, OUTPUT = "obs", "action"
HIDDEN_INPUT, HIDDEN_OUTPUT, H0_KEY = "h", "h_next", "h0.json"      # a recurrent policy's state


def export_onnx(card: dict, policy: PolicyNet | torch.nn.Module, out: str | Path) -> tuple[list[Path], float]:
    """Write the ONNX file; returns ([path], largest deviation of onnxruntime's actions from torch)."""
    import onnx
    import onnxruntime

    out = Path(out)
    policy = policy.eval()
    recurrent = is_recurrent(policy)
    batch = torch.export.Dim("batch")
    example: tuple[torch.Tensor, ...] = (torch.zeros(2, card["observation"]["size"]),)
    inputs, outputs, shapes = [INPUT], [OUTPUT], ({0: batch},)
    if recurrent:
        example += (policy.h0.expand(2, -1).contiguous(),)
        inputs, outputs, shapes = [INPUT, HIDDEN_INPUT], [OUTPUT, HIDDEN_OUTPUT], ({0: batch}, {0: batch})
    exporter_log = logging.getLogger("torch.onnx")
    level = exporter_log.level
    exporter_log.setLevel(logging.ERROR)          # "torchvision is not installed" and other chatter
    try:
        with warnings.catch_warnings(), torch.no_grad():
            warnings.simplefilter("ignore", FutureWarning)
            # a recurrent policy's obs and h share one batch axis, which the exporter points out
            warnings.filterwarnings("ignore", message=".*shares the same shape constraints", category=UserWarning)
            program = torch.onnx.export(policy, example, dynamo=True, verbose=False, input_names=inputs,
                                        output_names=outputs, dynamic_shapes=shapes)
    finally:
        exporter_log.setLevel(level)
    model = program.model_proto
    entry = model.metadata_props.add()
    entry.key, entry.value = CARD_KEY, json.dumps(card)
    if recurrent:
        entry = model.metadata_props.add()
        entry.key, entry.value = H0_KEY, json.dumps(policy.h0.tolist())
    onnx.checker.check_model(model, full_check=True)
    onnx.save(model, str(out))

    session = onnxruntime.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    if recurrent:
        def step(obs, h):
            return session.run([OUTPUT, HIDDEN_OUTPUT], {INPUT: obs, HIDDEN_INPUT: h})
        return [out], check_recurrent_agrees("onnxruntime", policy, step, card)
    return [out], check_agrees("onnxruntime", policy, lambda obs: session.run([OUTPUT], {INPUT: obs})[0], card)
