"""Shared test set-up: hypothesis settings, one private X server for every Tk test, the shared
fixtures and helpers (task files, WAV beeps), and the tier marks (sim, cli, gui)."""

import gc
import json
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest

from hypothesis import HealthCheck, settings

# These machines are shared and noisy: no per-example deadline, no "too slow" health check.
settings.register_profile("noisy", deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile("noisy")

# The start-up IK cache (bullet_therapy.sim.ik_cache) of this test session only: the tests neither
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
    from tools.xserver import start_xvfb, stop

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



# --------------------------------------------------------------------------- shared fixtures

@pytest.fixture
def make_task(tmp_path):
    """A task file factory: ``make_task(name, pe_end_deg, description="")`` writes a task along
    PE from 40 deg to ``pe_end_deg`` at SE 90, 4 deg/s, through a cloud at PE 48 (a simulated
    participant presses within a few seconds), and returns its path as a string."""
    def make(name, pe_end_deg, description=None):
        task = {"name": name, "start_deg": [0, 40, 90], "waypoints_deg": [[0, 40, 90], [0, pe_end_deg, 90]],
                "speed_deg_s": 4.0, "clouds": [{"center_deg": [0, 48, 90], "intensity": 0.9}]}
        if description is not None:
            task["description"] = description
        path = tmp_path / f"{name}.json"
        path.write_text(json.dumps(task))
        return str(path)
    return make


@pytest.fixture
def short_task(make_task):
    """A 5 s task (16 deg at 4 deg/s and 1 s of ramps) through a cloud: beeps speed up, the
    participant presses."""
    return make_task("short", 56)


@pytest.fixture
def near_task(make_task):
    """An 8.5 s task that starts at the edge of a discomfort cloud: the simulated participant
    presses within a few seconds, so the map grows early (what the GUI tests watch)."""
    return make_task("near", 70, "test task: PE 40 -> 70 at SE 90 through a cloud")


def read_wav(path):
    """``(samples as float, rate)`` of a mono 16-bit WAV."""
    import wave

    with wave.open(str(path), "rb") as w:
        assert (w.getnchannels(), w.getsampwidth()) == (1, 2)
        return np.frombuffer(w.readframes(w.getnframes()), dtype="<i2").astype(float), w.getframerate()


def beep_segments(x, rate, exact=False):
    """``(start, stop)`` sample indices of the beeps in ``x``. By default from its envelope
    (the maximum of |x| over one 1 kHz cycle above 5 % of its peak, split at gaps over 5 ms):
    what a recording holds. ``exact``: the runs of non-zero samples, split at 1 ms or more
    of digital silence (a rendered track, whose silence is exactly zero)."""
    x = np.asarray(x, dtype=float)
    if exact:
        on, gap = np.flatnonzero(x), int(rate / 1000)
    else:
        from scipy.ndimage import maximum_filter1d

        env = maximum_filter1d(np.abs(x), size=max(3, int(rate / 1000)) | 1)
        peak = env.max()
        if peak == 0:
            return []
        on, gap = np.flatnonzero(env > 0.05 * peak), int(0.005 * rate)
    if on.size == 0:
        return []
    cuts = np.flatnonzero(np.diff(on) > gap)
    starts = np.r_[on[0], on[cuts + 1]]
    stops = np.r_[on[cuts], on[-1]] + 1
    return list(zip(starts.tolist(), stops.tolist()))


def wav_onsets(path):
    """Beep onsets (s) recovered from a WAV's samples: where the envelope rises."""
    x, rate = read_wav(path)
    return np.array([a for a, _ in beep_segments(x, rate)]) / rate


# --------------------------------------------------------------------------- tiers
# Markers (registered in pyproject.toml) split the suite: `sim` (PyBullet: a real world or a
# trial), `cli` (the command line in a subprocess), `gui` (the X server / Tk windows), and `slow`
# for the few tests that need none of those but are long in wall time (an analyze or a compare
# draws its figures with matplotlib; real-time audio and serial wait on the clock). What is
# left, ``pytest -m "not sim and not cli and not gui and not slow"``, is the fast tier, which
# must import neither pybullet nor tkinter (tests/test_tiers.py checks it). The marks a rule
# can find are set here (doctests by module, the xdisplay fixture); the rest are each file's
# ``pytestmark`` or a test's own.

#: The package's modules whose doctests need a tier (their import loads pybullet or tkinter).
_DOCTEST_MARKS = {"bullet_therapy.sim": ("sim",), "bullet_therapy.gui": ("gui",)}
#: Fixtures that bring a tier with them.
_FIXTURE_MARKS = {"xdisplay": "gui"}
_TIER_MARKS = ("sim", "cli", "gui", "slow")


def _module_marks(name):
    """The tier marks of a package module's doctests, from its dotted name."""
    for prefix, marks in _DOCTEST_MARKS.items():
        if name == prefix or name.startswith(prefix + "."):
            return set(marks)
    return set()


def _file_marks(path):
    """The tier marks every test of ``path`` carries, read without importing it: a test
    file's module-level ``pytestmark``, a package module's doctest marks."""
    path = Path(path)
    root = Path(__file__).resolve().parent.parent
    if path.suffix != ".py":
        return set()
    try:
        rel = path.resolve().relative_to(root)
    except ValueError:
        return set()
    if rel.parts[0] == "bullet_therapy":
        return _module_marks(".".join(rel.with_suffix("").parts).replace(".__init__", ""))
    if rel.parts[0] != "tests" or not path.name.startswith("test_"):
        return set()
    import ast

    marks = set()
    for node in ast.parse(path.read_text(encoding="utf-8")).body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "pytestmark" for t in node.targets):
            for sub in ast.walk(node.value):
                if isinstance(sub, ast.Attribute) and sub.attr in _TIER_MARKS:
                    marks.add(sub.attr)
    return marks


