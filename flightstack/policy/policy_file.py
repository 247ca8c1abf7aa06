"""The policy file: one ``.pt`` holding a JSON-able card and the network's float32 state dict.

Written by ``torch.save`` and read by ``torch.load(weights_only=True)`` (tensors, dicts, lists, strings
and numbers only: loading a file never runs code from it)::

    {"format": "flightstack-policy/1",
     "card": {"name", "vehicle": "quad" | "plane", "span": [first, last], "output",
              (a plane: span ["attitude", "surfaces"], output "surfaces")
              "observation": {"builder", "size", "names"}, "obs_mean", "obs_std",
              "action": {"size", "names", "scale", "offset"}, "rate_hz",
              "architecture": {"type": "mlp", "hidden", "activation", "output_activation"},
              "provenance": {...}},
     "state_dict": {"layers.0.weight": tensor, ...}}

The action is ``offset + scale * network((obs - obs_mean) / obs_std)`` (:class:`~flightstack.policy.mlp.
PolicyNet`). Spans and output levels are in :mod:`flightstack.policy.span`, observation layouts in
:mod:`flightstack.policy.observations`. :func:`load_policy` checks everything a wrong or damaged file
could get wrong and raises :class:`PolicyFileError` with one line saying what.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from numbers import Real
from pathlib import Path

import torch
from torch import nn

from flightstack.policy.mlp import Mlp, PolicyNet, mlp_from_architecture
from flightstack.policy.observations import BUILDERS, DEFAULT_BUILDER, PLANE_BUILDER
from flightstack.policy.policy import Policy
from flightstack.policy.span import Span, parse_span_name

FORMAT = "flightstack-policy/1"
VEHICLES = ("quad", "plane")
MAX_RATE_HZ = 1000.0


class PolicyFileError(ValueError):
    """A policy file that is missing, unreadable, malformed, or made for another vehicle or span."""


def _fail(path: object, why: str) -> PolicyFileError:
    return PolicyFileError(f"policy {path}: {why}")


def _numbers(card: dict, key: str, size: int, where: str) -> list[float]:
    values = card.get(key)
    if (not isinstance(values, (list, tuple)) or len(values) != size
            or not all(isinstance(v, Real) and math.isfinite(v) for v in values)):
        raise ValueError(f"{where}{key} must be a list of {size} finite numbers")
    return [float(v) for v in values]


def check_card(card: object) -> Span:
    """Validate a card (raises ``ValueError`` naming the first problem); returns its span."""
    if not isinstance(card, dict):
        raise ValueError("card is not a dict")
    for key, kind in (("name", str), ("vehicle", str), ("span", (list, tuple)), ("output", str),
                      ("observation", dict), ("action", dict), ("architecture", dict), ("provenance", dict)):
        if not isinstance(card.get(key), kind):
            raise ValueError(f"card lacks {key!r} (or it has the wrong type)")
    if card["vehicle"] not in VEHICLES:
        raise ValueError(f"card vehicle {card['vehicle']!r} is not one of {VEHICLES}")
    if len(card["span"]) != 2 or not all(isinstance(s, str) for s in card["span"]):
        raise ValueError("card span must be [first_slot, last]")
    span = Span(card["span"][0], card["span"][1], card["output"])
    rate = card.get("rate_hz")
    if not isinstance(rate, Real) or not 0 < rate <= MAX_RATE_HZ:
        raise ValueError(f"card rate_hz must be a number in (0, {MAX_RATE_HZ:g}]")
    action = card["action"]
    if action.get("size") != len(span.action_names) or list(action.get("names", [])) != list(span.action_names):
        raise ValueError(f"action for output {span.output!r} must be size {len(span.action_names)} "
                         f"with names {list(span.action_names)}")
    _numbers(action, "scale", len(span.action_names), "action ")
    _numbers(action, "offset", len(span.action_names), "action ")
    obs = card["observation"]
    builder = BUILDERS.get(obs.get("builder"))
    if builder is None:
        raise ValueError(f"unknown observation builder {obs.get('builder')!r}; known: {sorted(BUILDERS)}")
    if builder.first_slot != span.first:
        raise ValueError(f"observation builder {builder.name!r} reads the {builder.first_slot} setpoint, "
                         f"but the span starts at {span.first}")
    size = builder.size(len(span.action_names))
    if obs.get("size") != size:
        raise ValueError(f"observation size {obs.get('size')!r} does not match builder {builder.name!r} "
                         f"({size} values)")
    if list(obs.get("names", [])) != builder.names(span.action_names):
        raise ValueError(f"observation names do not match builder {builder.name!r}: expected "
                         f"{builder.names(span.action_names)}")
    _numbers(card, "obs_mean", size, "")
    if min(_numbers(card, "obs_std", size, "")) <= 0:
        raise ValueError("obs_std must be positive")
    return span


def vehicle_mismatch(card: dict, span: Span) -> str | None:
    """Why the card's span or observation is not its vehicle's (None: they fit)."""
    vehicle = card["vehicle"]
    if not span.fits_vehicle(vehicle):
        return f"a {vehicle} does not fly span {span}"
    builder = BUILDERS[card["observation"]["builder"]]
    if builder.vehicle != vehicle:
        return f"observation builder {builder.name!r} is for a {builder.vehicle}, not a {vehicle}"
    return None


def make_card(name: str, span: str, output: str, *, vehicle: str = "quad", rate_hz: float = 100.0,
              builder: str | None = None, obs_mean: Sequence[float] | None = None,
              obs_std: Sequence[float] | None = None, scale: Sequence[float] | None = None,
              offset: Sequence[float] | None = None, hidden: Sequence[int] = (64, 64),
              activation: str = "tanh", output_activation: str = "tanh",
              provenance: dict | None = None) -> dict:
    """A complete, checked card; ``span`` as ``"attitude..rate"``. Unset normalisation is the identity
    (mean 0, std 1), unset scaling is scale 1, offset 0, and the builder is the span's default."""
    first, last = parse_span_name(span)
    spn = Span(first, last, output)
    b = BUILDERS[builder or (PLANE_BUILDER if last == "surfaces" else DEFAULT_BUILDER[first])]
    n_obs, n_act = b.size(len(spn.action_names)), len(spn.action_names)
    card = {
        "name": name, "vehicle": vehicle, "span": [first, last], "output": output,
        "observation": {"builder": b.name, "size": n_obs, "names": b.names(spn.action_names)},
        "obs_mean": [float(v) for v in (obs_mean if obs_mean is not None else [0.0] * n_obs)],
        "obs_std": [float(v) for v in (obs_std if obs_std is not None else [1.0] * n_obs)],
        "action": {"size": n_act, "names": list(spn.action_names),
                   "scale": [float(v) for v in (scale if scale is not None else [1.0] * n_act)],
                   "offset": [float(v) for v in (offset if offset is not None else [0.0] * n_act)]},
        "rate_hz": float(rate_hz),
        "architecture": {"type": "mlp", "hidden": [int(h) for h in hidden], "activation": activation,
                         "output_activation": output_activation},
        "provenance": dict(provenance or {}),
    }
    check_card(card)
    return card


