"""The fast tier, ``pytest -m "not sim and not cli and not gui and not slow"``: at least 150 tests, and
neither pybullet nor tkinter loaded by the process that collects and runs them (a test that
needs either must be marked, see tests/conftest.py)."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FAST = "not sim and not cli and not gui and not slow"


@pytest.mark.cli
def test_the_fast_tier_loads_no_pybullet_and_no_tkinter(tmp_path):
    out = tmp_path / "modules.json"
    env = {**os.environ, "BULLET_THERAPY_FAST_TIER_CHECK": str(out)}
    env.pop("PYTEST_XDIST_WORKER", None)
    # (this test is cli, so the selection leaves it out: it does not run itself)
    r = subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider", "-p", "no:xdist", "-q", "-m", FAST],
                       cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    tail = r.stdout.strip().splitlines()[-1] if r.stdout.strip() else r.stderr[-500:]
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-2000:]
    passed = int(re.search(r"(\d+) passed", tail).group(1))
    assert passed >= 150, tail
    loaded = json.loads(out.read_text())
    assert loaded == {"pybullet": False, "tkinter": False, "_tkinter": False}, (loaded, tail)


def test_the_tier_marks_are_read_from_a_file_without_importing_it(tmp_path):
    """conftest's static reading of ``pytestmark`` (what lets the fast tier skip importing a
    file of sim tests) agrees with pytest's own, and the -m logic leaves no test out that the
    expression could select."""
    import conftest

    f = ROOT / "tests" / "sim" / "test_world.py"
    assert conftest._file_marks(f) == {"sim"}
    assert conftest._file_marks(ROOT / "tests" / "gui" / "test_gui.py") == {"sim", "gui"}
    assert conftest._file_marks(ROOT / "tests" / "core" / "test_metrics.py") == set()
    assert conftest._file_marks(ROOT / "bullet_therapy" / "sim" / "world.py") == {"sim"}
    assert conftest._file_marks(ROOT / "bullet_therapy" / "gui" / "operator_window.py") == {"gui"}
    assert conftest._file_marks(ROOT / "bullet_therapy" / "trials" / "loop.py") == set()
    assert conftest._cannot_match(FAST, {"sim"})
    assert conftest._cannot_match(FAST, {"cli", "gui"})
    assert not conftest._cannot_match(FAST, set())
    assert not conftest._cannot_match("sim", {"gui"})            # a gui file may hold sim tests
    assert not conftest._cannot_match("not gui or sim", {"gui"})
    assert conftest._cannot_match("sim and not gui", {"gui"})
