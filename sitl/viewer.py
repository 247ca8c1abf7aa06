"""``flightstack sitl --viewer``: MuJoCo's interactive viewer on the flying vehicle, where a display exists.

The window shows the simulation's ground truth in the scene ``flightstack render`` replays a log in (the
Hummingbird's MJCF, the plane's outline), refreshed at most :data:`FRAME_RATE_HZ` times per wall second from
a step hook, so the lockstep loop loses little time to it and the flight is the same with the window or
without. The camera follows the vehicle (drag to orbit, scroll to zoom); closing the window leaves the
flight running.
"""

from __future__ import annotations

import os
import sys
import threading
import time
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from flightstack.render.poses import mujoco_qpos
from flightstack.render.scene import replay_scene

if TYPE_CHECKING:
    from sitl.simulation import Simulation

FRAME_RATE_HZ = 60.0
CAMERA_ELEVATION_DEG = -20.0
CLOSE_TIMEOUT_S = 5.0


class ViewerUnavailable(RuntimeError):
    """No window can be opened here; the message says why and what to use instead."""


def missing_display() -> str | None:
    """Why no window can open (None: a display is there to try). Only X11/Wayland systems need a variable."""
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return ("--viewer needs a display, and neither DISPLAY nor WAYLAND_DISPLAY is set "
                "(flightstack render LOG --out FILE.mp4 replays a flight offscreen)")
    return None


class LiveViewer:
    """A passive MuJoCo viewer window, posed from the simulation's truth; a :class:`Simulation` step hook."""

    def __init__(self, vehicle: str):
        reason = missing_display()
        if reason is not None:
            raise ViewerUnavailable(reason)
        import mujoco.viewer                            # imports GLFW: only when a window is wanted
        self.scene = replay_scene(vehicle, 640, 480)
        model = self.scene.model
        self.data = mujoco.MjData(model)
        self._adr = model.jnt_qposadr[np.flatnonzero(model.jnt_type == mujoco.mjtJoint.mjJNT_FREE)[0]]
        before = set(threading.enumerate())
        try:
            self.handle = mujoco.viewer.launch_passive(model, self.data, show_left_ui=False, show_right_ui=False)
        except Exception as exc:                        # GLFW: no usable display or OpenGL context
            raise ViewerUnavailable(f"MuJoCo's viewer did not open: {exc}") from exc
        self._window_threads = set(threading.enumerate()) - before
        with self.handle.lock():
            cam = self.handle.cam
            cam.type, cam.trackbodyid = mujoco.mjtCamera.mjCAMERA_TRACKING, model.jnt_bodyid[0]
            cam.distance, cam.elevation = self.scene.camera_distance_m, CAMERA_ELEVATION_DEG
        self.frames = 0
        self._next_frame_s = 0.0

    @property
    def open(self) -> bool:
        return self.handle.is_running()

    def __call__(self, sim: Simulation) -> None:
        now_s = time.perf_counter()
        if now_s < self._next_frame_s or not self.handle.is_running():
            return
        self._next_frame_s = now_s + 1.0 / FRAME_RATE_HZ
        truth, model, adr = sim.truth, self.scene.model, self._adr
        with self.handle.lock():
            self.data.qpos[adr:adr + 7] = mujoco_qpos(truth.pos_ned_m, truth.quat)
            mujoco.mj_kinematics(model, self.data)
            mujoco.mj_comPos(model, self.data)         # the tracking camera looks at the subtree's centre of mass
        self.handle.sync()
        self.frames += 1

    def close(self) -> None:
        """Close the window and wait for its render thread: a process that exits while it still runs
        deadlocks in GLFW's exit handler."""
        self.handle.close()
        for thread in self._window_threads:
            thread.join(CLOSE_TIMEOUT_S)
