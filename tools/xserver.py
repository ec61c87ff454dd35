"""A private X server (Xvfb) for windows on a machine without a screen: the GUI tests, the
fuzzer's replay windows, PyBullet's window under test.

Xvfb picks a free display number itself (``-displayfd``) and says it once it accepts
connections, so two runs never race for the same number; it is told to end with the process
that started it (Linux), so a run killed half-way leaves no X server behind.
"""

from __future__ import annotations

import contextlib
import select
import shutil
import subprocess

__all__ = ["start_xvfb", "xvfb"]


def _die_with_parent():
    """In the Xvfb child (Linux): SIGTERM when the process that started it dies."""
    try:
        import ctypes
        import signal

        ctypes.CDLL(None).prctl(1, signal.SIGTERM)     # PR_SET_PDEATHSIG
    except Exception:  # noqa: BLE001 - not Linux: the caller still stops it
        pass


def start_xvfb(*screen, timeout_s=15.0):
    """Start ``Xvfb`` with ``screen`` options (e.g. ``"-screen", "0", "1280x1024x24", "+extension",
    "GLX"``); returns ``(process, ":N")``, or ``(None, why)`` if it is not installed or did not
    start."""
    if shutil.which("Xvfb") is None:
        return None, "Xvfb is not installed (Debian: apt-get install xvfb)"
    proc = subprocess.Popen(["Xvfb", "-displayfd", "1", *screen, "-nolisten", "tcp"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, preexec_fn=_die_with_parent)
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    line = proc.stdout.readline().decode("ascii", "replace").strip() if ready else ""
    if not line.isdigit() or proc.poll() is not None:
        stop(proc)
        return None, f"Xvfb did not start ({line or 'no display number'})"
    return proc, f":{line}"


def stop(proc):
    """Stop an X server `start_xvfb` started."""
    if proc is None:
        return
    proc.terminate()
    try:
        proc.wait(5)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)
    if proc.stdout is not None:
        proc.stdout.close()


@contextlib.contextmanager
def xvfb(*screen):
    """``with xvfb(...) as display:`` a private X server's display name (None if none)."""
    proc, display = start_xvfb(*screen)
    try:
        yield display if proc is not None else None
    finally:
        stop(proc)
