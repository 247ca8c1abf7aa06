"""The programs a user runs (``flightstack``, MAVProxy's ``mavproxy.py``, scripts), as subprocesses driven
through their console. ``pip install -e ".[test]"`` installs them next to the interpreter, so they are
looked up there (a venv's ``bin/``, whether it is on PATH or not) and then on PATH; a missing one fails
the test that needs it."""

from __future__ import annotations

import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest

# MAVProxy prints its "GUIDED> " prompt without a newline, so it lands in front of the next output line, or
# behind a line it interrupted ("RTL_ALT          20.0GUIDED> ")
PROMPT = re.compile(r"^(?:[A-Z0-9_]+> )+|(?:[A-Z][A-Z_]*> ?)+$")


def executable(name: str) -> str:
    """Path of the installed program ``name``: next to ``sys.executable``, else on PATH."""
    beside = Path(sys.executable).parent / name
    if beside.is_file() and os.access(beside, os.X_OK):
        return str(beside)
    found = shutil.which(name)
    if found is None:
        pytest.fail(f"{name} is not installed next to {sys.executable} nor on PATH; "
                    f"the tests need it: pip install -e \".[test]\"", pytrace=False)
    return found


class Console:
    """A subprocess whose stdout and stderr are read line by line in a thread (prompts stripped).
    :meth:`expect` waits for a line that a regex matches IN FULL, so ``"ARMED"`` never matches
    ``"DISARMED"``; ``output`` is everything printed so far."""

    def __init__(self, argv: list[str], cwd: Path | str):
        self.argv = argv
        self.proc = subprocess.Popen(argv, cwd=cwd, text=True, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT)
        self.lines: queue.Queue[str] = queue.Queue()
        self.all: list[str] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            line = PROMPT.sub("", line.rstrip("\n"))
            self.all.append(line)
            self.lines.put(line)

    @property
    def output(self) -> str:
        return "\n".join(self.all)

    def _tail(self) -> str:
        return f"{self.argv[0]} output (last 30 lines):\n" + "\n".join(self.all[-30:])

    def send(self, command: str) -> None:
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout_s: float = 15.0,
               until: Callable[[re.Match], bool] | None = None) -> re.Match:
        """The next line that ``pattern`` matches in full (and ``until`` accepts), within ``timeout_s`` wall
        seconds; lines before it are consumed."""
        deadline = time.monotonic() + timeout_s
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self.lines.get(timeout=min(left, 0.1))
            except queue.Empty:
                if self.proc.poll() is not None and self.lines.empty() and not self._reader.is_alive():
                    break
                continue
            found = re.fullmatch(pattern, line)
            if found and (until is None or until(found)):
                return found
        state = "running" if self.proc.poll() is None else f"exited with {self.proc.returncode}"
        raise AssertionError(f"{self.argv[0]} ({state}) printed no line matching {pattern!r} in {timeout_s:g} s; "
                             + self._tail())

    def wait_exit(self, timeout_s: float) -> int:
        """The exit code once the program ends by itself; killed, and the test failed, after ``timeout_s``."""
        try:
            code = self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            self.close(eof=False)
            raise AssertionError(f"{self.argv[0]} did not exit within {timeout_s:g} s; " + self._tail()) from None
        self._reader.join(5)
        return code

    def close(self, eof: bool = True, timeout_s: float = 10.0) -> int:
        """End the program: stdin closed (``eof``: for a program that quits on end of input), then SIGTERM,
        then SIGKILL, each given ``timeout_s``; its exit code."""
        stops = (self.proc.stdin.close, lambda: self.proc.send_signal(signal.SIGTERM), self.proc.kill)
        for stop in stops if eof else stops[1:]:
            if self.proc.poll() is not None:
                break
            stop()
            try:
                self.proc.wait(timeout_s)
            except subprocess.TimeoutExpired:
                pass
        self.proc.wait()
        self.proc.stdin.close()
        self._reader.join(5)
        return self.proc.returncode
