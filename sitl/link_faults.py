"""MAVLink link faults: datagram loss and latency between an endpoint and its sockets, both ways.

Every datagram (or TCP chunk) the endpoint receives or sends is lost with probability ``loss_frac`` or
held ``delay_s`` of wall time (the links' own clock) and then passed on in order. The endpoint is left
unchanged: its receive callback and each link's socket writer are wrapped, so every link, present or
later, is covered; a step hook (:meth:`LinkFaults.poll`) releases what is due and wraps new links.
"""

from __future__ import annotations

import time
import weakref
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
        self._wrapped: weakref.WeakSet = weakref.WeakSet()

    @property
    def attached(self) -> bool:
        return self._endpoint is not None

    def set(self, loss_frac: float, delay_s: float) -> None:
        self.loss_frac, self.delay_s = loss_frac, delay_s

    def attach(self, endpoint) -> None:
        self._endpoint = endpoint
        deliver = endpoint._deliver
        endpoint._deliver = lambda link, data: self._pass(deliver, link, data)
        self._wrap_links()

    def poll(self) -> None:
        """Release the held datagrams that are due; put new links behind the faults."""
        if len(self._wrapped) != len(self._endpoint.links):
            self._wrap_links()
        held = self._held
        if held:
            now = time.monotonic()
            while held and held[0][0] <= now:
                _, send, args = held.popleft()
                send(*args)

    def _wrap_links(self) -> None:
        for link in self._endpoint.links:
            if link not in self._wrapped:
                write = link._write
                link._write = lambda buf, write=write: self._pass(write, buf)
                self._wrapped.add(link)

    def _pass(self, send: Callable, *args) -> bool:
        if self.loss_frac and self._rng.random() < self.loss_frac:
            self.lost += 1
            return True                       # gone on the air, not refused by the socket
        if self.delay_s:
            self._held.append((time.monotonic() + self.delay_s, send, args))
            return True
        return send(*args)
