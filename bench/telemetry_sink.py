"""A ground station that only listens, in a process of its own (as users run one): a loopback UDP
socket drained until its standard input closes, then its datagram and byte counts on standard output.

    sink = TelemetrySink(); sim.attach_mavlink([sink.url]); ...; datagrams, nbytes = sink.close()
"""

from __future__ import annotations

import subprocess
import sys

_CHILD = r"""
import select, socket, sys
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
sock.bind(("127.0.0.1", 0))
print(sock.getsockname()[1], flush=True)
datagrams = nbytes = 0
while True:
    ready, _, _ = select.select([sock, sys.stdin], [], [])
    if sys.stdin in ready:
        break
    data = sock.recv(65536)
    datagrams += 1
    nbytes += len(data)
print(datagrams, nbytes, flush=True)
"""


class TelemetrySink:
    def __init__(self) -> None:
        self._proc = subprocess.Popen([sys.executable, "-c", _CHILD], stdin=subprocess.PIPE,
                                      stdout=subprocess.PIPE, text=True)
        self.port = int(self._proc.stdout.readline())

    @property
    def url(self) -> str:
        return f"udpout:127.0.0.1:{self.port}"

    def close(self) -> tuple[int, int]:
        """Stop the listener; (datagrams, bytes) it received."""
        out, _ = self._proc.communicate("", timeout=10)
        datagrams, nbytes = out.split()
        return int(datagrams), int(nbytes)
