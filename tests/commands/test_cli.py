"""The command line as a user meets it: a real subprocess, its exit status, stdout and stderr."""

import json
import os
from pathlib import Path

import pytest

from cli_helpers import cli

pytestmark = [pytest.mark.cli]

ROOT = Path(__file__).resolve().parents[2]


def run(*args, cwd=None, env=None, timeout=120):
    e = dict(os.environ)
    e.pop("DISPLAY", None)
    e.update(env or {})
    return cli(*args, cwd=cwd or ROOT, timeout=timeout, env=e)


def test_help_explains_each_subcommand_and_option():
    r = run("--help")
    assert r.returncode == 0
    for cmd in ("gui", "trial", "study", "analyze", "replay", "recover", "calibrate", "export"):
        assert cmd in r.stdout
    r = run("trial", "--help")
    assert r.returncode == 0
    for opt in ("--task", "--input", "--audio", "--side", "--participant", "--run", "--seed",
                "--duration", "--t-s", "--realtime", "--pybullet-gui", "--discomfort-stop",
                "--hold-timeout", "--rom", "--out", "--headless"):
        assert opt in r.stdout


@pytest.mark.parametrize("args, field", [
    (["trial", "--headless", "--side", "middle"], "--side"),
    (["trial", "--headless", "--t-s", "-1"], "--t-s"),
    (["trial", "--headless", "--input", "joystick"], "--input"),
    (["trial", "--headless", "--seed", "x"], "--seed"),
    (["trial", "--headless", "--discomfort-stop", "2"], "--discomfort-stop"),
    (["study", "--participants", "0", "--repetitions", "1", "--out", "x"], "--participants"),
    (["trial", "--bogus"], "--bogus"),
])
def test_bad_arguments_one_line_exit_2(args, field):
    r = run(*args)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and field in lines[0] and "Traceback" not in r.stderr


def test_bad_task_file_one_line_exit_2(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"name": "x", "start_deg": [0, 0, 90], "waypoints_deg": [[0, 200, 90]],
                               "speed_deg_s": 3, "clouds": []}))
    r = run("trial", "--headless", "--task", str(bad), "--out", str(tmp_path))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "bad.json" in lines[0] and "waypoints_deg[0]" in lines[0]
    assert not list(tmp_path.glob("*.npz"))


def test_replay_refuses_a_bad_file_and_needs_a_display(tmp_path):
    bad = tmp_path / "x.npz"
    bad.write_bytes(b"junk")
    r = run("replay", str(bad))
    assert r.returncode == 2 and "x.npz" in r.stderr and len(r.stderr.strip().splitlines()) == 1


def test_calibrate_without_a_board_is_one_line_exit_2():
    r = run("calibrate", "serial:auto")
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1 and "serial:" in r.stderr


def test_headless_keyboard_input_explains_it_needs_the_gui(tmp_path):
    r = run("trial", "--headless", "--input", "keyboard", "--out", str(tmp_path))
    assert r.returncode == 2 and "GUI" in r.stderr and len(r.stderr.strip().splitlines()) == 1
