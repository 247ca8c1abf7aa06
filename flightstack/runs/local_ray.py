"""A Ray instance of this machine alone, started and ended by this process (tests, benchmarks, a sweep on
one machine through Ray): ``ray start --head --block`` on 127.0.0.1 with free ports, usage statistics and
the dashboard off, its own authentication token, in a process group of its own that is ended on exit.

    with LocalRayHead(num_cpus=2, folder=tmp) as head:
        subprocess.run(["flightstack", "sweep", "hover-wind", "--seeds", "1-100", "--ray", head.address],
                       env=head.client_env())
"""

from __future__ import annotations

import os
import secrets
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

START_TIMEOUT_S = 120.0
STOP_GRACE_S = 2.0


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class LocalRayHead:
    """The context manager above; ``folder`` gets the token file and the head's log (``head.log``)."""

    def __init__(self, num_cpus: int, folder: Path):
        self.num_cpus, self.folder = num_cpus, Path(folder)
        self.port = free_port()
        self.address = f"127.0.0.1:{self.port}"
        self.token_path = self.folder / "auth_token"
        self.log_path = self.folder / "head.log"
        self._head: subprocess.Popen | None = None

    def client_env(self) -> dict[str, str]:
        """The environment of ``ray start`` and of the processes that connect to it."""
        return {**os.environ, "RAY_USAGE_STATS_ENABLED": "0", "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
                "RAY_AUTH_TOKEN_PATH": str(self.token_path)}

    def __enter__(self) -> LocalRayHead:
        self.folder.mkdir(parents=True, exist_ok=True)
        self.token_path.write_text(secrets.token_hex(32))
        ray = Path(sys.executable).parent / "ray"
        with self.log_path.open("w") as log:
            self._head = subprocess.Popen(
                [str(ray), "start", "--head", "--block", "--node-ip-address", "127.0.0.1", "--port", str(self.port),
                 "--ray-client-server-port", str(free_port()), "--num-cpus", str(self.num_cpus),
                 "--include-dashboard=false", "--disable-usage-stats"],
                env=self.client_env(), stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        deadline = time.monotonic() + START_TIMEOUT_S
        while "Ray runtime started" not in self.log_path.read_text():
            if self._head.poll() is not None or time.monotonic() > deadline:
                self.__exit__()
                raise RuntimeError(f"ray start failed:\n{self.log_path.read_text()}")
            time.sleep(0.5)
        return self

    def __exit__(self, *exc) -> None:
        """End every process of the instance, by its process group: asked first, then killed."""
        if self._head is None:
            return
        for sig in (signal.SIGTERM, signal.SIGKILL):
            try:
                os.killpg(self._head.pid, sig)
            except ProcessLookupError:
                break
            time.sleep(STOP_GRACE_S if sig == signal.SIGTERM else 0.0)
        self._head.wait()
        self._head = None
