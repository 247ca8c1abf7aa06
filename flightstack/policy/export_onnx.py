"""Export a policy as ONNX, checked by onnx.checker and run by onnxruntime before it is handed over.

Graph: input ``obs`` float32 ``[batch, obs_size]`` (raw observation) → output ``action`` float32
``[batch, action_size]`` (physical action); the card's JSON is the model's ``metadata_props["card.json"]``.
Made by torch's maintained exporter (``torch.onnx.export(dynamo=True)``, which needs onnxscript); needs the
``export`` extra: ``pip install -e ".[export]"``.
"""

from __future__ import annotations

import json
import logging
import warnings
from pathlib import Path

import torch

from flightstack.policy.export_check import check_agrees
from flightstack.policy.mlp import PolicyNet

CARD_KEY = "card.json"
INPUT, OUTPUT = "obs", "action"


def export_onnx(card: dict, policy: PolicyNet, out: str | Path) -> tuple[list[Path], float]:
    """Write the ONNX file; returns ([path], largest deviation of onnxruntime's actions from torch)."""
    import onnx
    import onnxruntime

    out = Path(out)
    policy = policy.eval()
    example = torch.zeros(2, card["observation"]["size"])
    exporter_log = logging.getLogger("torch.onnx")
    level = exporter_log.level
    exporter_log.setLevel(logging.ERROR)          # "torchvision is not installed" and other chatter
    try:
        with warnings.catch_warnings(), torch.no_grad():
            warnings.simplefilter("ignore", FutureWarning)
            program = torch.onnx.export(policy, (example,), dynamo=True, verbose=False, input_names=[INPUT],
                                        output_names=[OUTPUT],
                                        dynamic_shapes=({0: torch.export.Dim("batch")},))
    finally:
        exporter_log.setLevel(level)
    model = program.model_proto
    entry = model.metadata_props.add()
    entry.key, entry.value = CARD_KEY, json.dumps(card)
    onnx.checker.check_model(model, full_check=True)
    onnx.save(model, str(out))

    session = onnxruntime.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    return [out], check_agrees("onnxruntime", policy, lambda obs: session.run([OUTPUT], {INPUT: obs})[0], card)
