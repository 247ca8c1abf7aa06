"""The RAPTOR foundation policy (PyPI ``foundation-policy``; Eschmann et al. 2025, the policy PX4's mc_raptor
flies) as a :class:`~flightstack.policy.policy.Policy`: ``--policy raptor``.

RAPTOR is one small recurrent network (Dense 16 ReLU → GRU 16 → Dense 4) trained in simulation across a
wide range of quadrotors to hover at the origin. It flies the whole cascade, ``position..mixer``, at
100 Hz (its training step is 10 ms), from the observation :func:`~flightstack.policy.observations.
raptor_features` builds (``raptor_v1``: the vehicle relative to the position setpoint, in its FLU axes,
the Hummingbird's plus frame presented as an X frame by a body yawed −45°), followed by the previous
action. Its action is four motor commands in [−1, 1] in RAPTOR's motor order front-right, back-right,
back-left, front-left, which the presented body makes rotors 0, 1, 2, 3. The training simulator (l2f)
maps a command ``u`` linearly to rotor speed over the motor's range and takes thrust as a quadratic of
speed, so ``u`` is a rotor-speed command and becomes flightstack's motor command (the rotor-speed
fraction 0 … 1, thrust ∝ speed²) as ``0.5 + 0.5 u``, clipped to the range as l2f clips ``u`` to [−1, 1]
(the card's action ``offset`` and ``scale``). The previous action goes the other way, ``2 m − 1``.

The GRU's hidden state is reset when the policy starts watching a flight (load, arming); in shadow it is
fed every observation with the PID's motor commands as previous action, so it has adapted to this
vehicle by the time ``NN_ENABLE`` engages it. ``act`` runs the network's float32 numpy twin
(:class:`~flightstack.policy.raptor_net.NumpyRaptorNet`, ~11 µs a call against 17–26 µs for the package's
own ``evaluate_step`` with the conversions around it) on the checkpoint's weights; the package's
model, which checks the checkpoint against its own recorded example as it loads, stays the reference
(``act_reference``) and :class:`~flightstack.policy.raptor_net.RaptorNet` is the torch twin the
exporters take. The package is an optional dependency (``pip install -e '.[raptor]'``), imported only by
:func:`load_raptor`.
"""

from __future__ import annotations

import importlib.metadata
import importlib.resources
from pathlib import Path
from typing import Any

import numpy as np
import torch

from flightstack.policy.observations import BUILDERS
from flightstack.policy.policy import Policy
from flightstack.policy.policy_file import make_card
from flightstack.policy.raptor_net import PREV, NumpyRaptorNet, RaptorNet, raptor_weights
from flightstack.policy.span import Span

NAME = "raptor"
PACKAGE = "foundation-policy"
INSTALL_HINT = "pip install -e '.[raptor]'"
RATE_HZ = 100.0
BUILDER = "raptor_v1"


class RaptorUnavailable(ValueError):
    """The ``foundation-policy`` package (or its h5py) is not installed."""


def raptor_card(provenance: dict[str, Any]) -> dict:
    """The card of the RAPTOR policy: span, observation, the action map ``0.5 + 0.5 u``, rate."""
    card = make_card(NAME, "position..mixer", "motors", rate_hz=RATE_HZ, builder=BUILDER,
                     scale=[0.5] * 4, offset=[0.5] * 4, provenance=provenance)
    card["architecture"] = {"type": "foundation_policy", "layers": ["dense 16 relu", "gru 16", "dense 4"]}
    return card


class RaptorPolicy(Policy):
    """RAPTOR behind the runtime's :class:`Policy` interface: ``reset`` clears the GRU, ``act`` maps one
    ``raptor_v1`` observation to four motor commands (rotor-speed fractions of rotors 0 … 3).

    ``model`` is the package's loaded network (the reference, run by ``act_reference``), ``numpy_raptor``
    the twin ``act`` runs, ``torch_net`` the torch twin (hidden state explicit) ``act_torch`` runs; each
    keeps its own hidden state, so the three may be compared step by step after one ``reset``."""

    def __init__(self, model: Any, card: dict, path: Path | None = None):
        # the card's fields, as Policy.__init__ reads them; no PolicyNet (``net`` stays None)
        self.card = card
        self.net = None
        self.model = model
        self.path = path
        self.name = card["name"]
        self.vehicle = card["vehicle"]
        self.span = Span(card["span"][0], card["span"][1], card["output"])
        self.builder = BUILDERS[card["observation"]["builder"]]
        self.rate_hz = float(card["rate_hz"])
        self.obs_size = int(card["observation"]["size"])
        self.action_size = int(card["action"]["size"])
        self._offset = np.array(card["action"]["offset"])
        self._scale = np.array(card["action"]["scale"])
        weights = raptor_weights(model)
        self.numpy_raptor = NumpyRaptorNet(weights, self._scale, self._offset)
        self.torch_net = RaptorNet(weights, self._scale, self._offset).eval()
        self._torch_h = self.torch_net.h0[None].clone()

    @property
    def export_net(self) -> RaptorNet:
        """The torch twin, hidden state explicit: ``(obs, h) → (action, h')``."""
        return self.torch_net

    def reset(self) -> None:
        self.numpy_raptor.reset()
        self.model.reset()
        self._torch_h = self.torch_net.h0[None].clone()

    def act(self, obs: np.ndarray) -> np.ndarray:
        return self.numpy_raptor(obs)

    def act_torch(self, obs: np.ndarray) -> np.ndarray:
        """:meth:`act` computed by the torch twin (its own hidden state, carried from call to call)."""
        with torch.inference_mode():
            action, self._torch_h = self.torch_net(torch.from_numpy(np.asarray(obs, dtype=np.float32))[None],
                                                   self._torch_h)
        return action[0].numpy().astype(np.float64)

    def act_reference(self, obs: np.ndarray) -> np.ndarray:
        """:meth:`act` computed by the package's own ``evaluate_step`` (its hidden state, not the twin's)."""
        x = np.array(obs, dtype=np.float32)
        x[PREV] = (x[PREV] - self._offset) / self._scale          # previous motor commands → RAPTOR's u
        u = self.model.evaluate_step(x[None])[0].astype(np.float64)
        return self._offset + self._scale * np.clip(u, -1.0, 1.0)


def load_raptor() -> RaptorPolicy:
    """The RAPTOR policy from the installed ``foundation-policy`` package; :class:`RaptorUnavailable`
    (a ValueError: the SITL exits 2) with the install command when it is missing."""
    try:
        import foundation_policy
    except ImportError as exc:
        raise RaptorUnavailable(f"--policy raptor needs the {PACKAGE} package ({exc}): {INSTALL_HINT}") from None
    model = foundation_policy.Raptor()         # loads the checkpoint and checks it on its own example
    checkpoint = Path(str(importlib.resources.files("foundation_policy").joinpath("blob", "checkpoint.h5")))
    provenance = {"package": PACKAGE, "version": importlib.metadata.version(PACKAGE),
                  "checkpoint": str(model.checkpoint_name), "trained_observation": model.meta["environment"],
                  "source": "https://github.com/rl-tools/raptor", "motor_map": "rotor speed fraction = 0.5 + 0.5 u",
                  "presented_body": "FRD yawed -45 deg (plus frame as X frame)"}
    return RaptorPolicy(model, raptor_card(provenance), checkpoint if checkpoint.is_file() else None)
