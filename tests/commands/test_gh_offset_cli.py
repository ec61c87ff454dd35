"""``--gh-offset-mm -50,0,0``: a value that starts with a minus sign reaches the option through
the real command line (argparse alone takes it for an option and says "expected one argument")."""

import json

import numpy as np
import pytest

from bullet_therapy.commands.cli import build_parser
from bullet_therapy.commands.trial_options import join_negative_values
from bullet_therapy.storage.session_file import read_session
from cli_helpers import cli, one_line_exit_2

pytestmark = [pytest.mark.sim, pytest.mark.cli]


def _tiny_task(tmp_path):
    path = tmp_path / "tiny.json"
    path.write_text(json.dumps({"name": "tiny", "start_deg": [0, 40, 90],
                                "waypoints_deg": [[0, 40, 90], [0, 44, 90]], "speed_deg_s": 4.0,
                                "clouds": [{"center_deg": [0, 42, 90], "intensity": 0.5}]}))
    return str(path)


def test_trial_takes_a_negative_offset_in_both_spellings(tmp_path):
    task = _tiny_task(tmp_path)
    for run, form in ((1, ["--gh-offset-mm", "-50,0,0"]), (2, ["--gh-offset-mm=-20,-5,3"])):
        r = cli("trial", "--headless", "--task", task, "--audio", "none", "--run", str(run), *form,
                "--out", str(tmp_path / "out"))
        assert r.returncode == 0, r.stderr[-800:]
    got = [read_session(tmp_path / "out" / f"sub-01_task-tiny_run-{k}.npz").metadata["gh_offset_mm"]
           for k in (1, 2)]
    np.testing.assert_allclose(got, [[-50, 0, 0], [-20, -5, 3]], atol=1e-9)


def test_gui_reads_a_negative_offset_and_checks_it():
    # the GUI's options are the trial's; a window is not needed to see the value arrive
    args = build_parser().parse_args(join_negative_values(["gui", "--gh-offset-mm", "-50,0,0"]))
    assert args.gh_offset_mm == (-50.0, 0.0, 0.0)
    # through the real command line: the value reaches the option's own check, which names it
    line = one_line_exit_2(cli("gui", "--gh-offset-mm", "-50,0"), "--gh-offset-mm", "-50,0")
    assert "three numbers" in line


def test_only_a_number_is_joined():
    # an option after --gh-offset-mm is still an option (argparse then says the value is missing)
    assert join_negative_values(["trial", "--gh-offset-mm", "--task", "A"]) == \
        ["trial", "--gh-offset-mm", "--task", "A"]
    assert join_negative_values(["trial", "--notes", "x", "--", "--gh-offset-mm", "-1,0,0"]) == \
        ["trial", "--notes", "x", "--", "--gh-offset-mm", "-1,0,0"]
    one_line_exit_2(cli("trial", "--headless", "--gh-offset-mm", "--task", "A"), "--gh-offset-mm")


def test_an_offset_too_large_names_the_flag(tmp_path):
    # the spec refuses the field (gh_offset_mm); the command line names the option that set it
    # (|(40, 30, 10)| = sqrt(2600) = 50.99 mm)
    line = one_line_exit_2(cli("trial", "--headless", "--gh-offset-mm", "40,30,10", "--out", str(tmp_path)),
                           "--gh-offset-mm")
    assert line.endswith("--gh-offset-mm: |offset| = 50.99 mm; at most 50 mm")
