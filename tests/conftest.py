"""Shared test set-up: hypothesis settings, and one private X server for every Tk test."""

import os
import shutil
import subprocess
import time
from pathlib import Path

import pytest

from hypothesis import HealthCheck, settings

# These machines are shared and noisy: no per-example deadline, no "too slow" health check.
settings.register_profile("noisy", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("noisy")


# One Xvfb for the whole session, shared by every Tk test: Tk keeps its X connection for the
# life of the process, so an X server that stopped half-way (a per-test one) would make the
# next Tk event loop in this process exit on a broken connection.
SHOTS = Path(__file__).resolve().parent.parent / "screenshots"


def _die_with_parent():
    """In the Xvfb child (Linux): SIGTERM when the process that started it dies, so a test
    run killed half-way does not leave an X server behind."""
    try:
        import ctypes
        import signal
        ctypes.CDLL(None).prctl(1, signal.SIGTERM)     # PR_SET_PDEATHSIG
    except Exception:
        pass


def _free_display():
    for n in range(90, 400):
        if not (Path(f"/tmp/.X{n}-lock").exists() or Path(f"/tmp/.X11-unix/X{n}").exists()):
            return n
    raise RuntimeError("no free X display number")


@pytest.fixture(scope="session")
def xdisplay():
    """A private Xvfb for the whole session; DISPLAY points at it while the tests run."""
    if shutil.which("Xvfb") is None:
        pytest.skip("Xvfb is not installed (apt-get install xvfb xdotool imagemagick): the GUI "
                    "tests need a real X server")
    try:
        import tkinter  # noqa: F401
    except ImportError:
        pytest.skip("this Python has no tkinter")
    n = _free_display()
    proc = subprocess.Popen(["Xvfb", f":{n}", "-screen", "0", "1600x1000x24", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            preexec_fn=_die_with_parent)
    sock = Path(f"/tmp/.X11-unix/X{n}")
    for _ in range(100):
        if sock.exists() or proc.poll() is not None:
            break
        time.sleep(0.05)
    if proc.poll() is not None or not sock.exists():
        pytest.skip(f"Xvfb :{n} did not start")
    old = os.environ.get("DISPLAY")
    os.environ["DISPLAY"] = f":{n}"
    SHOTS.mkdir(exist_ok=True)
    yield f":{n}"
    if old is None:
        os.environ.pop("DISPLAY", None)
    else:
        os.environ["DISPLAY"] = old
    proc.terminate()
    try:
        proc.wait(5)
    except subprocess.TimeoutExpired:
        proc.kill()


