"""Neural-network policies in the control cascade: file format, networks, observations, runtime.

``load_policy(path, vehicle=..., span=...)`` → :class:`Policy`; :class:`PolicyFileError` for a bad file.
"""

from flightstack.policy.policy import Policy
from flightstack.policy.policy_file import FORMAT, PolicyFileError, load_policy, make_card, save_policy

__all__ = ["FORMAT", "Policy", "PolicyFileError", "load_policy", "make_card", "save_policy"]
