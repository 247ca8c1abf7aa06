"""Connecting this process to a Ray cluster (``ray``, the optional ``distributed`` extra) without telling
anyone: usage statistics off, no dashboard, and on a loopback cluster this node's address is loopback too.

Ray makes ``--node-ip-address 127.0.0.1`` the machine's outward address unless it is told this is a
cluster of one machine (``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``, the mode it runs in on macOS); a cluster
that listens on loopback alone is started so::

    RAY_USAGE_STATS_ENABLED=0 RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0 ray start --head --node-ip-address 127.0.0.1 \
        --port PORT --ray-client-server-port PORT2 --include-dashboard=false --disable-usage-stats

and reached as ``--ray 127.0.0.1:PORT`` (Ray 2.61 also wants an authentication token: ``RAY_AUTH_TOKEN_PATH``
naming a file that holds one, for ``ray start`` and for this process alike).
"""

from __future__ import annotations

import ipaddress
import os
import sys
import tempfile
from pathlib import Path

INSTALL_HINT = "pip install 'flightstack[distributed]'"


class RayUnavailable(RuntimeError):
    """Ray is not installed, or the cluster cannot be reached."""


def no_usage_stats() -> None:
    """Ray reads this before it sends anything: set it in this process's environment (and so in the
    environment of ``ray start`` run from it) before ``import ray``."""
    os.environ["RAY_USAGE_STATS_ENABLED"] = "0"


def loopback_only() -> None:
    """This machine is the whole cluster: Ray keeps 127.0.0.1 as the node's address (set before ``import ray``)."""
    os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"


def bootstrap_address(address: str) -> str:
    """``auto`` as Ray reads it, without importing Ray: ``RAY_ADDRESS``, else the cluster last started on
    this machine with ``ray start`` (its record in Ray's temporary folder); any other address as given."""
    if address != "auto":
        return address
    if os.environ.get("RAY_ADDRESS"):
        return os.environ["RAY_ADDRESS"]
    record = Path(os.environ.get("RAY_TMPDIR", tempfile.gettempdir())) / "ray" / "ray_current_cluster"
    return record.read_text().strip() if record.is_file() else address


def is_loopback(address: str) -> bool:
    """A HOST[:PORT] whose host is a loopback one."""
    host = address.rsplit(":", 1)[0].strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def connected() -> bool:
    """This process is already connected to a Ray cluster (its own session, to be left as it is)."""
    ray = sys.modules.get("ray")
    return ray is not None and ray.is_initialized()


def connect(address: str):
    """``ray`` connected to the cluster at ``address`` (``auto``: the one started on this machine with
    ``ray start``; else HOST:PORT of its head); raises :class:`RayUnavailable` with what to do."""
    no_usage_stats()
    address = bootstrap_address(address)
    local = not address.startswith("ray://") and is_loopback(address)     # ray://: Ray Client, its own node
    if local:
        loopback_only()
    try:
        import ray
    except ImportError:
        raise RayUnavailable(f"--ray needs Ray: {INSTALL_HINT}") from None
    if ray.is_initialized():
        return ray
    node_ip = {"_node_ip_address": "127.0.0.1"} if local else {}
    try:
        ray.init(address=address, include_dashboard=False, log_to_driver=False, **node_ip)
    except ConnectionError as exc:
        raise RayUnavailable(f"cannot reach the Ray cluster at {address}: {exc}") from None
    return ray
