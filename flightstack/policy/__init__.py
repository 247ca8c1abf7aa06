"""Neural-network policies in the control cascade: file format, networks, observations, runtime.

``load_policy(path, vehicle=..., span=...)`` → :class:`Policy`; :class:`PolicyFileError` for a bad file.
These names are resolved on first use (PEP 562) so that importing the package (the parameter table does,
for :mod:`flightstack.policy.nn_params`) does not import torch: a stack flying PID never loads it.
"""

from __future__ import annotations

import importlib

_EXPORTS = {"Policy": "flightstack.policy.policy", "FORMAT": "flightstack.policy.policy_file",
            "PolicyFileError": "flightstack.policy.policy_file", "load_policy": "flightstack.policy.policy_file",
            "make_card": "flightstack.policy.policy_file", "save_policy": "flightstack.policy.policy_file"}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name not in _EXPORTS:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(importlib.import_module(_EXPORTS[name]), name)
