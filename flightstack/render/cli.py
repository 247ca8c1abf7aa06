"""``flightstack render LOG --out FILE.gif|FILE.mp4 [--fps N] [--size WxH] [--speed X]``: a logged flight
replayed offscreen (see :mod:`flightstack.render`). Exit codes: 0 written; 1 no offscreen OpenGL or no
video encoder; 2 a log that cannot be read or a file that cannot be written."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path


VIDEO_SUFFIXES = (".gif", ".mp4")


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT (e.g. 640x480), got {text!r}") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096) or w % 2 or h % 2:
        raise argparse.ArgumentTypeError("width and height must be even, 16…4096 pixels")
    return w, h


def _video(text: str) -> Path:
    if Path(text).suffix not in VIDEO_SUFFIXES:
        raise argparse.ArgumentTypeError(f"{text}: name it .gif or .mp4")
    return Path(text)


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = 0.0
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return value


def add_parser(sub) -> None:
    r = sub.add_parser("render", help="replay a flight log offscreen with MuJoCo into a .gif or .mp4")
    r.add_argument("log", metavar="LOG", help="flight log folder (as flightstack sitl writes)")
    r.add_argument("--out", required=True, type=_video, metavar="FILE", help="the video: FILE.gif or FILE.mp4")
    r.add_argument("--fps", type=_positive, default=25.0, help="frames per second of video (default 25)")
    r.add_argument("--size", type=_size, default=(640, 480), metavar="WxH", help="frame size (default 640x480)")
    r.add_argument("--speed", type=_positive, default=1.0,
                   help="seconds of flight per second of video (default 1: real time)")


def run_render(args: argparse.Namespace) -> int:
    from flightstack.log_folder import open_log_folder
    from flightstack.logs.flight_log import FlightLogError
    try:
        log = open_log_folder(args.log)
    except FlightLogError as exc:
        print(f"flightstack render: {exc}", file=sys.stderr)
        return 2
    os.environ.setdefault("MUJOCO_GL", "egl")         # before mujoco is imported: no display needed
    import mujoco

    from flightstack.plots.flight_data import FlightData
    from flightstack.render.poses import frame_times_s
    from flightstack.render.scene import replay_scene
    from flightstack.render.video import render_frames, write_video
    data = FlightData.from_log(log, Path(args.log).name)
    (width, height), t = args.size, data.t_s
    try:
        scene = replay_scene(data.vehicle, width, height)
        times = frame_times_s(t[0], t[-1], args.fps, args.speed)
        frames = render_frames(scene, t, data.vec("truth_pos", "ned", "m"), data.quat_xyzw("truth_q"), times,
                               width, height)
        n = write_video(frames, args.out, args.fps, args.size)
    except mujoco.FatalError as exc:
        print(f"flightstack render: MuJoCo cannot render offscreen with MUJOCO_GL={os.environ['MUJOCO_GL']} "
              f"({exc}); try MUJOCO_GL=osmesa, or install EGL (libegl1) or OSMesa", file=sys.stderr)
        return 1
    except ImportError as exc:
        print(f"flightstack render: {args.out.suffix} needs {exc.name}: pip install 'flightstack[render]'",
              file=sys.stderr)
        return 1
    except (OSError, ValueError) as exc:
        print(f"flightstack render: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {args.out}: {n} frames at {args.fps:g} fps, {width}x{height}")
    return 0
