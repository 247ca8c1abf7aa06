"""``flightstack render``: a flight flown in the real SITL replayed offscreen by MuJoCo (EGL, no display)
into a GIF and an MP4 of the stated frame count, the vehicle in the middle of every frame."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pytest
from PIL import Image

from flightstack.logs.flight_log import read_flight_log
from flightstack.render.poses import frame_times_s, mujoco_qpos, rows_at
from flown_logs import fly_quad_mission

FPS, SIZE = 4, (160, 120)


@pytest.fixture(scope="module")
def quad_log(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("quad") / "log"
    fly_quad_mission(folder, seed=5)
    return folder


def _render(log: Path, out: Path, *extra: str) -> subprocess.CompletedProcess:
    env = {"PATH": "/usr/bin:/bin"}                         # no DISPLAY; MUJOCO_GL left to the command (egl)
    return subprocess.run([sys.executable, "-m", "flightstack.cli", "render", str(log), "--out", str(out),
                           "--fps", str(FPS), "--size", f"{SIZE[0]}x{SIZE[1]}", *extra],
                          capture_output=True, text=True, timeout=120, env=env)


def _expected_frames(log: Path, speed: float = 1.0) -> int:
    t = read_flight_log(log).column("t_s")
    return int(np.floor((t[-1] - t[0]) * FPS / speed + 1e-9)) + 1


def _vehicle_in_the_middle(frame: np.ndarray) -> bool:
    """Something not green (the quad: grey, blue and red) at the image centre, where the camera looks down
    on the vehicle; the ground round it is green."""
    h, w, _ = frame.shape
    centre = frame[h // 3:2 * h // 3, w // 3:2 * w // 3].astype(int)
    border = frame[-h // 6:].astype(int)                   # the bottom of the frame: ground only
    return int(np.sum(_not_green(centre))) > 15 and int(np.sum(_not_green(border))) == 0


def _not_green(pixels: np.ndarray) -> np.ndarray:
    return pixels[..., 1] < np.maximum(pixels[..., 0], pixels[..., 2]) + 10


def test_gif_has_one_frame_per_step_of_the_video_clock_and_shows_the_quad(quad_log, tmp_path):
    out = tmp_path / "flight.gif"
    run = _render(quad_log, out)
    assert run.returncode == 0, run.stderr
    n = _expected_frames(quad_log)
    assert f"{n} frames" in run.stdout
    with Image.open(out) as gif:
        assert gif.n_frames == n and gif.size == SIZE and gif.info["duration"] == 1000 / FPS
        frames = []
        for k in range(n):
            gif.seek(k)
            frames.append(np.asarray(gif.convert("RGB")))
    assert all(_vehicle_in_the_middle(f) for f in frames[::10])
    assert np.mean(np.abs(frames[0].astype(int) - frames[n // 2])) > 5      # it moved (and climbed)


def test_mp4_at_double_speed(quad_log, tmp_path):
    out = tmp_path / "flight.mp4"
    run = _render(quad_log, out, "--speed", "2")
    assert run.returncode == 0, run.stderr
    reader = imageio_ffmpeg.read_frames(str(out))
    meta = next(reader)
    assert tuple(meta["size"]) == SIZE and meta["fps"] == FPS
    frames = [np.frombuffer(f, np.uint8).reshape(SIZE[1], SIZE[0], 3) for f in reader]
    assert len(frames) == _expected_frames(quad_log, speed=2.0)
    assert _vehicle_in_the_middle(frames[len(frames) // 2])


def test_render_of_a_missing_log_or_a_bad_name_exits_2(tmp_path):
    run = _render(tmp_path / "nothing", tmp_path / "x.gif")
    assert run.returncode == 2 and "no such log folder" in run.stderr
    run = _render(tmp_path, tmp_path / "x.avi")
    assert run.returncode == 2 and "name it .gif or .mp4" in run.stderr


def test_replay_pose_is_the_simulators():
    """The pose a frame shows is the MuJoCo state the physics had for that logged truth."""
    from sitl.quad_mujoco import QuadMujoco
    quad = QuadMujoco()
    rng = np.random.default_rng(0)
    for _ in range(5):
        quat = rng.normal(size=4)
        quad.set_state(rng.normal(size=3) * 10, np.zeros(3), quat / np.linalg.norm(quat), np.zeros(3))
        truth = quad.truth()
        q = mujoco_qpos(truth.pos_ned_m, truth.quat)
        assert np.allclose(q[:3], quad.data.qpos[:3]) and abs(abs(np.dot(q[3:], quad.data.qpos[3:7])) - 1) < 1e-9


def test_frame_times_and_rows():
    times = frame_times_s(0.0, 2.0, fps=4, speed=1.0)
    np.testing.assert_allclose(times, np.arange(9) * 0.25)
    np.testing.assert_array_equal(rows_at(np.arange(0.0, 2.0, 0.1), np.array([0.0, 0.25, 1.95, 5.0])), [0, 2, 19, 19])
