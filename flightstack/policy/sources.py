"""What ``--policy`` and ``flightstack export`` take: a policy file, or ``raptor``, the RAPTOR foundation policy.

Nothing is imported until a policy is loaded, so the SITL front end can name a source without loading torch.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from flightstack.policy.policy import Policy

RAPTOR = "raptor"


def load_policy_source(source: str | os.PathLike, vehicle: str | None = None,
                       span: str | Sequence[str] | None = None) -> Policy:
    """``raptor``: the RAPTOR foundation policy (``RaptorUnavailable``, a ValueError, without its package);
    anything else: a policy file, checked against ``vehicle`` and ``span`` (``PolicyFileError``)."""
    if str(source) == RAPTOR:
        from flightstack.policy.raptor import load_raptor
        return load_raptor()
    from flightstack.policy.policy_file import load_policy
    return load_policy(source, vehicle=vehicle, span=span)