def _cannot_match(expr, marks):
    """True if the ``-m`` expression is false for any test carrying ``marks``, whatever other
    marks it has (every assignment of the expression's other names is tried)."""
    import itertools
    import re

    from _pytest.mark.expression import Expression

    names = sorted(set(re.findall(r"[A-Za-z_][\w.]*", expr)) - {"and", "or", "not"} - marks)
    compiled = Expression.compile(expr)
    for values in itertools.product((False, True), repeat=len(names)):
        on = marks | {n for n, v in zip(names, values) if v}
        if compiled.evaluate(lambda name: name in on):
            return False
    return True


class _SkipUnselectableFiles:
    """Under ``-m``, a file none of whose tests can be selected is not even imported: the fast
    tier must not load pybullet or tkinter by collecting a test file (or a package module's
    doctests) that imports them. A plugin, not a hook of this conftest, since a conftest's
    hooks only see its own folder and the doctests are in bullet_therapy/."""

    def pytest_ignore_collect(self, collection_path, config):
        expr = config.getoption("markexpr")
        if not expr:
            return None
        marks = _file_marks(collection_path)
        if marks and _cannot_match(expr, marks):
            return True
        return None


def pytest_configure(config):
    config.pluginmanager.register(_SkipUnselectableFiles(), "bullet_therapy_tiers")


def pytest_collection_modifyitems(config, items):
    for item in items:
        if type(item).__name__ == "DoctestItem":
            for mark in sorted(_module_marks(item.dtest.globs.get("__name__", ""))):
                item.add_marker(mark)
        for fixture, mark in _FIXTURE_MARKS.items():
            if fixture in getattr(item, "fixturenames", ()):
                item.add_marker(mark)


def pytest_sessionfinish(session):
    """With BULLET_THERAPY_FAST_TIER_CHECK set to a path: write there which of pybullet and
    tkinter this test process loaded (tests/test_tiers.py reads it)."""
    out = os.environ.get("BULLET_THERAPY_FAST_TIER_CHECK")
    if out:
        import json
        import sys

        Path(out).write_text(json.dumps({m: m in sys.modules for m in ("pybullet", "tkinter", "_tkinter")}))


@pytest.fixture(scope="session")
def finished_study(tmp_path_factory):
    """One finished study, the suite's shared one (read it, or copy it to change it): 1
    participant, familiarisation and the 2 s task `study_helpers.TINY`, seed 4, run through
    the real command line. Returns (the study folder, the task file)."""
    from study_helpers import TINY, run

    root = tmp_path_factory.mktemp("finished_study")
    task = root / "tiny.json"
    task.write_text(json.dumps(TINY))
    out = root / "study"
    r = run("study", "--participants", "1", "--repetitions", "1", "--tasks", str(task), "--out", str(out),
            "--seed", "4")
    assert r.returncode == 0, r.stderr
    return out, task


# --------------------------------------------------------------------------- serial boards
# The serial tests' shared fixtures (tests/devices/test_potentiometer.py, tests/commands/test_calibrate.py
# use `config_dir` for every test: their module-level `pytestmark`).

@pytest.fixture
def board(tmp_path):
    """A `FakeBoard` (tests/fake_board.py) at its default reading, closed after the test."""
    from fake_board import FakeBoard

    b = FakeBoard(tmp_path)
    yield b
    b.close()


@pytest.fixture
def config_dir(tmp_path, monkeypatch):
    """Never touch the user's real calibration file; see no real serial ports."""
    from bullet_therapy.devices.inputs.serial import port

    cfg = tmp_path / "config"
    monkeypatch.setenv("BULLET_THERAPY_CONFIG", str(cfg))
    monkeypatch.setattr(port, "list_ports", lambda: [])
    return cfg
