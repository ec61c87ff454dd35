"""Can PyBullet open its own 3-D window here? Asked before ``p.connect(p.GUI)``, which on a
missing display ends the process and on a display without GLX prints "Error in gladLoadGLX"
and exits with status 0 in the middle of a trial.

The probe runs in a short subprocess (Xlib can end a process that asks a dead display):
it opens ``$DISPLAY`` with libX11, reads the default screen's depth and asks libGL whether
the server has GLX. `gl_display_problem` returns None when all is well, else one line
saying what is missing and how to get it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

__all__ = ["gl_display_problem"]

_PROBE = r"""
import ctypes, ctypes.util, json
out = {}
x11 = ctypes.util.find_library("X11")
if not x11:
    print(json.dumps({"error": "no libX11"})); raise SystemExit
x = ctypes.CDLL(x11)
x.XOpenDisplay.restype = ctypes.c_void_p
x.XOpenDisplay.argtypes = [ctypes.c_char_p]
d = x.XOpenDisplay(None)
if not d:
    print(json.dumps({"error": "no answer"})); raise SystemExit
x.XDefaultScreen.argtypes = [ctypes.c_void_p]
x.XDefaultDepth.argtypes = [ctypes.c_void_p, ctypes.c_int]
out["depth"] = x.XDefaultDepth(d, x.XDefaultScreen(d))
gl = ctypes.util.find_library("GL")
if not gl:
    out["glx"] = None
else:
    g = ctypes.CDLL(gl)
    g.glXQueryExtension.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_int)]
    e, v = ctypes.c_int(), ctypes.c_int()
    out["glx"] = bool(g.glXQueryExtension(d, ctypes.byref(e), ctypes.byref(v)))
print(json.dumps(out))
"""


def gl_display_problem(timeout_s=10.0, env=None):
    """None if PyBullet's window can open on ``$DISPLAY``; else one line: what is missing and
    how to get it."""
    env = dict(os.environ if env is None else env)
    display = env.get("DISPLAY")
    if not display:
        return ("no display (DISPLAY is not set): PyBullet's window needs an X server; run without "
                "--pybullet-gui, or under one (e.g. xvfb-run -s '-screen 0 1280x1024x24 +extension GLX')")
    try:
        r = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True,
                           timeout=timeout_s, env=env)
        found = json.loads(r.stdout.strip().splitlines()[-1]) if r.stdout.strip() else {"error": "crashed"}
    except (subprocess.TimeoutExpired, ValueError, OSError) as e:
        found = {"error": type(e).__name__}
    if found.get("error") == "no libX11":
        return "no libX11 on this machine (Debian: apt-get install libx11-6): PyBullet's window needs it"
    if "error" in found:
        return (f"the display {display} does not answer ({found['error']}): start the X server, or "
                "fix DISPLAY")
    if found.get("depth", 0) < 24:
        return (f"the display {display} has a {found.get('depth')}-bit screen; PyBullet's window needs a "
                "24-bit visual (Xvfb: -screen 0 1280x1024x24)")
    if found.get("glx") is None:
        return "no libGL on this machine (Debian: apt-get install libgl1 libgl1-mesa-dri)"
    if not found.get("glx"):
        return (f"the display {display} has no GLX: PyBullet's window needs OpenGL (Xvfb: +extension GLX; "
                "Debian: apt-get install libgl1-mesa-dri)")
    return None
