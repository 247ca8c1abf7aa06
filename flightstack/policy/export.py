"""``flightstack export POLICY --to torchscript|onnx|c OUT``: a policy file, made ready for hardware.

Every target computes the whole policy, raw observation → physical action (the card's normalisation and
action scaling inside), and carries the card. TorchScript and ONNX are reloaded and compared with torch on
random observations during the export (:mod:`flightstack.policy.export_check`); the C needs a compiler
for that, which the tests bring. POLICY ``raptor`` exports the RAPTOR foundation policy (a GRU: its
hidden state is an input and an output of the exported module).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from flightstack.policy.sources import load_policy_source

TARGETS = ("torchscript", "onnx", "c")


@dataclass(frozen=True)
class Exported:
    paths: list[Path]
    max_error: float | None        # largest |exported − torch| on the check's observations; None: unchecked


def export_policy(policy_path: str | Path, target: str, out: str | Path) -> Exported:
    """Load ``policy_path`` (raises ``PolicyFileError`` for a bad file; ``"raptor"``: RAPTOR) and write it
    as ``target`` to ``out`` (a file; for C the stem of OUT.h + OUT.c). Raises ``ExportMismatch`` when the
    artifact disagrees."""
    if target not in TARGETS:
        raise ValueError(f"unknown export target {target!r}; known: {', '.join(TARGETS)}")
    policy = load_policy_source(policy_path)
    card, net = policy.card, policy.export_net
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    if target == "torchscript":
        from flightstack.policy.export_torchscript import export_torchscript
        return Exported(*export_torchscript(card, net, out))
    if target == "onnx":
        from flightstack.policy.export_onnx import export_onnx
        return Exported(*export_onnx(card, net, out))
    from flightstack.policy.export_c import export_c
    return Exported(export_c(card, net, out), None)
