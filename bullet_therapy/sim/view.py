"""The 3-D view of the world: PyBullet's own window (the task's path, the estimated elbow's
trail, the arm coloured by the discomfort pressed) and a small camera picture for the GUI."""

from __future__ import annotations

import numpy as np

from .connection import Silenced, p

__all__ = ["View"]


class View:
    """What client ``cid`` shows of the person ``body``: in its window (``gui``), and through
    `camera_image`, drawn by OpenGL in the window or an EGL context (``gl``, its name), else
    by TinyRenderer."""

    def __init__(self, cid, body, gui=False, gl=None):
        self.cid, self.body, self.gui, self.gl = cid, body, bool(gui), gl
        self._trail_last = None

    def show_path(self, points):
        """Draw a path of elbow positions ((N, 3), base frame; blue) in the window."""
        for a, b in zip(points[:-1].tolist(), points[1:].tolist()):
            p.addUserDebugLine(a, b, [0.1, 0.4, 1.0], 2.0, physicsClientId=self.cid)

    def show_state(self, elbow, intensity):
        """Extend the estimated elbow's trail (red) to ``elbow`` (3 floats) and colour the arm
        by the discomfort pressed (grey at 0 through red to yellow at 1, the map's 'hot'
        scale), in the window: what the map records, seen in 3-D."""
        if self._trail_last is not None:
            p.addUserDebugLine(self._trail_last, elbow, [0.9, 0.1, 0.1], 3.0, physicsClientId=self.cid)
        self._trail_last = elbow
        i = float(intensity) if intensity == intensity else 0.0
        colour = ([0.85, 0.7, 0.6, 1.0] if i <= 0.02
                  else [1.0, min(1.0, 2.0 * max(i - 0.5, 0.0)), 0.0, 1.0] if i > 0.5
                  else [0.5 + i, 0.1, 0.1, 1.0])
        for link in (2, 3):                  # the humerus and the forearm
            p.changeVisualShape(self.body, link, rgbaColor=colour, physicsClientId=self.cid)

    @property
    def renderer(self):
        """What draws `camera_image`: PyBullet's OpenGL renderer in its own window's context,
        or in an EGL context without a window (``renderer="auto"`` on a hardware GL, or
        ``"egl"``), else TinyRenderer on the CPU."""
        if self.gui:
            return "OpenGL (PyBullet's window)"
        if self.gl:
            return f"OpenGL (EGL, {self.gl.split(' (')[0]})"
        return "TinyRenderer"

    def camera_image(self, target, width=320, height=240, distance=1.9, yaw=150.0, pitch=-20.0):
        """A small RGB view of the robot and the person looking at ``target`` (base frame),
        ``(height, width, 3)`` uint8.

        Drawn by `renderer`. Measured at 320 x 240 on 2 cores (bench/bench_pybullet_window.py):
        TinyRenderer ~6 ms, EGL on Mesa's llvmpipe ~15-25 ms, hence "auto" keeps EGL only on a
        hardware GL. From the viewpoint of PyBullet's own window (a therapist standing in front
        of the person and the robot). The GUI calls it at about 10 Hz."""
        view = p.computeViewMatrixFromYawPitchRoll(target, distance, yaw, pitch, 0.0, 2)
        proj = p.computeProjectionMatrixFOV(50.0, width / height, 0.05, 10.0)
        hardware = self.gui or self.gl is not None
        args = dict(renderer=p.ER_BULLET_HARDWARE_OPENGL if hardware else p.ER_TINY_RENDERER,
                    flags=p.ER_NO_SEGMENTATION_MASK, physicsClientId=self.cid)
        if self.gl is not None:
            with Silenced():                # the EGL plugin names its GL vendor on stdout
                _, _, rgba, _, _ = p.getCameraImage(int(width), int(height), view, proj, **args)
        else:
            _, _, rgba, _, _ = p.getCameraImage(int(width), int(height), view, proj, **args)
        rgba = np.asarray(rgba, dtype=np.uint8).reshape(int(height), int(width), 4)
        return np.ascontiguousarray(rgba[:, :, :3])