def load_policy(path: str | os.PathLike, vehicle: str | None = None,
                span: str | Sequence[str] | None = None) -> Policy:
    """Load and check a policy file. ``vehicle`` (``"quad"``) and ``span`` (``"attitude..rate"`` or
    ``("attitude", "rate")``), when given, must match the card."""
    path = Path(path)
    if not path.is_file():
        raise _fail(path, "no such file" if not path.exists() else "not a file")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # torch raises RuntimeError, pickle/zip errors, EOFError... for a damaged file
        first_line = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise _fail(path, f"unreadable, truncated or corrupt ({first_line[:160]})") from None
    if not isinstance(obj, dict) or "format" not in obj:
        raise _fail(path, f"not a flightstack policy file (no 'format' tag; expected {FORMAT!r})")
    if obj["format"] != FORMAT:
        raise _fail(path, f"format {obj['format']!r} is not {FORMAT!r}")
    card = obj.get("card")
    try:
        card_span = check_card(card)
    except ValueError as exc:
        raise _fail(path, f"bad card: {exc}") from None
    if vehicle is not None and card["vehicle"] != vehicle:
        raise _fail(path, f"made for vehicle {card['vehicle']!r}, this vehicle is {vehicle!r}")
    why = vehicle_mismatch(card, card_span)
    if why:
        raise _fail(path, why)
    if span is not None:
        first, last = parse_span_name(span) if isinstance(span, str) else tuple(span)
        if not card_span.same_slots(first, last):
            raise _fail(path, f"span is {card_span}, expected {first}..{last}")
    state = obj.get("state_dict")
    if not isinstance(state, dict) or not all(isinstance(k, str) and isinstance(v, torch.Tensor)
                                              for k, v in state.items()):
        raise _fail(path, "state_dict missing or not a dict of tensors")
    try:
        net = mlp_from_architecture(card["architecture"], card["observation"]["size"], card["action"]["size"])
        net.load_state_dict({k: v.to(torch.float32) for k, v in state.items()}, strict=True)
    except (ValueError, RuntimeError) as exc:
        why = " ".join(str(exc).split())
        raise _fail(path, f"network does not match its card: {why[:300]}") from None
    if not all(torch.isfinite(p).all() for p in net.parameters()):
        raise _fail(path, "network weights are not all finite")
    return Policy(card, policy_net(card, net), path)


def policy_net(card: dict, net: nn.Module) -> PolicyNet:
    """The card's normalisation and scaling around a network."""
    action = card["action"]
    return PolicyNet(net, card["obs_mean"], card["obs_std"], action["scale"], action["offset"])


def save_policy(path: str | os.PathLike, card: dict, module: nn.Module) -> None:
    """Write a policy file; ``module`` is the bare :class:`Mlp` or a :class:`PolicyNet` around one."""
    try:
        check_card(card)
    except ValueError as exc:
        raise PolicyFileError(f"cannot save policy {path}: bad card: {exc}") from None
    net = module.net if isinstance(module, PolicyNet) else module
    if not isinstance(net, Mlp):
        raise PolicyFileError(f"cannot save policy {path}: the network is a {type(net).__name__}, not an Mlp")
    state = {k: v.detach().to(torch.float32).contiguous().clone() for k, v in net.state_dict().items()}
    torch.save({"format": FORMAT, "card": card, "state_dict": state}, Path(path))
