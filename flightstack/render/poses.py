"""Which logged step each video frame shows, and the MuJoCo pose of a logged NED truth (pure maths).

MuJoCo's world is x north, y west, z up and its bodies FLU; with D = diag(1, −1, −1) the position is
``D p_ned`` and the quaternion (w, x, −y, −z) of the FRD→NED scalar-last (x, y, z, w) (sitl/quad_mujoco.py
flies the quad with the same mapping)."""

from __future__ import annotations

import math

import numpy as np


def frame_times_s(t_start_s: float, t_end_s: float, fps: float, speed: float) -> np.ndarray:
    """Log times of the frames: one every ``speed / fps`` seconds of flight from the first row, while
    within the log; ``floor((t_end − t_start) · fps / speed) + 1`` of them."""
    n = math.floor((t_end_s - t_start_s) * fps / speed + 1e-9) + 1
    return t_start_s + np.arange(n) * (speed / fps)


def rows_at(t_log_s: np.ndarray, t_frames_s: np.ndarray) -> np.ndarray:
    """Index of the last logged step at or before each frame time."""
    return np.clip(np.searchsorted(t_log_s, t_frames_s, side="right") - 1, 0, len(t_log_s) - 1)


def mujoco_qpos(pos_ned_m: np.ndarray, quat_xyzw: np.ndarray) -> np.ndarray:
    """Free-joint qpos (x, y, z, qw, qx, qy, qz) of an NED position and FRD→NED quaternion."""
    x, y, z, w = quat_xyzw / np.linalg.norm(quat_xyzw)
    return np.array([pos_ned_m[0], -pos_ned_m[1], -pos_ned_m[2], w, x, -y, -z])


def heading_deg(quat_xyzw: np.ndarray) -> float:
    """Yaw of an FRD→NED quaternion, degrees from north towards east."""
    x, y, z, w = quat_xyzw
    return math.degrees(math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z)))
