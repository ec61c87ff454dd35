"""The PyBullet client: the one import of pybullet, a quiet connection, the renderer.

PyBullet's C code prints straight to file descriptors 1 and 2 (its build banner at import,
the solver's messages, the EGL plugin's GL vendor, the window's threads), and the CLI's
stdout must stay clean: `Silenced` sends both to /dev/null for a while, and with a window
`move_c_stdout_to_stderr` sends the C-level stdout to stderr for good. `connect` opens a
client with the world's physics settings (1 ms step, gravity, the brace's solver) and, for
the camera without a window, an EGL OpenGL context where one is worth having.
"""

from __future__ import annotations

import ctypes
import math
import os
import sys
from pathlib import Path

import numpy as np

__all__ = ["DT", "RENDERERS", "SOFTWARE_GL", "Silenced", "assets_dir", "connect", "disconnect",
           "move_c_stdout_to_stderr", "p", "quat_from_matrix"]

#: The physics step (s): the world runs at 1 kHz.
DT = 0.001
RENDERERS = ("tiny", "auto", "egl")
SOFTWARE_GL = ("llvmpipe", "softpipe", "swrast", "software")


class Silenced:
    """Send file descriptors 1 and 2 to /dev/null for a while (or fd 1 to ``to``): PyBullet's
    C code prints (its build banner at import, solver messages) straight to them, and the
    CLI's stdout must stay clean."""

    def __init__(self, to=None):
        self._to = to

    def __enter__(self):
        try:
            self._libc = ctypes.CDLL(None)
        except OSError:  # pragma: no cover - not on a libc platform
            self._libc = None
        for stream in (getattr(sys, "stdout", None), getattr(sys, "stderr", None)):
            try:
                stream.flush()
            except Exception:
                pass
        self._saved = [os.dup(1), os.dup(2)]
        self._devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(self._devnull if self._to is None else self._to, 1)
        os.dup2(self._devnull, 2)
        return self

    def __exit__(self, *exc):
        if self._libc is not None:
            self._libc.fflush(None)
        os.dup2(self._saved[0], 1)
        os.dup2(self._saved[1], 2)
        for fd in self._saved + [self._devnull]:
            os.close(fd)
        return False


_C_STDOUT_MOVED = False


def move_c_stdout_to_stderr():
    """File descriptor 1 becomes stderr; ``sys.stdout`` writes to a copy of the real stdout."""
    global _C_STDOUT_MOVED
    if _C_STDOUT_MOVED:
        return
    try:
        sys.stdout.flush()
        keep = os.dup(1)
        os.dup2(2, 1)
    except (OSError, AttributeError, ValueError):
        return
    sys.stdout = os.fdopen(keep, "w", buffering=1, encoding="utf-8", errors="replace")
    _C_STDOUT_MOVED = True


with Silenced():
    import pybullet as p  # noqa: E402


def assets_dir():
    """The assets folder: the repository's ``assets/`` beside the package if it exists,
    else the installed copy inside the package."""
    package = Path(__file__).resolve().parents[1]
    repo = package.parent / "assets"
    return repo if repo.exists() else package / "assets"


_EGL_GL = {}


def _egl_plugin(cid):
    """Load PyBullet's EGL renderer plugin into client ``cid``: (plugin id or -1, the GL
    renderer's name it printed on stdout)."""
    import pkgutil
    import tempfile

    loader = pkgutil.get_loader("eglRenderer")
    if loader is None:
        return -1, ""
    with tempfile.TemporaryFile() as said:
        with Silenced(to=said.fileno()):
            plugin = p.loadPlugin(loader.get_filename(), "_eglRendererPlugin", physicsClientId=cid)
        said.seek(0)
        text = said.read().decode("utf-8", "replace")
    gl = next((line.split("=", 1)[1].strip() for line in text.splitlines()
               if line.startswith("GL_RENDERER=")), "unknown GL")
    return plugin, gl


