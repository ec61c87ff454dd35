"""PyBullet's own 3-D window (`--pybullet-gui`) under a real X server with GLX (Mesa's software
renderer): the window opens with the robot drawn, the trial saves, stdout stays one line; and
the pre-flight refuses a display PyBullet could not use, in one line, before anything moves."""

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from bullet_therapy.session_file import read_session
from bullet_therapy.xserver import start_xvfb, stop

ROOT = Path(__file__).resolve().parents[1]
SHOTS = ROOT / "screenshots"


def _xvfb(*screen):
    if shutil.which("xdotool") is None or shutil.which("import") is None:
        pytest.skip("needs xdotool and imagemagick (apt-get install xvfb xdotool imagemagick)")
    proc, display = start_xvfb(*screen)
    if proc is None:
        pytest.skip(display)
    return proc, display


@pytest.fixture
def gl_display():
    proc, display = _xvfb("-screen", "0", "1280x1024x24", "+extension", "GLX", "+render")
    yield display
    stop(proc)


@pytest.fixture
def tiny_task(tmp_path):
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps({"name": "tiny", "start_deg": [0, 40, 90],
                                "waypoints_deg": [[0, 40, 90], [0, 52, 90]], "speed_deg_s": 4.0,
                                "clouds": [{"center_deg": [0, 46, 90], "intensity": 0.9}]}))
    return str(path)


def _run(argv, display, **kw):
    env = dict(os.environ)
    env.pop("DISPLAY", None)
    if display:
        env["DISPLAY"] = display
    return subprocess.Popen([sys.executable, str(ROOT / "run_app.py"), *argv], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def test_the_window_opens_draws_the_robot_and_the_trial_saves(gl_display, tmp_path, tiny_task):
    out = tmp_path / "runs"
    proc = _run(["trial", "--headless", "--pybullet-gui", "--task", tiny_task, "--audio", "none",
                 "--out", str(out)], gl_display)
    env = dict(os.environ, DISPLAY=gl_display)
    window, end = "", time.time() + 60
    while not window and time.time() < end and proc.poll() is None:
        r = subprocess.run(["xdotool", "search", "--name", "Bullet Physics"], capture_output=True,
                           text=True, env=env)
        window = r.stdout.split()[0] if r.stdout.split() else ""
        time.sleep(0.2)
    assert window, "no PyBullet window appeared"
    time.sleep(3.0)                          # the scene is loaded and the trial runs
    SHOTS.mkdir(exist_ok=True)
    shot = SHOTS / "pybullet_window.png"
    subprocess.run(["import", "-window", window, str(shot)], env=env, check=True, timeout=30)
    stdout, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 0, stderr[-1000:]
    assert len(stdout.strip().splitlines()) == 1, stdout          # PyBullet's chatter is on stderr
    from PIL import Image

    img = np.asarray(Image.open(shot).convert("RGB")).astype(int)
    assert img.shape[0] > 200 and img.shape[1] > 200
    assert img.std() > 10                                       # not a blank or black picture
    orange = (img[..., 0] > 180) & (img[..., 1] > 60) & (img[..., 1] < 160) & (img[..., 2] < 80)
    assert orange.sum() > 500, "the robot (orange) is not drawn"
    s = read_session(out / "sub-01_task-tiny_run-1.npz")
    assert s.n_samples > 100


@pytest.mark.parametrize("screen, words", [
    (None, ["--pybullet-gui", "DISPLAY is not set"]),
    (("-screen", "0", "1280x1024x8"), ["--pybullet-gui", "8-bit", "24-bit"]),
    (("-screen", "0", "1280x1024x24", "-extension", "GLX"), ["--pybullet-gui", "GLX"]),
])
def test_the_preflight_refuses_a_display_pybullet_cannot_use(tmp_path, tiny_task, screen, words):
    proc = None
    display = None
    if screen is not None:
        proc, display = _xvfb(*screen)
    try:
        p = _run(["trial", "--headless", "--pybullet-gui", "--task", tiny_task, "--audio", "none",
                  "--out", str(tmp_path / "runs")], display)
        stdout, stderr = p.communicate(timeout=60)
    finally:
        stop(proc)
    assert p.returncode == 2 and stdout == ""
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    for w in words:
        assert w in lines[0]
    assert not (tmp_path / "runs").exists() or not list((tmp_path / "runs").iterdir())   # nothing moved


def test_a_window_that_cannot_keep_real_time_says_so_and_logs_it():
    """The factor below 1, sustained over 5 s of wall time, is reported once."""
    from bullet_therapy.trial import RealtimeFactor

    r = RealtimeFactor()
    seen = [r.update(w, 0.6 * w) for w in np.arange(0.0, 12.0, 0.1)]
    reported = [x for x in seen if x is not None]
    assert len(reported) == 1 and reported[0] == pytest.approx(0.6, abs=0.01)
    fast = RealtimeFactor()
    assert all(fast.update(w, w) is None for w in np.arange(0.0, 12.0, 0.1))
    stall = RealtimeFactor()      # one 0.2 s stall in 10 s: 0.96x over 5 s, not sustained slowness
    t, out = 0.0, []
    for w in np.arange(0.0, 10.0, 0.1):
        t += 0.0 if 3.0 <= w < 3.2 else 0.1
        out.append(stall.update(w, t))
    assert all(x is None for x in out)


def test_with_pybullet_s_window_the_3d_view_is_drawn_by_opengl(gl_display):
    """The operator window's 3-D view (`world.camera_image`) uses PyBullet's OpenGL renderer
    when its window gives it a context, and says so (`world.renderer`)."""
    code = ("from bullet_therapy.world import TherapyWorld; import numpy as np; "
            "w = TherapyWorld(gui=True); img = w.camera_image(320, 240); "
            "print(w.renderer, img.shape, float(img.std()), int(((img[..., 0] > 180) & (img[..., 2] < 80)).sum())); "
            "w.close()")
    env = dict(os.environ, DISPLAY=gl_display, PYTHONPATH=str(ROOT))
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=env)
    assert r.returncode == 0, r.stderr[-800:]
    renderer, *rest = r.stdout.strip().splitlines()[-1].split(" ", 1)
    assert renderer == "OpenGL"
    std, orange = (float(x) for x in rest[0].rsplit(" ", 2)[-2:])
    assert std > 10 and orange > 50                       # the robot is drawn, not a blank image
    d = subprocess.run([sys.executable, "-c", "from bullet_therapy.world import TherapyWorld; "
                        "print(TherapyWorld().renderer)"], capture_output=True, text=True, timeout=120,
                       env=dict(os.environ, PYTHONPATH=str(ROOT)))
    assert d.stdout.strip().splitlines()[-1] == "TinyRenderer"
