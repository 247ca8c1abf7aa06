"""``flightstack sitl --viewer``: MuJoCo's interactive viewer on a real X display (Xvfb, a virtual X server
on this machine: the GLFW window and its OpenGL context are real, drawn by Mesa), and a clear error where
no display exists. The window is read back from the X server as a person would look at it."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time

import numpy as np
import pytest
from PIL import ImageGrab

SITL = [sys.executable, "-m", "flightstack.cli", "sitl", "--no-log", "--mavlink", "udpin:127.0.0.1:0",
        "--speedup", "0", "--seed", "3"]


@pytest.fixture(scope="module")
def display():
    """A virtual X server on a free display number (-displayfd: Xvfb picks it and says which)."""
    assert shutil.which("Xvfb"), "Xvfb is missing: .ci/run installs it (apt-get install xvfb)"
    read_fd, write_fd = os.pipe()
    server = subprocess.Popen(["Xvfb", "-displayfd", str(write_fd), "-screen", "0", "1024x768x24", "-nolisten", "tcp"],
                              pass_fds=(write_fd,), stderr=subprocess.DEVNULL)
    os.close(write_fd)
    with os.fdopen(read_fd) as said:
        number = said.readline().strip()
    assert number.isdigit(), "Xvfb did not start"
    yield f":{number}"
    server.terminate()
    server.wait(10)


def _status_lines(out: str) -> list[str]:
    return [line for line in out.splitlines() if line.startswith("t=")]


def _window(shot: np.ndarray) -> np.ndarray:
    """The viewer window's pixels: the bounding box of what is not the root window's black."""
    rows, cols = np.nonzero(shot.max(axis=2) > 0)
    return shot[rows.min():rows.max() + 1, cols.min():cols.max() + 1]


def test_viewer_without_a_display_exits_2_saying_why():
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    run = subprocess.run(SITL + ["--viewer", "--duration", "1"], capture_output=True, text=True, env=env, timeout=120)
    assert run.returncode == 2
    assert "--viewer needs a display" in run.stderr and "flightstack render" in run.stderr
    assert "Traceback" not in run.stderr


def test_viewer_shows_the_hovering_quad_and_leaves_the_flight_unchanged(display):
    """The demo's take-off and hover with the window open: frames are drawn, the window shows the
    Hummingbird's blue rotors where the tracking camera looks (the middle), and the flight, printed once a
    sim second, is the one flown without the window (same seed)."""
    args = SITL + ["--demo", "--duration", "12"]
    viewer = subprocess.Popen(args + ["--viewer"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              env={**os.environ, "DISPLAY": display})
    shots = []
    while viewer.poll() is None:
        time.sleep(0.25)
        shots.append(np.asarray(ImageGrab.grab(xdisplay=display).convert("RGB")).astype(int))
    out, err = viewer.communicate()
    assert viewer.returncode == 0, err
    assert "viewer: MuJoCo's viewer is open" in out
    frames = int(out.split("viewer: ")[-1].split(" frames")[0])
    assert frames >= 10, out
    windows = [_window(s) for s in shots if s.max() > 0]
    assert windows, "the viewer window never showed"
    middle = windows[-1][windows[-1].shape[0] // 3:2 * windows[-1].shape[0] // 3,
                         windows[-1].shape[1] // 3:2 * windows[-1].shape[1] // 3]
    r, g, b = middle[..., 0], middle[..., 1], middle[..., 2]
    rotor_blue = np.count_nonzero((b > r + 60) & (b > g + 60))
    assert rotor_blue > 100, f"no quad in the middle of the window ({rotor_blue} blue pixels)"
    plain = subprocess.run(args, capture_output=True, text=True, timeout=120)
    assert plain.returncode == 0 and _status_lines(plain.stdout) == _status_lines(out)
    assert len(_status_lines(out)) >= 12