def _load_egl(cid, keep_software=False):
    """Give DIRECT client ``cid`` an EGL OpenGL context, before any body is loaded (the plugin
    draws only what is loaded after it). Returns the GL renderer's name when it did, else None:
    no EGL here, or a software GL and not ``keep_software`` (on 2 cores Mesa's llvmpipe draws
    our scene in ~15-25 ms, TinyRenderer in ~6 ms).

    Whether the GL is a software one is asked once per process in a throwaway client: an
    unloaded plugin leaves its client drawing black."""
    if not keep_software:
        if "gl" not in _EGL_GL:
            with Silenced():
                probe = p.connect(p.DIRECT)
            try:
                _EGL_GL["gl"] = _egl_plugin(probe)[1] if probe >= 0 else ""
                if _EGL_GL["gl"] == "unknown GL":
                    _EGL_GL["gl"] = ""
            finally:
                with Silenced():
                    p.disconnect(physicsClientId=probe)
        gl = _EGL_GL["gl"]
        if not gl or any(w in gl.lower() for w in SOFTWARE_GL):
            return None
    plugin, gl = _egl_plugin(cid)
    return gl if plugin >= 0 else None


def connect(gui=False, panels=False, camera_target=(0.0, 0.0, 0.0), renderer="tiny", solver="dantzig",
            solver_iterations=10):
    """A new PyBullet client set up for the therapy world: ``(client id, EGL GL name or None)``.

    ``gui``: PyBullet's own window (its panels only with ``panels``; the camera on
    ``camera_target``); ``renderer`` one of `RENDERERS` for the camera without a window."""
    # PyBullet's window announces its threads, its OpenGL vendor and its shutdown on stdout,
    # from its own thread, at any time: its C-level stdout goes to stderr for good, and
    # Python's stdout keeps the real one, so the CLI's stdout stays its one line.
    if gui:
        move_c_stdout_to_stderr()
    with Silenced():
        c = p.connect(p.GUI if gui else p.DIRECT)
    if c < 0:
        raise RuntimeError("could not start PyBullet (no display for the GUI?)")
    if renderer not in RENDERERS:
        raise ValueError(f"renderer: expected one of {', '.join(RENDERERS)}, got {renderer!r}")
    gl = None if gui or renderer == "tiny" else _load_egl(c, keep_software=renderer == "egl")
    p.setTimeStep(DT, physicsClientId=c)
    p.setGravity(0, 0, -9.81, physicsClientId=c)
    # The brace's fixed constraint is most of the physics' cost. The MLCP (Dantzig)
    # solver keeps it rigid to ~1e-4 mm / 1e-5 deg and costs less than the default
    # iterative solver; it announces itself on stdout, hence the silencing (and one
    # silenced step when the world is built).
    with Silenced():
        p.setPhysicsEngineParameter(numSolverIterations=int(solver_iterations), physicsClientId=c)
        if solver == "dantzig":
            p.setPhysicsEngineParameter(constraintSolverType=p.CONSTRAINT_SOLVER_LCP_DANTZIG,
                                        physicsClientId=c)
    if gui:
        # the window's own panels only when asked for; the camera on the person and the robot
        p.configureDebugVisualizer(p.COV_ENABLE_GUI, 1 if panels else 0, physicsClientId=c)
        p.resetDebugVisualizerCamera(1.5, 150, -22, list(camera_target), physicsClientId=c)
    return c, gl


def disconnect(cid):
    """Close client ``cid`` quietly (the EGL plugin says goodbye on stdout)."""
    try:
        with Silenced():
            p.disconnect(physicsClientId=cid)
    except p.error:  # pragma: no cover
        pass


def quat_from_matrix(R):
    """PyBullet's quaternion [x, y, z, w] of a rotation matrix (array or nested lists)."""
    if isinstance(R, np.ndarray):
        R = R.tolist()
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
    t = r00 + r11 + r22
    if t > 0:
        s = math.sqrt(t + 1.0) * 2
        return [(r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s, 0.25 * s]
    d = [r00, r11, r22]
    i = d.index(max(d))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = math.sqrt(1.0 + R[i][i] - R[j][j] - R[k][k]) * 2
    q = [0.0, 0.0, 0.0, 0.0]
    q[i] = 0.25 * s
    q[j] = (R[j][i] + R[i][j]) / s
    q[k] = (R[k][i] + R[i][k]) / s
    q[3] = (R[k][j] - R[j][k]) / s
    return q
