"""``bullet-therapy replay`` through the real command line: without a display it says so in one
line (exit 2, no Tk traceback), and its help says how it ends."""

import os

import numpy as np
import pytest

from bullet_therapy.storage.session_file import empty_arrays, example_metadata, write_session
from cli_helpers import cli, one_line_exit_2

pytestmark = [pytest.mark.sim, pytest.mark.cli]


def _session(path):
    a = empty_arrays([0.0, 4.0], [0.0, 4.0], [88.0, 92.0], 3)
    a["t"] = np.arange(3) * 0.01
    return write_session(path, a, example_metadata())


def test_replay_without_a_display_is_one_line_exit_2(tmp_path):
    s = _session(tmp_path / "sub-01_task-A_run-1.npz")
    no_display = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    line = one_line_exit_2(cli("replay", str(s), "--close-at-end", env=no_display), "replay", "display")
    assert "DISPLAY" in line
    # an empty DISPLAY is no display either
    one_line_exit_2(cli("replay", str(s), env={**no_display, "DISPLAY": ""}), "replay", "display")


def test_replay_help_says_the_window_stays_open_unless_close_at_end():
    r = cli("replay", "--help")
    assert r.returncode == 0
    text = " ".join(r.stdout.split())
    assert "--close-at-end" in text and "stays open" in text
