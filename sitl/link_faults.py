"""MAVLink link faults: datagram loss and latency between an endpoint and its sockets, both ways.

The endpoint's :class:`~flightstack.mavlink.endpoint.Wire`: every datagram (or TCP chunk) it receives or
sends is lost with probability ``loss_frac`` or held ``delay_s`` of wall time (the links' own clock) and
then passed on in order. A step hook (:meth:`LinkFaults.poll`) releases what is due.
"""

from __future__ import annotations

import time
from collections import deque
from collections.abc import Callable

import numpy as np


class LinkFaults:
    def __init__(self, rng: np.random.Generator):
        self.loss_frac = 0.0
        self.delay_s = 0.0
        self.lost = 0                         # datagrams dropped so far, both ways
        self._rng = rng
        self._held: deque[tuple[float, Callable, tuple]] = deque()
        self._endpoint = None

    @property
    def attached(self) -> bool:
        return self._endpoint is not None

    def set(self, loss_frac: float, delay_s: float) -> None:
        self.loss_frac, self.delay_s = loss_frac, delay_s

    def attach(self, endpoint) -> None:
        """Stand between ``endpoint`` and its sockets, for every link present or later."""
        self._endpoint = endpoint
        endpoint.wire = self

    def poll(self) -> None:
        """Release the held datagrams that are due."""
        held = self._held
        if held:
            now = time.monotonic()
            while held and held[0][0] <= now:
                _, send, args = held.popleft()
                send(*args)

    def inbound(self, link, data: bytes, deliver: Callable) -> None:
        self._pass(deliver, link, data)

    def outbound(self, link, data: bytes, write: Callable[[bytes], bool]) -> bool:
        return self._pass(write, data)

    def _pass(self, send: Callable, *args) -> bool:
        if self.loss_frac and self._rng.random() < self.loss_frac:
            self.lost += 1
            return True                       # gone on the air, not refused by the socket
        if self.delay_s:
            self._held.append((time.monotonic() + self.delay_s, send, args))
            return True
        return send(*args)
