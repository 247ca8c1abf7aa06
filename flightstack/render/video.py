"""Frames of a replay, rendered offscreen, and the files they go into: GIF (Pillow) or MP4 (H.264 through
the ffmpeg that imageio-ffmpeg ships)."""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from pathlib import Path

import mujoco
import numpy as np
from PIL import Image, ImageDraw

from flightstack.render.poses import heading_deg, mujoco_qpos, rows_at
from flightstack.render.scene import ReplayScene

CAMERA_ELEVATION_DEG = -25.0


def render_frames(scene: ReplayScene, t_log_s: np.ndarray, pos_ned_m: np.ndarray, quat_xyzw: np.ndarray,
                  t_frames_s: np.ndarray, width: int, height: int) -> Iterator[np.ndarray]:
    """One (height, width, 3) uint8 image per frame time: the vehicle posed at the last logged truth, seen
    from a camera that follows it, the time, height and ground speed stamped top left."""
    model = scene.model
    data = mujoco.MjData(model)
    adr = model.jnt_qposadr[np.flatnonzero(model.jnt_type == mujoco.mjtJoint.mjJNT_FREE)[0]]
    camera = mujoco.MjvCamera()
    camera.type, camera.distance, camera.elevation = mujoco.mjtCamera.mjCAMERA_FREE, scene.camera_distance_m, \
        CAMERA_ELEVATION_DEG
    with mujoco.Renderer(model, height, width) as renderer:
        for t_s, i in zip(t_frames_s, rows_at(t_log_s, t_frames_s)):
            data.qpos[adr:adr + 7] = mujoco_qpos(pos_ned_m[i], quat_xyzw[i])
            mujoco.mj_kinematics(model, data)
            mujoco.mj_camlight(model, data)
            camera.lookat[:] = data.qpos[adr:adr + 3]
            camera.azimuth = -heading_deg(quat_xyzw[i]) if scene.chase else 0.0     # MuJoCo: CCW from north
            renderer.update_scene(data, camera)
            image = Image.fromarray(renderer.render())
            ImageDraw.Draw(image).text((6, 4), f"t {t_s:6.2f} s   height {-pos_ned_m[i, 2]:6.1f} m",
                                       fill=(0, 0, 0))
            yield np.asarray(image)


def write_video(frames: Iterable[np.ndarray], path: str | os.PathLike, fps: float, size: tuple[int, int]) -> int:
    """Write ``frames`` to a ``.gif`` or ``.mp4`` at ``fps``; the number of frames written."""
    path = Path(path)
    if path.suffix == ".gif":
        images = [Image.fromarray(f).quantize(colors=128) for f in frames]
        images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000.0 / fps), loop=0)
        return len(images)
    if path.suffix == ".mp4":
        import imageio_ffmpeg                                  # optional: pip install 'flightstack[render]'
        writer = imageio_ffmpeg.write_frames(str(path), size, fps=fps, codec="libx264", pix_fmt_out="yuv420p",
                                             macro_block_size=1, output_params=["-loglevel", "error"])
        writer.send(None)
        n = 0
        for frame in frames:
            writer.send(np.ascontiguousarray(frame))
            n += 1
        writer.close()
        return n
    raise ValueError(f"{path}: write a .gif or .mp4 file")
