"""Shared test set-up: hypothesis settings, and one private X server for every Tk test."""

import gc
import os
import shutil
import tempfile
from pathlib import Path

import pytest

from hypothesis import HealthCheck, settings

# These machines are shared and noisy: no per-example deadline, no "too slow" health check.
settings.register_profile("noisy", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("noisy")

# The start-up IK cache (bullet_therapy.ik_cache) of this test session only: the tests neither
# read what another run left in ~/.cache nor leave anything there; the command-line tests'
# subprocesses inherit it.
_CACHE = tempfile.TemporaryDirectory(prefix="bullet_therapy_test_cache_")
os.environ["BULLET_THERAPY_CACHE"] = _CACHE.name


# One Xvfb for the whole session, shared by every Tk test: Tk keeps its X connection for the
# life of the process, so an X server that stopped half-way (a per-test one) would make the
# next Tk event loop in this process exit on a broken connection.
SHOTS = Path(__file__).resolve().parent.parent / "screenshots"


@pytest.fixture(scope="session")
def xdisplay():
    """A private Xvfb, DISPLAY pointing at it, until the end of the test session (not of one
    module: Tk keeps its connection to the X server after a window is destroyed, and Xlib ends
    the process when that server goes away while another module's windows are being pumped).

    Xvfb picks a free display number itself (``-displayfd``) and says it once it accepts
    connections: no race with another test run choosing the same number."""
    if shutil.which("Xvfb") is None:
        pytest.skip("Xvfb is not installed (apt-get install xvfb xdotool imagemagick): the GUI "
                    "tests need a real X server")
    try:
        import tkinter  # noqa: F401
    except ImportError:
        pytest.skip("this Python has no tkinter")
    from bullet_therapy.xserver import start_xvfb, stop

    proc, display = start_xvfb("-screen", "0", "1600x1000x24")
    if proc is None:
        pytest.skip(display)
    old = os.environ.get("DISPLAY")
    os.environ["DISPLAY"] = display
    SHOTS.mkdir(exist_ok=True)
    yield display
    if old is None:
        os.environ.pop("DISPLAY", None)
    else:
        os.environ["DISPLAY"] = old
    stop(proc)


@pytest.fixture(autouse=True)
def _collect_garbage_on_the_main_thread(request):
    """After a test with windows, collect its garbage here, on the main thread: Tk objects left
    in reference cycles must never be finalised by the garbage collector running in another
    thread (a serial reader's), which makes Tcl abort the whole process."""
    yield
    if "xdisplay" in request.fixturenames:
        gc.collect()
